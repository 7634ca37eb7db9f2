"""``edge gps read``: watch a serial GPS the way the robot reads it."""

from __future__ import annotations

import threading

from firmware_bridge.gps_serial import DEFAULT_BAUDS, GpsSerialConfig, SerialGpsReader

from .common import eprint, print_json, stop_on_signals


def register(groups) -> None:
    gps = groups.add_parser("gps", help="read a GPS receiver on a serial port")
    sub = gps.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    p = sub.add_parser("read", help="print one line per fix until SIGINT/SIGTERM")
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0 or a pty link")
    p.add_argument("--baud", default="auto",
                   help=f"baud rate or 'auto' (tries {', '.join(map(str, DEFAULT_BAUDS))})")
    p.add_argument("--json", action="store_true", help="one JSON object per fix")
    p.add_argument("--count", type=int, help="stop after this many fixes")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--accept-no-checksum", action="store_true")
    p.set_defaults(func=cmd_read)


def _line(fix) -> str:
    when = fix.utc.isoformat() if fix.utc else (fix.time_of_day.isoformat() if fix.time_of_day else "-")
    if not fix.has_position:
        return f"{when}  no position  quality {fix.quality}  status {fix.rmc_status}"
    extra = []
    for label, value, fmt in (("sats", fix.satellites, "d"), ("hdop", fix.hdop, ".1f"),
                              ("speed", fix.speed_mps, ".2f"), ("course", fix.course_deg, ".1f")):
        if value is not None:
            extra.append(f"{label} {value:{fmt}}")
    return (f"{when}  {fix.lat_deg:.7f} {fix.lon_deg:.7f}  alt {fix.alt_msl_m}  "
            f"q {fix.quality}  " + "  ".join(extra))


def cmd_read(args) -> int:
    baud = None if args.baud == "auto" else int(args.baud)
    reader = SerialGpsReader(GpsSerialConfig(args.port, baud, require_checksum=not args.accept_no_checksum))
    stop = stop_on_signals()
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    n = 0
    eprint(f"edge gps read: {args.port} ({'detecting baud' if baud is None else f'{baud} baud'}); Ctrl-C to stop")
    for fix in reader.fixes(stop):
        n += 1
        if args.json:
            print_json(fix.to_json())
        else:
            print(_line(fix), flush=True)
        if args.count is not None and n >= args.count:
            stop.set()
    stats = reader.reader.stats.to_json()
    refused = stats["malformed_by_reason"]
    eprint(f"edge gps read: {n} fixes; baud {reader.stats.baud}; connects {reader.stats.connects}, "
           f"disconnects {reader.stats.disconnects}; valid {stats['valid']}, rejected {stats['rejected']}"
           + (f" (malformed: {refused})" if refused else "")
           + f"; stale dropped: {reader.stats.stale_epochs} fixes, {reader.stats.stale_sentences} GGA")
    return 0
