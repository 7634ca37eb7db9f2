"""``edge calibrate compass`` and ``edge compass replay``."""

from __future__ import annotations

import math

from edge.compass.mounting import DEFAULT_ORIENTATION
from edge.compass.replay import REPLAY_RATE_HZ

from .common import eprint, needs_extra, print_json

ORIENTATION_HELP = ("where the chip's axes point on the robot (x forward, y left, z up), "
                    f"e.g. {DEFAULT_ORIENTATION!r} (the default) or 'x=forward,z=left'")


def register(groups) -> None:
    calibrate = groups.add_parser("calibrate", help="fit sensor calibrations")
    sub = calibrate.add_subparsers(dest="command", metavar="SENSOR", required=True)
    p = sub.add_parser("compass", help="hard/soft-iron ellipsoid fit from a sphere or rotation recording")
    p.add_argument("file", metavar="FILE.csv", help="raw counts: t_s,x_counts,y_counts,z_counts")
    p.add_argument("--out", default="calib/compass.json", help="calibration JSON (default calib/compass.json)")
    p.add_argument("--orientation", default=DEFAULT_ORIENTATION, help=ORIENTATION_HELP)
    p.add_argument("--gain", type=float, help="LSB per gauss of the recording (default: from its header, else 1090)")
    p.add_argument("--plot", metavar="PNG", help="write raw and calibrated samples as a picture")
    p.add_argument("--json", action="store_true", help="print the calibration as JSON")
    p.set_defaults(func=cmd_calibrate)
    from .camera_cmd import register_calibrate
    register_calibrate(sub)

    compass = groups.add_parser("compass", help="magnetometer tools")
    sub = compass.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    p = sub.add_parser("replay", help="play raw counts through a chip emulator and the real driver")
    p.add_argument("file", metavar="FILE.csv")
    p.add_argument("--chip", choices=sorted(REPLAY_RATE_HZ), default="hmc5883l")
    p.add_argument("--calib", metavar="CAL.json", help="calibration from 'edge calibrate compass'")
    p.add_argument("--orientation", help=ORIENTATION_HELP + "; default: the calibration's")
    p.add_argument("--declination", type=float, default=0.0,
                   help="magnetic declination, degrees east (Koganei: -7.6), for true heading")
    p.add_argument("--rate", type=float, help="chip output rate, Hz (default 75 HMC5883L, 100 QMC5883L)")
    p.add_argument("--gain", type=float, help="LSB per gauss of the recording")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--csv", metavar="OUT", help="write every sample")
    p.add_argument("--plot", metavar="PNG", help="plot heading and field over time")
    p.set_defaults(func=cmd_replay)


def cmd_calibrate(args) -> int:
    import numpy as np

    from edge.compass.calibration import fit_calibration
    from firmware_bridge.compass.recording import load_counts_csv

    if args.plot:
        with needs_extra("edge calibrate compass --plot", "tools"):
            from edge_tools.compass.plots import plot_calibration
    recording = load_counts_csv(args.file, args.gain)      # a bad row: RecordingError, one line, exit 2
    cal = fit_calibration(recording.gauss, orientation=args.orientation, source=str(args.file))
    cal.save(args.out)
    if args.plot:
        plot_calibration(recording.gauss, cal, args.plot)
    if args.json:
        print_json(cal.to_json())
    else:
        print(f"{cal.method} calibration from {cal.samples} samples ({cal.rejected} rejected) -> {args.out}")
        print(f"  hard-iron offset  {np.round(cal.offset_ga * 100, 2)} uT")
        print(f"  field strength    {cal.field_ga * 100:.2f} uT, residual {cal.residual_rms * 100:.2f}% rms")
        print(f"  coverage          {cal.coverage * 100:.0f}% of directions")
        print(f"  orientation       {cal.orientation}")
    if cal.coverage < 0.5 and cal.method == "ellipsoid":
        eprint("warning: the recording covers few directions; turn the board through a full sphere")
    return 0


def cmd_replay(args) -> int:
    import numpy as np

    from edge.compass.calibration import CompassCalibration
    from edge.compass.replay import replay_recording

    if args.plot:
        with needs_extra("edge compass replay --plot", "tools"):
            from edge_tools.compass.plots import plot_heading
    if not math.isfinite(args.declination) or not -60.0 <= args.declination <= 60.0:
        raise ValueError(f"--declination {args.declination}: expected degrees east within -60..60")
    calibration = CompassCalibration.load(args.calib) if args.calib else None
    result = replay_recording(args.file, args.chip, calibration, args.orientation,
                              args.declination, args.rate, args.gain)
    summary = result.summary()
    if args.csv:
        result.write_csv(args.csv)
    if args.plot and result.readings:
        plot_heading(np.array([r.t for r in result.readings]), result.heading_mag_deg,
                     np.array([r.microtesla for r in result.readings]),
                     f"{args.file} via {args.chip} emulator + driver", args.plot)
    if args.json:
        print_json(summary)
    else:
        if not summary["samples"]:
            _warn_refusals(summary)
            print("no samples")
            return 1
        print(f"{summary['samples']} samples over {summary['duration_s']:.1f} s via {args.chip}; "
              f"health {summary['health']['state']}")
        _warn_refusals(summary)
        print(f"  heading {summary['heading_start_deg']:.1f} -> {summary['heading_end_deg']:.1f} deg magnetic, "
              f"change {summary['unwrapped_change_deg']:+.1f}, swing {summary['swing_deg']:.1f}, "
              f"std {summary['heading_std_deg']:.2f}")
        if not summary["calibrated"]:
            print("  (uncalibrated: give --calib for hard/soft-iron correction)")
    return 0


def _warn_refusals(summary: dict) -> None:
    """Samples the driver refused or read frozen: said, never dropped in silence."""
    for reason, n in sorted(summary["refused"].items()):
        eprint(f"warning: {n} samples refused by the driver: {reason}")
    if summary["frozen_samples"]:
        eprint(f"warning: {summary['frozen_samples']} samples read while the output registers were frozen")
