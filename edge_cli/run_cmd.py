"""``edge run --config FILE``: the loop as a service (see systemd/edge.service)."""

from __future__ import annotations

import logging

from .common import eprint, needs_extra, print_json


def register_bench(bench_sub) -> None:
    p = bench_sub.add_parser("service", help="edge run end to end: pty GPS, video camera, emulated compass, gpsd")
    p.add_argument("--seconds", type=float, default=60.0, help="how long gpsd is read (default 60)")
    p.add_argument("--models", default="models")
    p.add_argument("--workdir", help="keep the files here (default: a temporary folder)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_service)


def cmd_bench_service(args) -> int:
    with needs_extra("edge bench service", "sim"):
        import sim.session  # noqa: F401  (the check renders its camera video)
        from edge_tools.bench_service import run_check

    result = run_check(args.seconds, args.models, args.workdir, progress=eprint)
    if args.json:
        print_json(result)
    else:
        print(f"gpsd: {result['tpv_with_fix']} of {result['tpv']} TPV reports with a fix (modes {result['modes']}), "
              f"fixes spanning {result['fix_span_s']} s; edge run alive until SIGTERM: "
              f"{result['service_alive_until_sigterm']}, stopped in {result['stop_s']:.2f} s with exit code "
              f"{result['exit_code']}")
    ok = result["tpv_with_fix"] > 0 and result["exit_code"] == 0 and result["stop_s"] <= 2.0
    return 0 if ok else 1


def register(groups) -> None:
    p = groups.add_parser("run", help="run the loop on the robot: camera, GPS, compass in; NMEA out")
    p.add_argument("--config", required=True, help="the loop configuration (TOML; see systemd/edge.toml)")
    p.add_argument("--map", metavar="MAPDIR", help="the map to localize in (edge map build; overrides vision.map, shipped: maps/sim-street; '': the models' own street)")
    p.add_argument("--receiver", metavar="PRESET", help="the GPS receiver preset (bu353s4, ublox-m8, phone-grade; "
                   "overrides gps.receiver): sets the GPS noise, the filter's bias model and the alarm rate")
    p.add_argument("--check", action="store_true", help="validate the configuration and what it needs here (devices, files, "
                   "models: loaded once, camera: one frame read, TCP ports: bound), then exit")
    p.add_argument("--duration", type=float, help="stop after this many seconds (tests, bench)")
    p.add_argument("--json", action="store_true", help="print the run's summary as JSON at the end")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    """Start and ``--check`` run the same checks (the configuration, then what it needs of this
    machine); ``--check`` also probes (loads the models, opens the camera, binds TCP ports). Each
    problem is one line naming its key; any is exit 2."""
    from edge.loop.config import ConfigError, check_devices, load_config
    from edge.loop.preflight import probe_problems

    logging.getLogger().setLevel(min(logging.getLogger().level, logging.INFO))
    try:
        cfg = load_config(args.config, args.receiver)
    except ConfigError as exc:
        eprint(f"edge run: {exc}")
        return 2
    if args.map is not None:                      # --map '': the models' own street
        cfg.vision.map = args.map
    problems = check_devices(cfg)
    if args.check and not problems:
        problems = probe_problems(cfg)
    for p in problems:
        eprint(f"edge run: {p}")
    if problems:
        return 2
    if args.check:
        eprint(f"edge run: {args.config} is valid and every device is present")
        return 0
    return _start(cfg, args)


def _start(cfg, args) -> int:
    from edge.loop.service import Service

    try:
        service = Service(cfg)
    except (OSError, ValueError, OverflowError) as exc:     # what no check could foresee (a race)
        eprint(f"edge run: cannot start: {exc}")
        return 2
    eprint(f"edge run: started ({service.status_line()})")
    summary = service.run(args.duration)
    odo = summary["odometry"]
    odometry = (f"{odo['steps_to_the_loop']} visual odometry steps" if odo["on"] else
                f"visual odometry off ({odo.get('why') or odo.get('error')})")
    eprint(f"edge run: stopped after {summary['seconds']:.1f} s, {summary['epochs']} epochs published, "
           f"{summary['vision_frames']} frames localized, {odometry}")
    if args.json:
        print_json(summary)
    return 0
