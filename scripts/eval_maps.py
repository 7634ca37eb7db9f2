"""Maps from simulated survey drives (issue 13): render the surveys (where missing), build each
map with ``edge map build``, measure its georegistration against the simulator's truth, replay
repeat drives against it and record the figures (commit, machine, command) as JSON.

    .venv/bin/python scripts/eval_maps.py [--maps one,three,rtk] [--repeat clear-s61,urban-canyon-s62]
        [--render-only] [--record docs/results/maps.json] [--workers 2]

Maps: ``one``: one consumer-GPS survey per area (seeds 100: area1, 101: area2); ``three``: three
per area (100, 102, 104; 101, 103, 105); ``rtk``: seeds 100 and 101 with an RTK-grade receiver.
Surveys are rendered at 5 frames/s (keyframes come every metre at 1.2 m/s). Repeat drives are the
issue-12 fresh sessions (seeds 61: area2, 62: area1; 120 s), never used for tuning. Simulated: the
filter's GPS model matches the simulated receiver's.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from eval_loop import provenance  # noqa: E402

SURVEY_S = {0: 340, 1: 270}            # by area (seed % 2): the route's length at walking speed
MAPS = {"one": [(100, "consumer"), (101, "consumer")],
        "three": [(s, "consumer") for s in (100, 102, 104, 101, 103, 105)],
        "rtk": [(100, "rtk"), (101, "rtk")]}
REPEAT = ("clear-s61", "clear-s62", "urban-canyon-s61", "urban-canyon-s62", "outage-s61", "outage-s62")


def edge(*a) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *map(str, a)], cwd=ROOT, text=True,
                          capture_output=True)


def survey_path(sessions: Path, seed: int, grade: str) -> Path:
    return sessions / f"survey-s{seed}{'' if grade == 'consumer' else '-' + grade}.mcap"


def render(sessions: Path, seed: int, grade: str, workers: int) -> Path:
    path = survey_path(sessions, seed, grade)
    if path.exists():
        return path
    print(f"simulating {path.name} ({SURVEY_S[seed % 2]} s at 5 frames/s)...", file=sys.stderr, flush=True)
    tmp = path.with_suffix(".partial.mcap")
    r = edge("simulate", "session", "--scenario", "survey", "--seed", seed, "--duration", SURVEY_S[seed % 2],
             "--camera-hz", 5, "--gps-grade", grade, "--out", tmp, "--workers", workers)
    if r.returncode:
        raise SystemExit(r.stderr)
    tmp.rename(path)
    return path


def georegistration(map_dir: Path, surveys: list[Path]) -> dict:
    """Keyframe positions and landmarks against the simulator's truth (m)."""
    from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic
    from edge.loop.playback import session_start_ns
    from edge.map.folder import MapFolder
    from edge.session.channels import truth
    from edge.session.reader import SessionReader

    m = MapFolder.load(map_dir)
    kf = np.load(map_dir / "keyframes.npz")
    errs = []
    for si, path in enumerate(surveys):
        reader = SessionReader(path)
        tr = truth(reader)
        lat, lon = local_to_geodetic(tr["east_m"], tr["north_m"], Datum(**reader.metadata["datum"]))
        e, n = geodetic_to_local(lat, lon, m.datum)
        t = (tr["t_ns"] - session_start_ns(reader)) / 1e9
        for pose, name in zip(kf["poses"], kf["names"], strict=True):
            s, tt = str(name).split("-")
            if int(s[1:]) == si:
                errs.append(float(np.hypot(pose[0] - np.interp(float(tt), t, e), pose[1] - np.interp(float(tt), t, n))))
    world = json.loads((ROOT / "models" / "landmarks-sim.json").read_text())
    wd = Datum(**world["datum"])
    lm = json.loads(m.file("landmarks").read_text())["landmarks"]
    lerr = []
    for row in lm:
        lat, lon = local_to_geodetic(row["east_m"], row["north_m"], m.datum)
        e, n = geodetic_to_local(lat, lon, wd)
        d = [float(np.hypot(e - w["east_m"], n - w["north_m"])) for w in world["landmarks"] if w["cls"] == row["cls"]]
        lerr.append(min(d) if d else float("nan"))
    e = np.array(errs)
    le = np.array(lerr)
    return {"keyframes": len(e), "keyframe_error_m": {"mean": float(e.mean()), "p95": float(np.percentile(e, 95))},
            "landmarks": len(le), "landmark_error_m": {"mean": float(np.nanmean(le)) if len(le) else None,
                                                       "median": float(np.nanmedian(le)) if len(le) else None},
            "true_landmarks": len(world["landmarks"])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions"))
    ap.add_argument("--out", default=str(ROOT / "out" / "maps"))
    ap.add_argument("--maps", default="one,three,rtk")
    ap.add_argument("--repeat", default=",".join(REPEAT))
    ap.add_argument("--render-only", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--record")
    args = ap.parse_args()
    sessions, out = Path(args.sessions), Path(args.out)
    command = "python scripts/eval_maps.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    where = provenance(ROOT, command)
    names = [m for m in args.maps.split(",") if m]
    for name in names:
        for seed, grade in MAPS[name]:
            render(sessions, seed, grade, args.workers)
    if args.render_only:
        return 0
    results = {}
    for name in names:
        surveys = [survey_path(sessions, s, g) for s, g in MAPS[name]]
        map_dir = out / name
        if map_dir.exists():
            import shutil
            shutil.rmtree(map_dir)
        print(f"building map {name} from {len(surveys)} surveys...", file=sys.stderr, flush=True)
        r = edge("map", "build", *surveys, "--out", map_dir, "--json")
        if r.returncode:
            raise SystemExit(r.stderr)
        build = json.loads(r.stdout)
        entry = {"surveys": [p.name for p in surveys], "build": build, "truth": georegistration(map_dir, surveys),
                 "repeat": {}}
        for rep_name in [x for x in args.repeat.split(",") if x]:
            print(f"  replaying {rep_name} against {name}...", file=sys.stderr, flush=True)
            r = edge("replay", (sessions / f"{rep_name}.mcap").resolve(), "--map", map_dir, "--json", "--quiet",
                     "--report", out / f"{name}-{rep_name}")
            if r.returncode:
                raise SystemExit(r.stderr)
            rep = json.loads(r.stdout)
            entry["repeat"][rep_name] = {k: rep[k] for k in ("fused", "gps", "vision", "vision_fused", "map", "frames",
                                                              "degradation", "nis", "latency_measured_ms",
                                                              "realtime_factor")}
        results[name] = entry
    print("| map | keyframe error vs truth mean / p95 (m) | repeat drive | vision landmarks mean / p95 (m) | "
          "vision place mean (m) | wrong-place fixes fused | fused mean / max (m) | GPS mean (m) | vision rate (Hz) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, e in results.items():
        k = e["truth"]["keyframe_error_m"]
        for rn, rep in e["repeat"].items():
            v = rep["vision"].get("landmarks", {}).get("position_error_m", {})
            pl = rep["vision"].get("place", {}).get("position_error_m", {})
            f, g = rep["fused"]["position_error_m"], rep["gps"]["position_error_m"]

            def fm(x, d=2):
                return "-" if x is None else f"{x:.{d}f}"
            print(f"| {name} | {fm(k['mean'])} / {fm(k['p95'])} | {rn} | {fm(v.get('mean'))} / {fm(v.get('p95'))} | "
                  f"{fm(pl.get('mean'))} | {rep['vision_fused']['wrong_place']} of {rep['vision_fused']['n']} | "
                  f"{fm(f['mean'])} / {fm(f['max'], 1)} | {fm(g['mean'])} | {fm(rep['frames']['vision_rate_hz'], 1)} |")
    if args.record:
        target = Path(args.record)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps({**where, "simulated": True, "filter_tuned_to_simulator":
                                      "partly: the GPS bias model matches the simulated receiver's",
                                      "maps": results}, indent=1, default=float) + "\n")
        print(f"wrote {target}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
