"""``edge session info`` and ``edge simulate session``."""

from __future__ import annotations

from .common import eprint, needs_extra, print_json

# sim.session.SCENARIOS, written out so that building the parser imports no simulator
# (tests/test_layers.py checks that the two agree).
SCENARIOS = ("clear", "urban-canyon", "outage", "drift", "magnetic-disturbance", "survey")


def register(groups, simulate_sub=None) -> None:
    session = groups.add_parser("session", help="recorded sessions (MCAP)")
    sub = session.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    p = sub.add_parser("info", help="channels, message counts, rates and duration of a session")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)


def register_simulate(sub) -> None:
    p = sub.add_parser("session", help="simulate a drive and write it as a session (MCAP)")
    p.add_argument("--scenario", choices=SCENARIOS, default="clear")
    p.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    p.add_argument("--camera-hz", type=float, default=10.0, help="camera frames per second, 2-30 (default 10; a survey needs about 2 per metre of travel)")
    p.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    p.add_argument("--outage-s", type=float, help="outage scenario: the first outage lasts this long (s)")
    p.add_argument("--gps-grade", choices=("consumer", "rtk"), default="consumer",
                   help="the receiver: consumer (the paper's, default) or rtk (a survey-grade one, for mapping)")
    p.add_argument("--gps-profile", metavar="NAME|FILE.toml",
                   help="another receiver: a shipped profile (bu353s4, ublox-m8, phone-grade) or a TOML file's [gps] "
                        "(docs/profiles.md)")
    p.add_argument("--compass-profile", metavar="NAME|FILE.toml",
                   help="another compass and platform: a shipped profile (compass-mast, compass-deck, "
                        "compass-deck-imu) or a TOML file's [compass]: noise, tilt, motor field, hard-iron drift, "
                        "rate, an accelerometer")
    p.add_argument("--no-camera", action="store_true", help="leave the camera out (sensor studies: GPS and compass only)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_simulate_session)


def cmd_simulate_session(args) -> int:
    with needs_extra("edge simulate session", "sim"):
        from sim.profiles import load_compass_profile, load_gps_profile
        from sim.session import generate_session

    gps = load_gps_profile(args.gps_profile) if args.gps_profile else None
    compass = load_compass_profile(args.compass_profile) if args.compass_profile else None
    named = "".join(f", {what} {p.name}" for what, p in (("receiver", gps), ("compass", compass)) if p)
    eprint(f"edge simulate session: {args.scenario}, {args.duration:g} s, seed {args.seed}{named} -> {args.out}")
    summary = generate_session(args.out, args.scenario, args.duration, args.seed, args.camera_hz, args.workers,
                               progress=eprint, outage_s=args.outage_s, gps_grade=args.gps_grade, gps_profile=gps,
                               compass_profile=compass, camera=not args.no_camera)
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['frames']} frames, {summary['gps_epochs']} GPS epochs, {summary['compass_samples']} compass "
              f"samples in {summary['seconds']} s -> {args.out}")
        for span in summary["labels"]:
            print(f"  {span['sensor']} {span['kind']} {span['start_s']:.1f}-{span['end_s']:.1f} s"
                  f"{'' if span.get('revealed') else ' (not shown by the receiver)' if span['sensor'] == 'gps' else ''}")
    return 0


def cmd_info(args) -> int:
    """Exit 0: intact; 1: readable but incomplete (damaged or truncated: every message read
    passed its CRC, some are missing, and the report says which); 2: not a session."""
    from edge.session.reader import SessionReader

    reader = SessionReader(args.file, quiet=True)
    info = reader.info()
    integrity = reader.integrity
    if args.json:
        print_json(info)
        return 0 if integrity.intact else 1
    meta = info["metadata"]
    print(f"{info['file']}: {info['duration_s']:.1f} s, {integrity.state}")
    if meta:
        print(f"  {meta.get('generator', 'recorded')}: scenario {meta.get('scenario', '-')}, seed {meta.get('seed', '-')}, "
              f"start {meta.get('start_utc', '-')}")
    for topic, c in info["channels"].items():
        rate = f"{c['rate_hz']:.2f} Hz" if c["rate_hz"] else "-"
        print(f"  {topic:24s} {c['messages']:7d} messages  {rate}")
    print(f"  {integrity.headline()}")
    for topic, e in sorted(integrity.lost.items()):
        n = e["messages"] if e["messages"] is not None else "?"
        print(f"  lost {topic:19s} {n:>7} messages  {integrity.spans_text(e)}")
    for line in integrity.problems:
        print(f"  {line}")
    if not integrity.intact:
        eprint(f"edge session info: {args.file}: {integrity.summary()}")
    return 0 if integrity.intact else 1
