"""Maps from simulated survey drives (issue 13): render the surveys (where missing), build each
map with ``edge map build``, measure its georegistration against the simulator's truth, replay
repeat drives against it and record the figures (commit, machine, command) as JSON.

    .venv/bin/python scripts/eval_maps.py [--maps one,three,rtk] [--repeat clear-s61,urban-canyon-s62]
        [--render-only] [--record docs/results/maps.json] [--workers 2] [--threads 1]

Each map is built with COLMAP on ``--threads`` (default 1: the same map from the same surveys, bit
for bit, so the record can be made again; every core builds faster and differently each time).

Maps: ``one``: one consumer-GPS survey per area (seeds 100: area1, 101: area2); ``three``: three
per area (100, 102, 104; 101, 103, 105); ``rtk``: seeds 100 and 101 with an RTK-grade receiver.
Surveys are rendered at 5 frames/s, as long as each seed's route takes (keyframes come every metre at 1.2 m/s). Repeat drives are the
issue-12 fresh sessions (seeds 61: area2, 62: area1; 120 s), never used for tuning. Simulated: the
filter's GPS model matches the simulated receiver's.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from eval_loop import provenance  # noqa: E402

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
    from sim.motion import survey_duration_s
    from sim.world import build_world
    world = build_world(0)
    area = world.areas[seed % 2]
    seconds = math.ceil(survey_duration_s(area, world.crossings.get(area.name, []), seed))
    print(f"simulating {path.name} ({seconds} s at 5 frames/s)...", file=sys.stderr, flush=True)
    tmp = path.with_suffix(".partial.mcap")
    r = edge("simulate", "session", "--scenario", "survey", "--seed", seed, "--duration", seconds,
             "--camera-hz", 5, "--gps-grade", grade, "--out", tmp, "--workers", workers)
    if r.returncode:
        raise SystemExit(r.stderr)
    tmp.rename(path)
    return path


def georegistration(map_dir: Path, surveys: list[Path]) -> dict:
    """Keyframe positions and landmarks against the simulator's truth (m)."""
    from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic
    from edge.lever_arm import LeverArm, session_lever_arm
    from edge.loop.playback import session_start_ns
    from edge.map.folder import MapFolder
    from edge.session.channels import truth
    from edge.session.reader import SessionReader

    m = MapFolder.load(map_dir)
    kf = np.load(map_dir / "keyframes.npz")
    centres = kf["centres"] if "centres" in kf.files else None
    errs, serrs = [], []
    for si, path in enumerate(surveys):
        reader = SessionReader(path)
        arm = session_lever_arm(reader.metadata) or LeverArm()
        tr = truth(reader)
        lat, lon = local_to_geodetic(tr["east_m"], tr["north_m"], Datum(**reader.metadata["datum"]))
        e, n = geodetic_to_local(lat, lon, m.datum)
        t = (tr["t_ns"] - session_start_ns(reader)) / 1e9
        heading = np.degrees(np.unwrap(np.radians(tr["heading_true_deg"])))
        for k, (pose, name) in enumerate(zip(kf["poses"], kf["names"], strict=True)):
            s, tt = str(name).split("-")
            if int(s[1:]) != si:
                continue
            # the keyframe is the camera's pose: the truth moved out by the lever arm
            ce, cn = arm.camera_from_robot(float(np.interp(float(tt), t, e)), float(np.interp(float(tt), t, n)),
                                           float(np.interp(float(tt), t, heading)))
            errs.append(float(np.hypot(pose[0] - ce, pose[1] - cn)))
            if centres is not None and not np.isnan(centres[k, 0]):
                serrs.append(float(np.hypot(centres[k, 0] - ce, centres[k, 1] - cn)))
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
    se = np.array(serrs)
    return {"keyframes": len(e), "keyframe_error_m": {"mean": float(e.mean()), "p95": float(np.percentile(e, 95))},
            "reconstructed_keyframes": len(se),
            "reconstructed_error_m": {"mean": float(se.mean()), "p95": float(np.percentile(se, 95))} if len(se) else None,
            "landmarks": len(le), "landmark_error_m": {"mean": float(np.nanmean(le)) if len(le) else None,
                                                       "median": float(np.nanmedian(le)) if len(le) else None},
            "true_landmarks": len(world["landmarks"])}


TARGETS = {"vision_mean_m": 2.5, "vision_p95_m": 6.0, "wrong_place": 0, "fused_canyon_mean_m": 1.5,
           "fused_canyon_max_m": 5.0, "outage_mean_m": 2.5}


def _f(x, d=2):
    return "-" if x is None else f"{x:.{d}f}"


def table(results: dict) -> list[str]:
    lines = ["| map | keyframes: error vs truth mean / p95 (m) | landmarks (true: 23): mapped, median error (m) | "
             "repeat drive | vision (structure) mean / p95 (m) | vision (landmarks) mean / p95 (m) | vision (place) mean (m) | wrong-place fixes fused | "
             "fused mean / max (m) | fused while GPS degraded (m) | fused mean / max, landmarks fused instead (m) | "
             "GPS mean (m) | vision rate (Hz) | visual odometry steps, speed rms (m/s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, e in results.items():
        k, t = e["truth"]["keyframe_error_m"], e["truth"]
        for rn, rep in e["repeat"].items():
            v = rep["vision"].get("landmarks", {}).get("position_error_m", {})
            sv = rep["vision"].get("structure", {}).get("position_error_m", {})
            pl = rep["vision"].get("place", {}).get("position_error_m", {})
            f, g = rep["fused"]["position_error_m"], rep["gps"]["position_error_m"]
            dd = rep.get("fused_during_gps_degradation", {}).get("position_error_m", {})
            ab = (e.get("repeat_landmarks") or {}).get(rn, {}).get("fused", {}).get("position_error_m", {})
            lines.append(f"| {name} | {_f(k['mean'])} / {_f(k['p95'])} | {t['landmarks']}, "
                         f"{_f(t['landmark_error_m']['median'])} | {rn} | {_f(sv.get('mean'))} / {_f(sv.get('p95'))} | "
                         f"{_f(v.get('mean'))} / {_f(v.get('p95'))} | "
                         f"{_f(pl.get('mean'))} | {rep['vision_fused']['wrong_place']} of {rep['vision_fused']['n']} | "
                         f"{_f(f['mean'])} / {_f(f['max'], 1)} | {_f(dd.get('mean'))} | "
                         f"{_f(ab.get('mean'))} / {_f(ab.get('max'), 1)} | {_f(g['mean'])} | "
                         f"{_f(rep['frames']['vision_rate_hz'], 1)} | {_odometry(rep.get('odometry'))} |")
    return lines


def _odometry(o: dict | None) -> str:
    """A repeat drive's visual odometry (issue 12): its steps and speed error, 'off' where it did not run,
    '-' for a record made before it."""
    if not o:
        return "-"
    if not o.get("on") and not o.get("steps"):
        return "off"
    rms = (o.get("speed_error_mps") or {}).get("rms")
    return f"{o['steps']}, {_f(rms, 3)}"


def _ties(t: dict | None) -> str:
    """The build's tie of its models (edge_tools/mapping/tie.py), or '-' for a map built before it."""
    if not t:
        return "-"
    return (f"{t['links']}, {t['models_tied']}, {_f(t['shift_m']['median'])} / {_f(t['shift_m']['max'])}, "
            f"{_f(t['placement_sigma_m']['median'])}")


def _before_odometry(rec: dict) -> list[str]:
    """A warning for a record whose repeat drives were replayed before visual odometry (ebcde5d): the loop
    changed under its fused figures, and the prior that picks vision's candidates with it."""
    old = [name for name, e in rec["maps"].items()
           if any("odometry" not in r for r in e.get("repeat", {}).values())]
    if not old:
        return []
    return [f"**Stale:** the repeat drives against {', '.join(old)} were replayed before visual odometry "
            "(issue 12, `ebcde5d`) changed the loop; their fused figures, and the vision figures that the "
            "filter's prior chose candidates for, are not today's: run `scripts/eval_maps.py` again.", ""]


def write_page(rec: dict, path: Path, record: str = "docs/results/maps.json") -> None:
    lines = ["# Maps from simulated survey drives (issue 13)", "",
             *_before_odometry(rec),
             f"Generated by `python scripts/eval_maps.py --page-only --record {record} --page {_rel(str(path))}` "
             f"from `{record}` (each map's "
             f"commit, date and command under Provenance; {rec['machine']['cpus']} CPUs, {rec['machine']['platform']}). "
             "Simulated: surveys and repeat drives from `sim/`; the filter's GPS model matches the simulated "
             "receiver's.", "",
             "Maps: `one`: one consumer-GPS survey drive per area; `three`: three per area; `rtk`: one per area "
             "with an RTK-grade receiver. Repeat drives: the issue-12 fresh seeds (never used for tuning), 120 s "
             "each (the outage's first 60 s without GPS).", "",
             f"Targets (consumer-GPS maps): vision alone mean <= {TARGETS['vision_mean_m']} m and p95 <= "
             f"{TARGETS['vision_p95_m']} m, wrong-place fixes fused 0, fused urban-canyon mean <= "
             f"{TARGETS['fused_canyon_mean_m']} m and max <= {TARGETS['fused_canyon_max_m']} m, 5-minute outage "
             f"mean <= {TARGETS['outage_mean_m']} m.", "",
             *([f"Not measured in this record: {', '.join(m for m in MAPS if m not in rec['maps'])}.", ""]
               if any(m not in rec["maps"] for m in MAPS) else []),
             *table(rec["maps"]), "",
             "Map builds (2 cores, " + ("with other work running" if rec.get("loaded") else "quiet") + "):", "",
             "| map | surveys | keyframes | landmarks | structure: 3D points, keyframes kept (models kept of all) | "
             "models tied: links, models, shift median / max (m), placement sigma median (m) | "
             "reconstructed keyframes vs truth, mean / p95 (m) | size (MB) | build time (s) | georegistration sigma (m) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, e in rec["maps"].items():
        b = e["build"]
        sf = b.get("structure") or {}
        rk = e["truth"].get("reconstructed_error_m") or {}
        lines.append(f"| {name} | {len(e['surveys'])} | {b['keyframes']} | {b['landmarks']['landmarks']} | "
                     f"{sf.get('points', '-')}, {sf.get('keyframes_registered', '-')} "
                     f"({(sf.get('models') or 0) - (sf.get('models_refused') or 0)} of {sf.get('models', '-')}) | "
                     f"{_ties(sf.get('ties'))} | {_f(rk.get('mean'))} / {_f(rk.get('p95'))} | "
                     f"{b['bytes'] / 1e6:.1f} | {b['seconds']} | {b.get('georegistration_sigma_m', '-')} |")
    lines += ["", "Provenance per map:", ""]
    for name, e in rec["maps"].items():
        pv = e.get("provenance") or rec
        lines.append(f"- `{name}`: commit `{pv['commit'][:7]}`{' (uncommitted changes)' if pv['dirty'] else ''}, "
                     f"{pv['date_utc']}, `{pv['command']}`")
    lines += ["", f"![vision and fused errors per map]({path.with_suffix('.png').name})", ""]
    path.write_text("\n".join(lines))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(10, 4.5))
    labels, vis, fused, gps = [], [], [], []
    for name, e in rec["maps"].items():
        for rn, r in e["repeat"].items():
            labels.append(f"{name}\n{rn}")
            fused_method = r.get("fused_vision_method", "landmarks").split(" > ")[0]
            vis.append(r["vision"].get(fused_method, r["vision"].get("landmarks", {})).get("position_error_m", {})
                       .get("mean") or 0.0)
            fused.append(r["fused"]["position_error_m"]["mean"] or 0.0)
            gps.append(r["gps"]["position_error_m"]["mean"] or 0.0)
    x = np.arange(len(labels))
    ax.bar(x - 0.27, gps, 0.27, label="GPS alone", color="tab:red")
    ax.bar(x, vis, 0.27, label="vision alone (the fused method: structure where the map holds it)", color="tab:green")
    ax.bar(x + 0.27, fused, 0.27, label="fused", color="tab:blue")
    ax.axhline(TARGETS["vision_mean_m"], color="k", ls=":", lw=1, label="vision target 2.5 m")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("mean position error (m)")
    ax.legend(fontsize=8)
    ax.set_title("repeat drives against maps from simulated surveys")
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=110)
    plt.close(fig)


def _rel(path: str) -> str:
    """``path`` as the docs name it: relative to the repository where it lies inside it."""
    p = Path(path).resolve()
    return p.relative_to(ROOT).as_posix() if p.is_relative_to(ROOT) else str(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions"))
    ap.add_argument("--out", default=str(ROOT / "out" / "maps"))
    ap.add_argument("--maps", default="one,three,rtk")
    ap.add_argument("--repeat", default=",".join(REPEAT))
    ap.add_argument("--render-only", action="store_true")
    ap.add_argument("--replay-args", default="", help="more arguments for edge replay (e.g. '--methods "
                    "place,landmarks': the fused method and its place match only)")
    ap.add_argument("--threads", type=int, default=1, help="COLMAP's threads for each build (default 1: the "
                    "same map from the same surveys, bit for bit; -1: every core, faster, not repeatable)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--replay-workers", type=int, default=2, help="replays run side by side (default 2)")
    ap.add_argument("--ab", action="store_true",
                    help="replay each repeat drive a second time with landmarks fused (no structure): the A/B")
    ap.add_argument("--record", default=str(ROOT / "docs" / "results" / "maps.json"))
    ap.add_argument("--page", default=str(ROOT / "docs" / "results" / "maps.md"))
    ap.add_argument("--page-only", action="store_true", help="the page and plot from the record")
    ap.add_argument("--combine", nargs="+", metavar="RECORD.json",
                    help="merge records of separate runs (each map keeps its own provenance) into --record")
    ap.add_argument("--loaded", action="store_true", help="say the timings were taken with other work running")
    args = ap.parse_args()
    if args.page_only:
        write_page(json.loads(Path(args.record).read_text()), Path(args.page), _rel(args.record))
        return 0
    if args.combine:
        recs = [json.loads(Path(p).read_text()) for p in args.combine]
        out_rec = {**recs[-1], "maps": {}, **({"loaded": True} if args.loaded else {})}
        for r in recs:
            for name, entry in r["maps"].items():
                entry.setdefault("provenance", {k: r[k] for k in ("commit", "dirty", "command", "date_utc", "machine")})
                out_rec["maps"][name] = entry
        Path(args.record).write_text(json.dumps(out_rec, indent=1, default=float) + "\n")
        write_page(out_rec, Path(args.page), _rel(args.record))
        return 0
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
        r = edge("map", "build", *surveys, "--out", map_dir, "--json", "--threads", args.threads)
        if r.returncode:
            raise SystemExit(r.stderr)
        build = json.loads(r.stdout)
        entry = {"surveys": [p.name for p in surveys], "build": build, "truth": georegistration(map_dir, surveys),
                 "repeat": {}, "provenance": {k: where[k] for k in ("commit", "dirty", "command", "date_utc", "machine")}}
        jobs = [(rep_name, key, extra) for rep_name in [x for x in args.repeat.split(",") if x]
                for key, extra in (("repeat", shlex.split(args.replay_args)),
                                   *((("repeat_landmarks", ["--methods", "place,landmarks", "--fuse", "landmarks"]),)
                                     if args.ab else ()))]

        def replay(job, map_dir=map_dir, name=name):
            rep_name, key, extra = job
            print(f"  replaying {rep_name} against {name} ({key})...", file=sys.stderr, flush=True)
            r = edge("replay", (sessions / f"{rep_name}.mcap").resolve(), "--map", map_dir, "--json", "--quiet",
                     "--report", out / f"{name}-{rep_name}-{key}", *extra)
            if r.returncode:
                raise SystemExit(r.stderr)
            return job, json.loads(r.stdout)

        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max(1, args.replay_workers)) as pool:
            for (rep_name, key, _), rep in pool.map(replay, jobs):
                entry.setdefault(key, {})[rep_name] = {
                    k: rep[k] for k in ("fused", "gps", "vision", "vision_fused", "map", "frames", "degradation", "nis",
                                        "latency_measured_ms", "realtime_factor", "fused_during_gps_degradation",
                                        "fused_vision_method", "odometry") if k in rep}
        results[name] = entry
    print("\n".join(table(results)))
    if args.record:
        target = Path(args.record)
        target.parent.mkdir(parents=True, exist_ok=True)
        rec = {**where, "simulated": True, "loaded": args.loaded,
               "filter_tuned_to_simulator": "partly: the GPS bias model matches the simulated receiver's",
               "maps": results}
        if target.is_file():                     # other maps measured by the same commit are kept
            old = json.loads(target.read_text())
            if old.get("commit") == rec["commit"] and not old.get("dirty") and not rec["dirty"]:
                rec["maps"] = {**old["maps"], **results}
        target.write_text(json.dumps(rec, indent=1, default=float) + "\n")
        print(f"wrote {target}", file=sys.stderr)
        write_page(rec, Path(args.page), _rel(args.record))
    return 0


if __name__ == "__main__":
    sys.exit(main())
