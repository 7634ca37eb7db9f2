"""``edge nmea inspect | serve | replay``."""

from __future__ import annotations

import math
import time
from dataclasses import replace

from firmware_bridge.nmea.encode import DEFAULT_SENTENCES, SENTENCE_ORDER
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.framing import DEFAULT_MAX_LENGTH
from firmware_bridge.nmea.reader import read_nmea_file
from firmware_bridge.nmea_out.budget import ardupilot_warning, check_config
from firmware_bridge.nmea_out.emitter import NmeaEmitter, replay_fixes

from .common import add_sink_options, build_sinks, eprint, print_json, stop_on_signals


def register(groups) -> None:
    nmea = groups.add_parser("nmea", help="read, inspect and emit NMEA 0183")
    sub = nmea.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)

    p = sub.add_parser("inspect", help="count sentences, fixes and rejections in recordings")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--json", action="store_true", help="one JSON object per file (JSON Lines)")
    p.add_argument("--accept-no-checksum", action="store_true",
                   help="accept sentences without *HH (some old receivers send none)")
    p.add_argument("--max-length", type=int, default=DEFAULT_MAX_LENGTH,
                   help=f"longest sentence accepted, bytes (default {DEFAULT_MAX_LENGTH})")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("serve", help="emit a fix stream like a GPS receiver until SIGINT/SIGTERM")
    add_sink_options(p)
    fix = p.add_argument_group("the fix")
    fix.add_argument("--lat", type=float, required=True, help="latitude, degrees north")
    fix.add_argument("--lon", type=float, required=True, help="longitude, degrees east")
    fix.add_argument("--alt", type=float, default=0.0, help="altitude above mean sea level, m (default 0)")
    fix.add_argument("--geoid-sep", type=float,
                     help="geoid separation, m: geoid above the WGS84 ellipsoid (Koganei: 36.7; default: empty)")
    fix.add_argument("--heading", type=float, help="true heading, degrees clockwise from north (sent in HDT)")
    fix.add_argument("--speed", type=float, default=0.0, help="speed over ground, m/s (default 0)")
    fix.add_argument("--course", type=float, help="course over ground, degrees true (default: --heading)")
    fix.add_argument("--move", action="store_true", help="advance the position along the course at --speed")
    fix.add_argument("--quality", type=int, default=1,
                     help="GGA fix quality (default 1; 6 = dead reckoning; 0 = no fix: sent without a position)")
    fix.add_argument("--satellites", type=int, default=10, help="satellites used (default 10)")
    fix.add_argument("--hdop", type=float, default=0.9, help="HDOP (default 0.9)")
    fix.add_argument("--sigma", type=float, help="horizontal position sigma, m (enables GST)")
    fix.add_argument("--mag-var", type=float, help="magnetic variation, degrees east (Koganei: -7.6)")
    stream = p.add_argument_group("the stream")
    stream.add_argument("--rate", type=float, default=1.0, help="epochs per second, 1-10 (default 1)")
    stream.add_argument("--talker", choices=("GP", "GN"), default="GN")
    stream.add_argument("--sentences", default=",".join(DEFAULT_SENTENCES),
                        help=f"comma-separated set of {','.join(SENTENCE_ORDER)} (default {','.join(DEFAULT_SENTENCES)}; "
                             "GST with HDT breaks gpsd 3.22)")
    stream.add_argument("--duration", type=float, help="stop after this many seconds")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("replay", help="re-emit the fixes of a recording with their own timing")
    p.add_argument("file", metavar="FILE")
    add_sink_options(p)
    p.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--keep-time", action="store_true", help="send recorded times instead of the current time")
    p.add_argument("--talker", choices=("GP", "GN"), default="GN")
    p.add_argument("--sentences", default=",".join(DEFAULT_SENTENCES),
                   help=f"comma-separated set (default {','.join(DEFAULT_SENTENCES)})")
    p.set_defaults(func=cmd_replay)


# -- inspect ---------------------------------------------------------------------------


def inspect_file(path: str, **reader_options) -> dict:
    log = read_nmea_file(path, **reader_options)
    row = {"file": path, **log.stats.to_json()}
    timed = [f.utc for f in log.fixes if f.utc is not None and f.has_fix]
    row["first_fix_utc"] = timed[0].isoformat() if timed else None
    row["last_fix_utc"] = timed[-1].isoformat() if timed else None
    row["talkers"] = sorted({f.talker for f in log.fixes if f.talker})
    return row


def inspection_table(row: dict) -> str:
    lines = [row["file"]]
    lines.append(
        f"  sentences {row['sentences']}  valid {row['valid']}  bad checksum {row['bad_checksum']}  "
        f"epochs {row['epochs']}  fixes {row['fixes']}  noise bytes {row['noise_bytes']}"
    )
    if row["by_type"]:
        lines.append("  by type   " + "  ".join(f"{k} {v}" for k, v in row["by_type"].items()))
    if row["rejected"]:
        lines.append("  rejected  " + "  ".join(f"{k} {v}" for k, v in row["rejected"].items()))
    if row["binary_frames"]:
        lines.append("  binary    " + "  ".join(f"{k} {v}" for k, v in row["binary_frames"].items()))
    if row["first_fix_utc"]:
        lines.append(f"  fixes from {row['first_fix_utc']} to {row['last_fix_utc']}")
    return "\n".join(lines)


def cmd_inspect(args) -> int:
    status = 0
    options = {"require_checksum": not args.accept_no_checksum, "max_length": args.max_length}
    for path in args.files:
        try:
            row = inspect_file(path, **options)
        except OSError as exc:
            status = 2
            if args.json:
                print_json({"file": path, "error": str(exc)})
            else:
                eprint(f"{path}: {exc}")
            continue
        if args.json:
            print_json(row)
        else:
            print(inspection_table(row))
    return status


# -- serve -----------------------------------------------------------------------------


def _check_serial(emitter: NmeaEmitter, baud: int) -> None:
    """Refuse a line too slow for the epochs at their worst-case length (exit 2)."""
    problem = check_config(emitter.sentences, baud, emitter.rate_hz)
    if problem:
        raise ValueError(f"--serial at {baud} baud: {problem.replace('output.sentences', '--sentences')}"
                         .replace("output.rate_hz", "--rate").replace("raise the baud", "raise --baud"))
    warning = ardupilot_warning(emitter.sentences, baud)
    if warning:
        eprint(f"warning: {warning}")


def cmd_serve(args) -> int:
    from edge.geodesy import Datum, local_to_geodetic

    course = args.course if args.course is not None else args.heading
    if args.move and (course is None or args.speed <= 0):
        raise ValueError("--move needs --speed > 0 and --course or --heading")
    datum = Datum(args.lat, args.lon, args.alt)
    sigma = args.sigma
    base = GpsFix(
        lat_deg=args.lat, lon_deg=args.lon, alt_msl_m=args.alt, geoid_sep_m=args.geoid_sep, quality=args.quality,
        satellites=args.satellites, hdop=args.hdop, speed_mps=args.speed, course_deg=course,
        heading_deg=args.heading, mag_var_deg=args.mag_var,
        sigma_lat_m=sigma, sigma_lon_m=sigma, sigma_alt_m=None if sigma is None else 1.5 * sigma,
    )
    sinks = build_sinks(args)
    emitter = NmeaEmitter(sinks, args.sentences.split(","), args.talker, args.rate)
    start = time.monotonic()

    def fix_at(utc):
        if not args.move:
            return replace(base, utc=utc)
        dist = args.speed * (time.monotonic() - start)
        east, north = dist * math.sin(math.radians(course)), dist * math.cos(math.radians(course))
        lat, lon = local_to_geodetic(east, north, datum)
        return replace(base, utc=utc, lat_deg=float(lat), lon_deg=float(lon))

    try:
        if args.serial:
            _check_serial(emitter, args.baud)
        stop = stop_on_signals()
        for sink in sinks:
            eprint(f"edge nmea serve: {sink.describe()}")
        eprint(f"edge nmea serve: {','.join(emitter.sentences)} from {args.talker} at {args.rate:g} Hz; "
               "Ctrl-C to stop")
        progress = _Progress(emitter)
        emitter.run(fix_at, stop, args.duration, on_epoch=progress)
    finally:
        emitter.close()
    dropped = sum(sink.dropped for sink in sinks)
    eprint(f"edge nmea serve: sent {emitter.stats.epochs} epochs, {emitter.stats.bytes} bytes; "
           f"{dropped} dropped for slow or absent consumers; late {emitter.stats.late_epochs}")
    return 0


class _Progress:
    """A status line every 10 s on stderr."""

    def __init__(self, emitter: NmeaEmitter, every_s: float = 10.0):
        self.emitter, self.every_s = emitter, every_s
        self.next = time.monotonic() + every_s

    def __call__(self, fix, data) -> None:
        if time.monotonic() >= self.next:
            self.next += self.every_s
            dropped = sum(s.dropped for s in self.emitter.sinks)
            eprint(f"  {self.emitter.stats.epochs} epochs sent, {dropped} dropped by slow consumers")


# -- replay ----------------------------------------------------------------------------


def cmd_replay(args) -> int:
    log = read_nmea_file(args.file)
    fixes = log.fixes  # epochs without a fix go out as no-fix epochs, as recorded
    if not fixes:
        raise ValueError(f"{args.file}: no NMEA epochs")
    times = [f.utc for f in fixes if f.utc is not None]
    rate = 1.0
    if len(times) > 1:
        span = (times[-1] - times[0]).total_seconds()
        if span > 0:
            rate = min(max((len(times) - 1) / span * args.speed, 1.0), 10.0)
    sinks = build_sinks(args)
    emitter = NmeaEmitter(sinks, args.sentences.split(","), args.talker, rate)
    stop = stop_on_signals()
    for sink in sinks:
        eprint(f"edge nmea replay: {sink.describe()}")
    eprint(f"edge nmea replay: {len(fixes)} epochs from {args.file} at {args.speed:g}x")
    try:
        sent = replay_fixes(emitter, fixes, stop, args.speed, restamp=not args.keep_time)
    finally:
        emitter.close()
    dropped = sum(sink.dropped for sink in sinks)
    eprint(f"edge nmea replay: sent {sent} of {len(fixes)} epochs; {dropped} dropped for slow or absent consumers")
    return 0
