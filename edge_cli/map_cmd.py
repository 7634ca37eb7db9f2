"""``edge map build`` and ``edge map info``: a user's own street, from survey drives."""

from __future__ import annotations

import sys

from .common import eprint, needs_extra, print_json


def register(groups) -> None:
    m = groups.add_parser("map", help="build a map from survey drives; describe a map")
    sub = m.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    p = sub.add_parser("build", help="survey sessions (edge record, edge import gopro) -> a map folder")
    p.add_argument("sessions", nargs="+", metavar="SESSION.mcap")
    p.add_argument("--out", required=True, metavar="MAPDIR", help="a new folder")
    p.add_argument("--models", default="models", help="the models folder (its detector finds the landmarks)")
    p.add_argument("--intrinsics", metavar="FILE.json", help="camera intrinsics (edge calibrate camera) where the "
                   "sessions carry none")
    p.add_argument("--declination", type=float, help="magnetic declination, degrees east, where the sessions "
                   "do not state it")
    p.add_argument("--spacing-m", type=float, default=1.0, help="a keyframe every this much travel (default 1 m)")
    p.add_argument("--radius-m", type=float, default=15.0, help="footprint radius about each keyframe (default 15 m)")
    p.add_argument("--camera-height-m", type=float, default=None,
                   help="the camera's height above the ground (m; default: each session's own, else 1.25)")
    p.add_argument("--no-structure", action="store_true",
                   help="skip structure from motion (COLMAP; the mapping extra): no 3D points, so no `structure` "
                        "localization against the map")
    p.add_argument("--seed", type=int, default=0, help="the reconstruction's random seed (default 0)")
    p.add_argument("--threads", type=int, default=-1, metavar="N",
                   help="COLMAP's threads (default: every core); 1 gives the same map from the same surveys, bit "
                        "for bit, at the cost of build time")
    p.add_argument("--refine-intrinsics", action="store_true",
                   help="for a camera never calibrated (nominal intrinsics): the structure from motion refines its "
                        "focal length and two radial distortion terms from the survey, and the map's 3D points "
                        "keep that camera (a calibration, edge calibrate camera, is better where one can be made)")
    p.add_argument("--name", help="the map's name (default: the folder's)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_build)
    p = sub.add_parser("info", help="a map's manifest, checked, and its report")
    p.add_argument("map", metavar="MAPDIR")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)


def cmd_build(args) -> int:
    from edge.intrinsics import CameraIntrinsics
    from edge_tools.mapping.build import build_map
    from edge_tools.mapping.report import report_json, reprojection_text, write_report

    with needs_extra("edge map build (its report)", "tools"):
        import matplotlib  # noqa: F401
    if not args.no_structure:
        with needs_extra("edge map build's structure from motion (or --no-structure)", "mapping"):
            import pycolmap  # noqa: F401
    intr = CameraIntrinsics.load(args.intrinsics) if args.intrinsics else None
    result = build_map(args.sessions, args.out, args.models, intrinsics=intr, declination_deg=args.declination,
                       spacing_m=args.spacing_m, radius_m=args.radius_m, camera_height_m=args.camera_height_m,
                       name=args.name, command="edge " + " ".join(sys.argv[1:]),
                       structure=not args.no_structure, seed=args.seed, threads=args.threads,
                       refine_intrinsics=args.refine_intrinsics,
                       progress=eprint if not args.json else (lambda *_: None))
    files = write_report(result, args.out)
    rep = report_json(result)
    if args.json:
        print_json(rep)
    else:
        g = rep["georegistration_residual_m"]
        lm = rep["landmarks"]
        print(f"map {args.out}: {rep['keyframes']} keyframes, {lm['landmarks']} landmarks, footprint "
              f"{rep['footprint_area_m2']:.0f} m^2, {rep['bytes'] / 1e6:.1f} MB in {rep['seconds']:.0f} s; survey GPS "
              f"about its track {g['mean']:.2f} m mean ({rep['gps_refused']} of {rep['gps_fixes']} fixes refused); "
              f"report {files[1]}")
        sfm = rep.get("structure")
        if sfm:
            print(f"structure: {sfm['points']} 3D points, {sfm['keyframes_registered']} of {rep['keyframes']} keyframes "
                  f"reconstructed in {sfm['models']} model(s), reprojection {reprojection_text(sfm['reprojection_error_px'])}, "
                  f"centres {sfm['centre_to_geotag_m']['mean'] or 0:.2f} m from their geotags (mean)")
    return 0


def cmd_info(args) -> int:
    import json
    from pathlib import Path

    from edge.map.folder import MapFolder

    m = MapFolder.load(args.map)
    report = Path(args.map) / "report.json"
    info = {"map": str(m.root), "name": m.name, "datum": m.datum.__dict__, "declination_deg": m.declination_deg,
            "camera": m.camera, "footprint": {"keyframes": len(m.footprint.points_en), "radius_m": m.footprint.radius_m,
                                              "bounds_en": m.footprint.bounds_en},
            "files": m.manifest["files"], "built": m.manifest.get("built"), "stats": m.manifest.get("stats"),
            "checked": "every file's sha256 matches the manifest"}
    if report.is_file():
        info["report"] = str(report)
    if args.json:
        print_json(info)
    else:
        s = info["stats"] or {}
        print(f"{m.name} ({m.root}): datum {m.datum.lat_deg:.6f}, {m.datum.lon_deg:.6f}; "
              f"{s.get('keyframes')} keyframes, {(s.get('landmarks') or {}).get('landmarks')} landmarks, footprint "
              f"{s.get('footprint_area_m2', 0):.0f} m^2; built {(info['built'] or {}).get('date')} from "
              f"{len((info['built'] or {}).get('sessions', []))} session(s); files checked")
        sfm = s.get("structure")
        print(f"structure: {sfm['points']} 3D points from {sfm['keyframes_registered']} keyframes ({sfm['engine']})"
              if sfm and "structure" in info["files"] else "structure: none (localization by place and landmarks)")
        print(json.dumps(info["files"], indent=1))
    return 0
