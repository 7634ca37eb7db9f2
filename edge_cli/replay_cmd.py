"""``edge replay SESSION``: a recorded session through the loop, compared with its truth."""

from __future__ import annotations

from .common import eprint, needs_extra, print_json


def register(groups) -> None:
    p = groups.add_parser("replay", help="play a session through the loop; compare GPS, vision and fused with the truth")
    p.add_argument("session", metavar="SESSION.mcap")
    p.add_argument("--models", help="models folder (default: the configuration's, models)")
    p.add_argument("--config", help="a loop configuration (TOML); its source sections are ignored")
    p.add_argument("--receiver", metavar="PRESET", help="the GPS receiver preset (bu353s4, ublox-m8, phone-grade; "
                   "default: the configuration's gps.receiver, else bu353s4)")
    p.add_argument("--map", metavar="MAPDIR", help="the map to localize in (edge map build; default: the "
                   "configuration's vision.map, shipped: maps/sim-street; '': the models' own street)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, help="pace against the wall clock (1 = real time)")
    pace.add_argument("--fast", action="store_true", help="as fast as the machine allows (the default)")
    p.add_argument("--methods", help="vision methods to run, comma-separated (default: the configuration's; "
                   "against a map that holds structure, structure alone: vision.on_map)")
    p.add_argument("--fuse", metavar="METHOD[,FALLBACK...]",
                   help="the vision method fused, then the fallbacks where it gives none (default: the configuration's "
                        "vision.fuse and vision.fuse_fallback; e.g. structure,landmarks against a map with structure)")
    p.add_argument("--out", metavar="OUT.mcap", help="write the output session (fused fix, detections, health)")
    p.add_argument("--report", metavar="DIR", help="write replay.json and the plots here")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-camera", action="store_true",
                   help="leave the session's frames out: GPS and compass only (sensor studies; the report says so)")
    p.add_argument("--latency", choices=("modelled", "measured"),
                   help="vision latency: modelled per stage (the default: the same report on any machine) or "
                        "measured on this machine (load studies)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args) -> int:
    from edge.loop.config import default_config, load_config, recheck
    from edge.loop.replay import replay_session
    from edge_tools.replay_report import build_report, comparison_table, save_report, write_plots

    if args.report:
        with needs_extra("edge replay --report", "tools"):
            import matplotlib  # noqa: F401  (the plots)

    from edge.session.reader import SessionReader

    integrity = SessionReader(args.session, quiet=True).integrity    # refuses what is no session (exit 2)
    if not integrity.intact:
        eprint(f"edge replay: {args.session}: {integrity.summary()}; replaying the {integrity.messages} "
               f"messages intact")
    cfg = load_config(args.config, args.receiver) if args.config else default_config(args.receiver)
    if args.map is not None:                      # --map '': the models' own street
        cfg.vision.map = args.map
    if args.methods or args.fuse:
        cfg.vision.on_map = "configured"          # asked for by name: they hold on a map too
    if args.methods:
        cfg.vision.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.fuse:
        order = [m.strip() for m in args.fuse.split(",") if m.strip()]
        cfg.vision.fuse, cfg.vision.fuse_fallback = order[0], order[1:]
        recheck(cfg, "--fuse")
    for m in cfg.vision.fuse_order:
        if m not in cfg.vision.methods:
            cfg.vision.methods.append(m)
    if not args.quiet:
        eprint(f"edge replay: {args.session}, {'as fast as possible' if args.speed is None else f'{args.speed:g}x'}")
    run = replay_session(args.session, cfg, args.models, speed=args.speed, out_mcap=args.out,
                         progress=not args.quiet, latency=args.latency, camera=not args.no_camera)
    report = build_report(run)
    if args.report:
        save_report(report, args.report)
        for f in write_plots(run, report, args.report):
            if not args.quiet:
                eprint(f"  wrote {f}")
    if args.json:
        print_json(report)
    else:
        print(comparison_table(report))
        if args.out:
            print(f"output session: {args.out} (open it in Foxglove beside {args.session})")
    return 0 if integrity.intact else 1   # 1: the report is of the part of the session that was intact
