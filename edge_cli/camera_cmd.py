"""``edge calibrate camera``: intrinsics from photos or a video of a board."""

from __future__ import annotations

from .common import eprint, needs_extra, print_json


def register_calibrate(sub) -> None:
    p = sub.add_parser("camera", help="camera intrinsics from photos or a video of a chessboard or ChArUco board")
    p.add_argument("inputs", nargs="+", metavar="IMAGES_OR_VIDEO", help="image files, folders of them, or videos")
    p.add_argument("--board", required=True, metavar="COLSxROWS",
                   help="inner corners of a chessboard (e.g. 9x6), or squares of a ChArUco board")
    p.add_argument("--square-mm", type=float, default=25.0, help="side of a square in mm (default 25; scales "
                   "the board only: the intrinsics do not depend on it)")
    p.add_argument("--charuco", action="store_true", help="the board is a ChArUco board")
    p.add_argument("--marker-mm", type=float, help="ChArUco marker side in mm (default 0.7 x --square-mm)")
    p.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco ArUco dictionary (default DICT_5X5_100)")
    p.add_argument("--out", required=True, metavar="FILE.json", help="the intrinsics file (edge record --intrinsics, "
                   "edge map build --intrinsics)")
    p.add_argument("--plot", metavar="PNG", help="residuals, per-view RMS and coverage (default: beside --out)")
    p.add_argument("--json", action="store_true", help="print fx, fy, cx, cy, distortion, rms_px and more as JSON")
    p.set_defaults(func=cmd_calibrate_camera)


def cmd_calibrate_camera(args) -> int:
    from pathlib import Path

    from edge_tools.camera.calibration import calibrate, parse_board, plot_calibration

    board = parse_board(args.board)
    charuco = (args.marker_mm or 0.7 * args.square_mm, args.dictionary) if args.charuco else None
    cal = calibrate(args.inputs, board, args.square_mm, charuco, progress=None if args.json else eprint)
    out = cal.intrinsics.save(args.out)
    plot = Path(args.plot) if args.plot else out.with_suffix(".png")
    with needs_extra("edge calibrate camera (its plot)", "tools"):
        plot_calibration(cal, plot)
    if args.json:
        print_json({**cal.summary(), "out": str(out), "plot": str(plot)})
    else:
        i = cal.intrinsics
        print(f"{len(cal.views)} views ({len(cal.dropped)} dropped, {len(cal.no_board)} without the board): "
              f"fx {i.fx:.2f} fy {i.fy:.2f} cx {i.cx:.2f} cy {i.cy:.2f} px, RMS {cal.rms_px:.3f} px -> {out}; plot {plot}")
        if cal.dropped:
            print("  dropped (RMS over 3x the median and 0.5 px): " + ", ".join(v.name for v in cal.dropped))
        if cal.unreadable:
            print("  unreadable: " + ", ".join(cal.unreadable))
    return 0
