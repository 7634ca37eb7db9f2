"""``edge``: the command line.

Each command group lives in its own module and registers its parsers here. The modules
import what a command needs inside its handler, so building the parser (``edge --help``)
loads only the standard library; a command whose optional extra is missing says which
extra to install and exits 2.
"""

from __future__ import annotations

import argparse
import logging
import sys

from . import (
    compass_cmd,
    demo_cmd,
    detector_cmd,
    gps_cmd,
    localization_cmd,
    map_cmd,
    nmea_cmd,
    record_cmd,
    replay_cmd,
    run_cmd,
    session_cmd,
    simulate_cmd,
)
from .common import MissingExtra


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edge",
        description="Camera-based localization for outdoor robots: GPS in, NMEA out, "
        "I2C compass, vision, fusion, replay and the service.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (repeatable)")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND", required=True)
    nmea_cmd.register(groups)
    gps_cmd.register(groups)
    compass_cmd.register(groups)
    simulate_cmd.register(groups)
    session_cmd.register(groups)
    record_cmd.register(groups)
    demo_cmd.register(groups)
    replay_cmd.register(groups)
    map_cmd.register(groups)
    run_cmd.register(groups)
    train = groups.add_parser("train", help="train models (needs the train extra)")
    evaluate = groups.add_parser("eval", help="evaluate shipped or trained models")
    bench = groups.add_parser("bench", help="time models per frame")
    subs = [g.add_subparsers(dest="command", metavar="MODEL", required=True) for g in (train, evaluate, bench)]
    detector_cmd.register(*subs)
    localization_cmd.register(*subs)
    run_cmd.register_bench(subs[2])
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except MissingExtra as exc:
        print(exc, file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"edge: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
