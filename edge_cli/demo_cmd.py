"""``edge demo``: the product, start to finish, then its hardware-facing parts.

The main job: simulate an urban-canyon session of the paper's setting (camera, a GPS whose fixes
jump 10-60 m near facades, an HMC5883L compass) and replay it through the loop with the shipped
models, as ``edge replay`` does: GPS alone, each vision method and the fused fix against the
truth, the health monitor against the labelled jumps, the plots and an output session for
Foxglove. Then a user's own street: a survey drive of the same area, its map (``edge map
build``), and the session replayed against that map (``--no-map`` leaves this out). Then:

1. Inspect a real GPS recording (the paper's receiver, a GlobalSat BU-353-S4, when
   ../shared/data is present; otherwise the project's own sample recording).
2. Re-emit its fixes as a GPS receiver on a pseudo-terminal and read them back with the
   serial GPS reader, as an autopilot or gpsd would; compare what came back.
3. Calibrate a compass from a sphere recording and replay recorded motions through the
   HMC5883L emulator and the real driver to headings.
4. (``--detector``) Detect landmarks with the shipped int8 detectors in freshly simulated
   images of another street, and print Table 1 beside the paper's.
Plots and JSON go to --out.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from pathlib import Path

from .common import needs_extra

# The project's own sample recording (in a checkout; tests/data is not installed).
SAMPLE_NMEA = Path("tests") / "data" / "nmea" / "koganei-walk.nmea"


def register(groups) -> None:
    p = groups.add_parser("demo", help="simulate an urban-canyon drive and replay it through the loop; "
                                       "then GPS in and out, the compass")
    p.add_argument("--out", default="demo-out", help="folder for plots and JSON (default demo-out)")
    p.add_argument("--speed", type=float, default=10.0, help="GPS re-emission speed factor (default 10)")
    p.add_argument("--session-s", type=float, default=120.0, help="length of the simulated session (default 120 s)")
    p.add_argument("--seed", type=int, default=42, help="the session's seed (default 42)")
    p.add_argument("--models", help="models folder (default: the shipped)")
    p.add_argument("--detector", action="store_true", help="also check the detectors on images of another street")
    p.add_argument("--no-map", action="store_true",
                   help="leave out the survey drive, its map and the replay against it")
    p.add_argument("--detector-images", type=int, choices=(16, 120), default=120,
                   help="new simulated images for the detector check (default 120)")
    p.set_defaults(func=cmd_demo)


def _heading(title: str) -> None:
    print(f"\n== {title} " + "=" * max(0, 70 - len(title)), flush=True)


def demo_gps(out: Path, speed: float) -> dict:
    import numpy as np

    from edge.geodesy import haversine_m
    from edge_tools.paths import PROJECT_ROOT, shared_data_dir
    from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader
    from firmware_bridge.nmea.reader import read_nmea_file
    from firmware_bridge.nmea_out.emitter import NmeaEmitter, replay_fixes
    from firmware_bridge.nmea_out.sinks import PtySink

    from .nmea_cmd import inspect_file, inspection_table

    data = shared_data_dir() / "nmea" / "gpsd" / "bu353s4.log"
    log_path = data if data.exists() else PROJECT_ROOT / SAMPLE_NMEA
    _heading(f"then, the hardware-facing parts. 1. inspect {log_path.name}")
    print(inspection_table(inspect_file(str(log_path))))
    sent_fixes = [f for f in read_nmea_file(log_path).fixes if f.has_fix]

    _heading(f"2. re-emit {len(sent_fixes)} fixes on a pseudo-terminal at {speed:g}x and read them back")
    workdir = Path(tempfile.mkdtemp(prefix="edge-demo-"))
    link = workdir / "gps"
    sink = PtySink(link)
    emitter = NmeaEmitter([sink], rate_hz=10.0)
    reader = SerialGpsReader(GpsSerialConfig(str(link)))
    stop = threading.Event()
    received = []

    def read():
        for fix in reader.fixes(stop):
            if fix.has_fix:
                received.append(fix)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    while reader.stats.state not in ("detecting", "connected") and thread.is_alive():
        time.sleep(0.01)  # the port is open: nothing sent from now on is flushed
    started = time.monotonic()
    replay_fixes(emitter, sent_fixes, threading.Event(), speed=speed)
    time.sleep(0.5)
    stop.set()
    thread.join(timeout=5)
    emitter.close()
    workdir.rmdir()
    n = min(len(sent_fixes), len(received))
    errors = [haversine_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
              for a, b in zip(sent_fixes[-n:], received[-n:])] if n else [float("nan")]
    result = {
        "log": str(log_path), "sent": len(sent_fixes), "received": len(received),
        "baud_detected": reader.stats.baud, "seconds": round(time.monotonic() - started, 2),
        "max_position_difference_m": float(np.max(errors)),
        "rejected_by_reader": dict(reader.reader.stats.rejected),
    }
    print(f"  {sink.describe()}; reader detected {reader.stats.baud} baud")
    print(f"  sent {result['sent']} fixes, received {result['received']}, "
          f"largest position difference {result['max_position_difference_m'] * 1000:.3f} mm")
    return result


def _synthetic_sphere(path: Path) -> None:
    """A sphere sweep of a distorted field, for when no real recording is at hand."""
    import numpy as np

    from firmware_bridge.compass.recording import CountsRecording, save_counts_csv

    rng = np.random.default_rng(7)
    directions = rng.normal(size=(3000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    soft = np.array([[1.08, 0.04, 0.0], [0.04, 0.93, 0.02], [0.0, 0.02, 1.0]])
    field = directions * 0.46 @ soft.T + np.array([0.05, -0.11, 0.02]) + rng.normal(0, 0.002, (3000, 3))
    counts = np.rint(field * 1090).astype(int)
    save_counts_csv(path, CountsRecording(np.arange(3000) / 75.0, counts, 1090.0, ("synthetic sphere sweep",)))


def demo_compass(out: Path) -> dict:
    import numpy as np

    from edge.compass.calibration import fit_calibration
    from edge.compass.replay import replay_recording
    from edge_tools.compass.plots import plot_calibration, plot_heading
    from edge_tools.paths import shared_data_dir
    from firmware_bridge.compass.recording import load_counts_csv

    folder = shared_data_dir() / "compass" / "hmc5883l"
    sphere = folder / "set-2__full-sphere.csv"
    motions = [folder / "set-2__pan-along-z-pointing-up.csv",
               folder / "set-2__unmoved-with-x-pointing-forward-10min.csv"]
    if not sphere.exists():
        sphere = out / "synthetic-sphere.csv"
        _synthetic_sphere(sphere)
        motions = [sphere]
    _heading(f"3. calibrate a compass from {sphere.name}")
    recording = load_counts_csv(sphere)
    cal = fit_calibration(recording.gauss, source=str(sphere))
    cal.save(out / "compass-calibration.json")
    plot_calibration(recording.gauss, cal, out / "compass-calibration.png")
    print(f"  {cal.method} fit: offset {np.round(cal.offset_ga * 100, 2)} uT, field {cal.field_ga * 100:.1f} uT, "
          f"residual {cal.residual_rms * 100:.2f}%, coverage {cal.coverage * 100:.0f}%")
    results = {"calibration": cal.to_json(), "replays": []}
    _heading("3b. replay recorded motions through the HMC5883L emulator and driver")
    for motion in motions:
        replay = replay_recording(motion, "hmc5883l", cal)
        s = replay.summary()
        results["replays"].append(s)
        png = out / f"heading-{motion.stem}.png"
        plot_heading(np.array([r.t for r in replay.readings]), replay.heading_mag_deg,
                     np.array([r.microtesla for r in replay.readings]), motion.name, png)
        print(f"  {motion.name}: {s['samples']} samples, heading {s['heading_start_deg']:.1f} -> "
              f"{s['heading_end_deg']:.1f}, swing {s['swing_deg']:.1f}, std {s['heading_std_deg']:.2f} deg "
              f"-> {png}")
    return results


def demo_replay(out: Path, seconds: float, seed: int, models: str) -> dict:
    import numpy as np

    from edge.loop.replay import replay_session
    from edge_tools.replay_report import build_report, comparison_table, save_report, write_plots
    from sim.session import generate_session

    path = out / "urban-canyon.mcap"
    _heading(f"the product: simulate a {seconds:g} s urban-canyon session (seed {seed})")
    summary = generate_session(path, "urban-canyon", seconds, seed=seed, progress=print)
    for span in summary["labels"]:
        extra = f", jump {np.hypot(*span['offset_en']):.0f} m" if span.get("offset_en") else ""
        print(f"  labelled: {span['sensor']} {span['kind']} {span['start_s']:.1f}-{span['end_s']:.1f} s{extra}")
    _heading("replay it through the loop with the shipped models (edge replay --fast)")
    run = replay_session(path, models_dir=models, out_mcap=out / "urban-canyon-out.mcap")
    report = build_report(run)
    save_report(report, out)
    files = write_plots(run, report, out)
    print(comparison_table(report))
    print(f"  -> {', '.join(str(f) for f in files)}, {out / 'replay.json'}")
    print(f"  Foxglove: open {path} and {out / 'urban-canyon-out.mcap'} together")
    return {k: report[k] for k in ("fused", "gps", "vision", "degradation", "realtime_factor", "latency_ms")}


def demo_map(out: Path, session: Path, seed: int, models: str) -> dict:
    """A user's own street: a survey drive of the session's area, its map (edge map build) and the
    session replayed against that map."""
    from edge.loop.config import LoopConfig
    from edge.loop.replay import replay_session
    from edge_tools.mapping.build import build_map
    from edge_tools.mapping.report import report_json, write_report
    from edge_tools.replay_report import build_report, comparison_table, save_report, write_plots
    import math

    from sim.motion import survey_duration_s
    from sim.session import WORLD_SEED, generate_session
    from sim.world import build_world

    survey_seed = 200 + seed % 2              # the same area as the session
    world = build_world(WORLD_SEED)
    area = world.areas[survey_seed % 2]
    survey_s = math.ceil(survey_duration_s(area, world.crossings.get(area.name, []), survey_seed))
    path = out / "survey.mcap"
    _heading(f"a user's own street: a {survey_s:g} s survey drive of {area.name}'s sidewalks (seed {survey_seed}, "
             "5 frames/s), its map")
    generate_session(path, "survey", survey_s, seed=survey_seed, camera_hz=5.0, progress=print)
    map_dir = out / "street-map"
    if map_dir.exists():
        import shutil
        shutil.rmtree(map_dir)
    result = build_map([path], map_dir, models, progress=print, command="edge demo")
    files = write_report(result, map_dir)
    built = report_json(result)
    sfm = built.get("structure") or {}
    print(f"  map {map_dir}: {built['keyframes']} keyframes, {built['landmarks']['landmarks']} landmarks, "
          f"{sfm.get('points', 0)} 3D points (structure from motion); report {files[1]}")
    _heading("the urban-canyon session replayed against that map (edge replay --map)")
    cfg = LoopConfig()
    cfg.vision.map = str(map_dir)
    # the fused method, its place match and the PnP pose against the map's 3D points (shown, not
    # fused: on a one-survey map it carries the survey GPS's bias, docs/maps.md); not the `edge`
    # diagnostic, whose association search on a triangulated map can take seconds a frame
    cfg.vision.methods = ["place", "landmarks", "structure"]
    cfg.vision.on_map = "configured"
    run = replay_session(session, cfg, models_dir=models)
    report = build_report(run)
    replay_dir = out / "against-map"
    save_report(report, replay_dir)
    write_plots(run, report, replay_dir)
    print(comparison_table(report))
    return {"map": built, "replay": {k: report[k] for k in ("fused", "gps", "vision", "vision_fused", "map")}}


def demo_detector(out: Path, images: int = 120) -> dict:
    from edge.detection.runtime import Detector
    from edge_tools.detection.datasets import load_detection_set
    from edge_tools.detection.evaluation import PAPER_TABLE1, evaluate_detector, format_table1
    from edge_tools.detection.report import draw_examples, plot_pr_curves
    from edge_tools.paths import PROJECT_ROOT
    from sim.dataset import generate_dataset

    models = PROJECT_ROOT / "models"
    shipped = [m for m in ("edge-sim", "paper-sim") if (models / f"detector-{m}.int8.onnx").is_file()]
    _heading(f"4. detect landmarks in {images} images of another simulated world with the shipped int8 detectors")
    if not shipped:
        print("  no shipped detectors in models/ (edge train detector makes them)")
        return {}
    data = out / "detector-check"
    # World seed 101: another street (facades, textures, landmark placements) than the
    # seed-0 world the detectors were trained in, so this measures how far they generalise.
    generate_dataset(data, 101, "small" if images > 16 else "tiny", progress=None)
    ds = load_detection_set(data, "all")
    report = {}
    for name in shipped:
        det = Detector(models / f"detector-{name}.int8.onnx", threads=2)
        res = evaluate_detector(det, ds, keep=True)
        gts, dets = res.pop("_gts"), res.pop("_dets")
        print(f"  {name} (int8), {res['images']} images, {res['ms_per_image']:.1f} ms per image:")
        print("    " + format_table1(res, PAPER_TABLE1).replace("\n", "\n    "))
        plot_pr_curves(gts, dets, det.classes, out / f"detector-{name}-pr.png", title=f"{name} int8, new images")
        draw_examples(ds, gts, dets, det.classes, out / f"detector-{name}-examples.png", n=8)
        report[name] = {k: res[k] for k in ("map50", "map70", "images", "ms_per_image")}
    print(f"  -> {out}/detector-*-pr.png, {out}/detector-*-examples.png")
    return report


def cmd_demo(args) -> int:
    with needs_extra("edge demo", "sim", "tools"):
        import matplotlib  # noqa: F401  (every part writes plots)

        import sim.dataset  # noqa: F401
        import sim.session  # noqa: F401
        from edge_tools.paths import PROJECT_ROOT, shared_data_dir
    models = args.models or str(PROJECT_ROOT / "models")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"edge demo: real recordings from {shared_data_dir()} "
          f"({'present' if shared_data_dir().exists() else 'absent: using project samples'})")
    report = {"replay": demo_replay(out, args.session_s, args.seed, models)}
    if not args.no_map:
        report["map"] = demo_map(out, out / "urban-canyon.mcap", args.seed, models)
    report.update(gps=demo_gps(out, args.speed), compass=demo_compass(out))
    if args.detector:
        report["detector"] = demo_detector(out, args.detector_images)
    (out / "demo.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    _heading("done")
    print(f"  report {out / 'demo.json'}; plots in {out}/")
    ok = report["gps"]["received"] >= report["gps"]["sent"] * 0.95
    return 0 if ok else 1
