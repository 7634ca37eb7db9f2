"""Issue 13's speed target: vision against a built map with a 10 frames/s camera, measured by one
`edge replay` with measured latencies, recorded with its commit, machine and command:

    .venv/bin/python scripts/measure_map_speed.py data/sessions/clear-s62.mcap --map out/maps-alone/three \
        [--config calib/structure-5hz.toml] [--record docs/results/maps-speed.json] [--note 'idle machine']

The targets: the whole vision stage p95 under 60 ms a frame, vision at 5 Hz or more, the replay at
5x real time or more, on 2 cores. Run it on an otherwise idle machine and say so in ``--note``: the
latencies are the replaying machine's own (``--latency measured``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_loop import provenance  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# each target: its value and whether the figure must stay at or under it ("max") or reach it ("min")
TARGETS = {"total_p95_ms": (60.0, "max"), "vision_rate_hz": (5.0, "min"), "realtime_factor": (5.0, "min")}
KEPT = ("frames", "latency_measured_ms", "realtime_factor", "fused", "vision", "vision_fused", "odometry",
        "fused_vision_method")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session")
    ap.add_argument("--map", required=True, help="a map folder (edge map build)")
    ap.add_argument("--config", default="calib/structure-5hz.toml")
    ap.add_argument("--record", default=str(ROOT / "docs" / "results" / "maps-speed.json"))
    ap.add_argument("--note", default="", help="what else ran on the machine")
    args = ap.parse_args()
    for what, path in (("session", args.session), ("map", args.map), ("config", args.config)):
        if not Path(path).exists():
            raise SystemExit(f"{path}: no such {what}")
    command = "python scripts/measure_map_speed.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    where = provenance(ROOT, command)
    map_json = json.loads((Path(args.map) / "map.json").read_text())
    print(f"replaying {args.session} against {args.map} with measured latencies...", file=sys.stderr, flush=True)
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "replay", str(Path(args.session).resolve()),
                        "--map", args.map, "--config", args.config, "--latency", "measured", "--json", "--quiet"],
                       cwd=ROOT, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"edge replay: exit {r.returncode}")
    rep = json.loads(r.stdout)
    total = rep["latency_measured_ms"]["total"]
    measured = {"total_p95_ms": total["p95_ms"], "vision_rate_hz": rep["frames"]["vision_rate_hz"],
                "realtime_factor": rep["realtime_factor"]}
    met = {k: (v <= TARGETS[k][0]) if TARGETS[k][1] == "max" else (v >= TARGETS[k][0]) for k, v in measured.items()}
    rec = {**where, "simulated": True, "note": args.note, "session": args.session, "config": args.config,
           "map": {"path": args.map, "built_at": map_json["built"].get("commit")},
           "targets": {k: v for k, (v, _) in TARGETS.items()}, "measured": measured, "met": met,
           **{k: rep[k] for k in KEPT if k in rep}}
    Path(args.record).write_text(json.dumps(rec, indent=1, default=float) + "\n")
    for k, v in measured.items():
        value, kind = TARGETS[k]
        print(f"{k}: {v:.2f} (target {'<=' if kind == 'max' else '>='} {value:g}: {'met' if met[k] else 'not met'})")
    print(f"wrote {args.record}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
