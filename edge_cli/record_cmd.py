"""``edge record`` and ``edge import gopro | dataset | merge``."""

from __future__ import annotations

from .common import eprint, needs_extra, print_json, stop_on_signals


def register(groups) -> None:
    p = groups.add_parser("record", help="record a session from a camera, a serial GPS and an I2C compass")
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    p.add_argument("--camera", metavar="DEV_OR_FILE", help="V4L2 device (0, /dev/video0), GStreamer pipeline or video file")
    p.add_argument("--gps", metavar="PORT", help="serial port of the GPS receiver")
    p.add_argument("--baud", type=int, help="GPS baud rate (default: detect)")
    p.add_argument("--compass", metavar="BUS[:ADDR]",
                   help="I2C bus number, optionally the address (0x1e, 0x0d); or emulated:CHIP[:FILE.csv]")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: SIGINT/SIGTERM)")
    p.add_argument("--keep-size", action="store_true", help="keep camera frames at their size (default 320x240)")
    p.add_argument("--intrinsics", metavar="FILE.json", help="the camera's intrinsics (edge calibrate camera), "
                   "stored in the session for the frames as written")
    p.add_argument("--camera-forward-m", type=float, default=0.0, metavar="M",
                   help="where the camera sits from the GPS antenna: metres ahead (stored in the session; "
                        "vision localizes the camera, edge reports the antenna)")
    p.add_argument("--camera-left-m", type=float, default=0.0, metavar="M", help="... and metres to the left")
    p.add_argument("--camera-height-m", type=float, metavar="M",
                   help="the camera's centre above the ground (stored in the session: visual odometry's scale "
                        "in replay, and the map builder's)")
    p.set_defaults(func=cmd_record)

    imp = groups.add_parser("import", help="bring outside data into the project's formats")
    sub = imp.add_subparsers(dest="command", metavar="WHAT", required=True)
    p = sub.add_parser("gopro", help="a GoPro MP4 with GPMF telemetry -> a session")
    p.add_argument("file", metavar="FILE.mp4")
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    p.add_argument("--keep-size", action="store_true")
    p.add_argument("--no-gps", action="store_true", help="leave the GPS out (a camera and compass session)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_gopro)

    p = sub.add_parser("dataset", help="labelled, geotagged photos -> the data set layout")
    p.add_argument("--images", required=True, help="folder of images")
    p.add_argument("--boxes", required=True, help="COCO JSON file or folder of Pascal VOC XML")
    p.add_argument("--geotags", help="CSV with file, latitude, longitude[, compass] (default: EXIF GPS)")
    p.add_argument("--out", required=True)
    p.add_argument("--classes", help="comma-separated class names in order (default: those found)")
    p.add_argument("--test-fraction", type=float, default=0.26, help="share held out for testing (default 0.26)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--declination", type=float, default=0.0,
                   help="degrees east, to turn true EXIF image directions magnetic")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("merge", help="simulated data sets of several worlds -> one detection data set",
                       description="Merge simulated (COCO) detection data sets with the same categories into "
                       "one, to train a detector across worlds: images hard-linked (else copied) as "
                       "<source folder>-<name>, fresh ids, each source's own train/test split kept. No "
                       "geotags.csv or landmarks.json: the localizers refuse a merged set.")
    p.add_argument("sources", nargs="+", metavar="DIR", help="data set folders (edge simulate dataset), "
                   "at least two, with distinct folder names")
    p.add_argument("--out", required=True, metavar="OUT", help="a new or empty folder")
    p.add_argument("--force", action="store_true", help="write into an existing non-empty OUT (its data set "
                   "files are replaced)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_merge)


def cmd_record(args) -> int:
    from edge.record import record

    from edge.intrinsics import CameraIntrinsics

    from edge.lever_arm import LeverArm

    intrinsics = CameraIntrinsics.load(args.intrinsics) if args.intrinsics else None
    for name, value in (("--camera-forward-m", args.camera_forward_m), ("--camera-left-m", args.camera_left_m)):
        if not (abs(value) <= 10.0):
            raise ValueError(f"{name} {value}: metres, -10..10")
    if args.camera_height_m is not None and not 0.0 < args.camera_height_m <= 20.0:
        raise ValueError(f"--camera-height-m {args.camera_height_m}: metres above the ground, 0..20")
    stop = stop_on_signals()
    eprint(f"edge record -> {args.out}; Ctrl-C to stop")
    stats = record(args.out, args.camera, args.gps, args.baud, args.compass, args.duration, stop, eprint,
                   args.keep_size, intrinsics, LeverArm(args.camera_forward_m, args.camera_left_m),
                   camera_height_m=args.camera_height_m)
    eprint(f"edge record: {stats.frames} frames, {stats.nmea_bytes} NMEA bytes, {stats.compass_samples} compass "
           f"samples -> {args.out}")
    for err in dict.fromkeys(stats.errors):
        eprint(f"edge record: warning: {err} ({stats.errors.count(err)}x)")
    return 0


def cmd_gopro(args) -> int:
    with needs_extra("edge import gopro", "tools"):
        from edge_tools.importers.gopro import import_gopro

    summary = import_gopro(args.file, args.out, args.keep_size, progress=eprint, with_gps=not args.no_gps)
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['frames']} frames ({summary['video_s']} s), {summary['gps_fixes']} GPS fixes, "
              f"{summary['magnetometer_samples']} magnetometer samples -> {args.out}")
    return 0


def cmd_dataset(args) -> int:
    with needs_extra("edge import dataset", "tools"):
        from edge_tools.importers.dataset import import_dataset

    classes = [c.strip() for c in args.classes.split(",")] if args.classes else None
    summary = import_dataset(args.images, args.boxes, args.out, args.geotags, classes, args.test_fraction, args.seed,
                             args.declination)
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['images']} images ({summary['train']} train / {summary['test']} test), {summary['boxes']} boxes "
              f"of {len(summary['classes'])} classes, {summary['geotagged']} geotagged -> {args.out}")
    return 0


def cmd_merge(args) -> int:
    with needs_extra("edge import merge", "tools"):
        from edge_tools.detection.merge import merge_detection_sets

    n = len(args.sources)
    eprint(f"edge import merge: {n} data set{'' if n == 1 else 's'} -> {args.out}")
    summary = merge_detection_sets(args.sources, args.out, args.force, progress=eprint)
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['images']} images ({summary['train']} train / {summary['test']} test), {summary['boxes']} "
              f"boxes of {len(summary['classes'])} classes from {len(summary['sources'])} data sets "
              f"({summary['linked']} linked, {summary['copied']} copied) -> {args.out}")
    return 0
