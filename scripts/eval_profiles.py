"""Issue 16: the loop on receivers and compasses that the filter does not assume.

    .venv/bin/python scripts/eval_profiles.py [--sessions data/sessions/profiles] [--out out/profiles]
        [--record docs/results/profiles.json] [--simulate-only] [--no-simulate] [--only NAME,...]
        [--camera-hz 10 --camera-on urban-canyon,outage]

Each shipped receiver profile (sim/profiles/: bu353s4, ublox-m8, phone-grade) drives fresh seeds of
urban-canyon (300 s), outage (420 s, the first outage 120 s) and clear (1800 s: the false alarms per
hour), every one on a tilting wheelchair with a compass beside its motors (compass-deck). Two more
drives isolate the compass: the first drive again (the same seed: the same path, GPS and frames)
with compass-mast, and with the level compass of the default profile. And every receiver's drives
again with compass-deck-imu: the same seeds (path, GPS, frames, compass noise and tilt), an MPU-6050
added beside the compass for tilt compensation.

Vision runs on the urban-canyon drives only: its camera at 2 frames/s (vision takes at most 2 a
second, vision.max_rate_hz, so it gets the same frames). The outage and clear drives replay GPS and
compass only (``edge replay --no-camera``). On 2 cores a vision replay takes about 0.6 s per second
of drive, and the clear drives alone would take 1.5 hours. Their figures (spans flagged, delay,
false alarms per hour, heading) are those of the GPS monitor and the compass, without vision's help.

``--camera-hz`` and ``--camera-on`` run the same seeds with the camera at another rate, or on
more scenarios (the sessions then name the rate, e.g. ``ublox-m8-outage-10fps-s92``): visual
odometry is built for 10 frames/s (docs/profiles.md).

Every session is replayed twice: with the shipped configuration (its receiver preset is the default,
bu353s4: a mismatch for the other receivers) and with the receiver's own preset
(``edge replay --receiver NAME``). The table and ``docs/results/profiles.json`` (commit, machine,
command) give, per replay: fused mean and max, the degradation figures (spans flagged, mean delay,
false alarms per hour) and the fused heading's error. A plot (docs/profiles.png) shows fused means
and false alarms per receiver, matched and mismatched.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_loop import provenance  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECEIVERS = ("bu353s4", "ublox-m8", "phone-grade")
DRIVES = (("urban-canyon", 300, None), ("outage", 420, 120), ("clear", 1800, None))
WITH_CAMERA = ("urban-canyon",)     # the other drives replay GPS and compass only (see the docstring)
SEED0 = 81        # fresh: never simulated before issue 16
CAMERA_HZ = 2
TARGETS = {"urban_mean_m": 2.0, "urban_max_m": 8.0, "false_alarms_per_h": 2.0, "heading_mean_deg": 3.0}


def matrix(camera_hz: float = CAMERA_HZ, camera_on=WITH_CAMERA) -> list[dict]:
    """Every session of the measurement: name, scenario, seconds, outage, seed, receiver, compass,
    and whether it has the camera (its scenario in ``camera_on``). A drive with the camera at
    another rate than the measurement's own (2 frames/s), or with the camera where the measurement
    has none, names its rate (``-10fps``): the same seed, so the same path and GPS, with frames."""
    out = []
    for i, receiver in enumerate(RECEIVERS):
        for j, (scenario, seconds, outage) in enumerate(DRIVES):
            seed = SEED0 + 10 * i + j
            out.append({"name": f"{receiver}-{scenario}-s{seed}", "scenario": scenario, "seconds": seconds,
                        "outage": outage, "seed": seed, "receiver": receiver, "compass": "compass-deck"})
    for i, receiver in enumerate(RECEIVERS):   # the same drives, an accelerometer beside the compass
        for j, (scenario, seconds, outage) in enumerate(DRIVES):
            seed = SEED0 + 10 * i + j
            out.append({"name": f"{receiver}-{scenario}-imu-s{seed}", "scenario": scenario, "seconds": seconds,
                        "outage": outage, "seed": seed, "receiver": receiver, "compass": "compass-deck-imu"})
    for compass in ("compass-mast", ""):       # the first drive again, only its compass changed
        out.append({"name": f"bu353s4-urban-canyon-{compass or 'level'}-s{SEED0}", "scenario": "urban-canyon",
                    "seconds": 300, "outage": None, "seed": SEED0, "receiver": "bu353s4", "compass": compass})
    for m in out:
        m["camera"] = m["scenario"] in camera_on
        stem, seed = m["name"].rsplit("-s", 1)
        if m["camera"] and (camera_hz != CAMERA_HZ or m["scenario"] not in WITH_CAMERA):
            m["name"] = f"{stem}-{camera_hz:g}fps-s{seed}"
        elif not m["camera"] and m["scenario"] in WITH_CAMERA:
            m["name"] = f"{stem}-nocam-s{seed}"        # never the camera session's name
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions" / "profiles"))
    ap.add_argument("--out", default=str(ROOT / "out" / "profiles"))
    ap.add_argument("--record", help="write the figures with their provenance to this JSON")
    ap.add_argument("--plot", default=str(ROOT / "docs" / "profiles.png"))
    ap.add_argument("--simulate-only", action="store_true")
    ap.add_argument("--no-simulate", action="store_true")
    ap.add_argument("--only", help="these sessions only (comma-separated names)")
    ap.add_argument("--workers", type=int, default=2, help="rendering processes")
    ap.add_argument("--jobs", type=int, default=2, help="replays at once (default 2)")
    ap.add_argument("--camera-hz", type=float, default=CAMERA_HZ,
                    help=f"the camera rate of the drives that have one (default {CAMERA_HZ}; another rate names its sessions)")
    ap.add_argument("--camera-on", default=",".join(WITH_CAMERA),
                    help=f"the scenarios whose drives have the camera (default {','.join(WITH_CAMERA)})")
    ap.add_argument("--replay-args", default="",
                    help="more arguments for every edge replay (e.g. '--config calib/no-learn-from-vision.toml' for an A/B)")
    ap.add_argument("--from-record", metavar="JSON", help="print the table and draw the plot of a record; replay nothing")
    args = ap.parse_args()
    if args.from_record:
        table = json.loads(Path(args.from_record).read_text())["replays"]
        print_table(table)
        plot(table, Path(args.plot))
        return 0
    sessions, out = Path(args.sessions), Path(args.out)
    sessions.mkdir(parents=True, exist_ok=True)

    def edge(*a) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "edge_cli.main", *map(str, a)], cwd=ROOT, text=True,
                              capture_output=True)

    command = "python scripts/eval_profiles.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    where = provenance(ROOT, command)
    only = set(args.only.split(",")) if args.only else None
    jobs = []
    camera_on = tuple(x for x in args.camera_on.split(",") if x)
    unknown = [x for x in camera_on if x not in {d[0] for d in DRIVES}]
    if unknown:
        print(f"eval_profiles: --camera-on {','.join(unknown)}: not a scenario of the measurement", file=sys.stderr)
        return 2
    todo = [s for s in matrix(args.camera_hz, camera_on) if only is None or s["name"] in only]
    for n, s in enumerate(todo, 1):
        path = sessions / f"{s['name']}.mcap"
        if not path.exists():
            if args.no_simulate:
                print(f"{path}: missing", file=sys.stderr)
                return 1
            print(f"[{n}/{len(todo)}] simulating {s['name']} ({s['seconds']} s)...", file=sys.stderr, flush=True)
            tmp = path.with_suffix(".partial.mcap")
            extra = (["--outage-s", s["outage"]] if s["outage"] else []) + \
                (["--compass-profile", s["compass"]] if s["compass"] else []) + \
                ([] if s["camera"] else ["--no-camera"])
            r = edge("simulate", "session", "--scenario", s["scenario"], "--seed", s["seed"], "--duration",
                     s["seconds"], "--gps-profile", s["receiver"], "--camera-hz", args.camera_hz, "--workers",
                     args.workers, "--out", tmp, *extra)
            if r.returncode:
                print(r.stderr, file=sys.stderr)
                return 1
            tmp.rename(path)
        if args.simulate_only:
            continue
        presets = ("bu353s4",) if s["receiver"] == "bu353s4" else ("bu353s4", s["receiver"])
        jobs += [(s, preset, path) for preset in presets]

    def replay(job):
        s, preset, path = job
        label = f"{s['name']}@{preset}"
        print(f"replaying {label}...", file=sys.stderr, flush=True)
        r = edge("replay", path.resolve(), "--fast", "--receiver", preset, "--report", (out / label).resolve(),
                 "--json", "--quiet", *([] if s["camera"] else ["--no-camera"]), *shlex.split(args.replay_args))
        if r.returncode:
            raise RuntimeError(f"{label}: {r.stderr.strip()}")
        print(f"  done {label}", file=sys.stderr, flush=True)
        return s, preset, json.loads(r.stdout)

    if args.simulate_only:
        return 0
    jobs.sort(key=lambda j: not j[0]["camera"])      # the long vision replays first
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        try:
            rows = list(pool.map(replay, jobs))
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
    table = [summarise(s, preset, rep) for s, preset, rep in rows]
    print_table(table)
    plot(table, Path(args.plot))
    if args.record:
        record = {**where, "simulated": True, "camera_hz": args.camera_hz, "camera_on": list(camera_on), "targets": TARGETS,
                  "replay_args": args.replay_args,
                  "filter_tuned_to_simulator": "the shipped preset (bu353s4) was chosen from the default receiver's "
                                               "constants; the other receivers are not what it assumes",
                  "replays": table}
        Path(args.record).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        print(f"recorded {args.record}", file=sys.stderr)
    return 0


def summarise(s: dict, preset: str, rep: dict) -> dict:
    f = rep["fused"]
    d = rep["degradation"]
    return {"session": s["name"], "scenario": s["scenario"], "vision": s["camera"], "receiver": s["receiver"], "compass": s["compass"] or "level",
            "preset": preset, "matched": preset == s["receiver"], "seconds": s["seconds"],
            "gps_mean_m": rep["gps"]["position_error_m"]["mean"], "fused_mean_m": f["position_error_m"]["mean"],
            "fused_max_m": f["position_error_m"]["max"], "heading_mean_deg": f["heading_error_deg"]["mean"],
            "heading_max_deg": f["heading_error_deg"]["max"], "spans": d["spans"], "flagged": d["detected"],
            "mean_delay_s": d.get("mean_delay_s"), "false_alarms": d["false_alarms"],
            "false_alarms_per_h": d["false_alarms_per_hour"], "compass_states_s": rep.get("time_in_state_s", {}),
            "odometry": _odometry(rep.get("odometry") or {})}


def _odometry(o: dict) -> dict | None:
    """The visual odometry's steps, how many a seed found, and their speed error against the truth
    (m/s: median and p95 of its size); None where it did not run (no camera)."""
    if not o.get("on") or not o.get("steps"):
        return None
    err = o.get("speed_error_mps") or {}
    return {"steps": o["steps"], "from_seeds": o.get("from_seeds"), "speed_error_median_mps": err.get("median"),
            "speed_error_p95_mps": err.get("p95")}


def print_table(table: list[dict]) -> None:
    print("| session | preset | GPS mean (m) | fused mean / max (m) | heading mean / max (deg) | spans flagged | "
          "mean delay (s) | false alarms (per h) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in table:
        fa = r["false_alarms_per_h"]
        delay = r["mean_delay_s"]
        print(f"| {r['session']} | {r['preset']}{'' if r['matched'] else ' (mismatch)'} | {r['gps_mean_m']:.2f} | "
              f"{r['fused_mean_m']:.2f} / {r['fused_max_m']:.1f} | {r['heading_mean_deg']:.2f} / "
              f"{r['heading_max_deg']:.1f} | {r['flagged']}/{r['spans']} | {'-' if delay is None else f'{delay:.2f}'} | "
              f"{r['false_alarms']} ({'-' if fa is None else f'{fa:.1f}'}) |")


def plot(table: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 7))
    for ax, scenario, key, target, label in (
            (axes[0], "urban-canyon", "fused_mean_m", TARGETS["urban_mean_m"], "urban-canyon fused mean (m)"),
            (axes[1], "clear", "false_alarms_per_h", TARGETS["false_alarms_per_h"], "clear: false alarms per hour"),
            (axes[2], None, "heading_mean_deg", TARGETS["heading_mean_deg"], "fused heading mean (deg), every drive")):
        rows = [r for r in table if scenario is None or r["scenario"] == scenario]
        names = [f"{r['session'].rsplit('-s', 1)[0]} @{r['preset']}" for r in rows]
        values = [r[key] if r[key] is not None else 0.0 for r in rows]
        colours = ["tab:green" if r["matched"] else "tab:orange" for r in rows]
        ax.barh(range(len(rows)), values, color=colours)
        ax.set_yticks(range(len(rows)), names, fontsize=7)
        ax.axvline(target, color="k", ls="--", lw=1)
        ax.set_title(label, fontsize=9)
        ax.invert_yaxis()
    fig.suptitle("issue 16 (simulated): green = the receiver's own preset, orange = the shipped (bu353s4) preset; "
                 "dashed = target", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"plot {path}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
