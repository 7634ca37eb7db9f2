"""Issue 6's targets on held-out simulated sessions: simulate them (where missing), replay each
with ``edge replay --fast`` through the shipped models, and print the targets table.

    .venv/bin/python scripts/eval_loop.py [--sessions data/sessions] [--out out/replay]
        [--set held-out|second|first] [--no-simulate]

``held-out`` (seeds 33, 34, 35, 44) was never replayed before the loop's last change; tuning used
seeds 21, 101, 103, 105 and 106. ``second`` (23, 24, 25) and ``first`` (7, 8, 9, 11) are the
earlier held-out sets, whose results were seen before later changes (see README, Measured).
Rendering takes about 30 min on 2 cores; each replay well under a minute.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETS = {
    "held-out": [("urban-canyon", 33, 300, None), ("outage", 34, 420, 300), ("clear", 35, 600, None),
                 ("outage", 44, 420, 300)],
    "second": [("urban-canyon", 23, 300, None), ("outage", 24, 420, 300), ("clear", 25, 600, None)],
    "first": [("urban-canyon", 7, 300, None), ("urban-canyon", 11, 300, None), ("outage", 8, 420, 300),
              ("clear", 9, 600, None)],
}


def edge(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "edge.cli.main", *map(str, args)], cwd=ROOT, text=True,
                          capture_output=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions"))
    ap.add_argument("--out", default=str(ROOT / "out" / "replay"))
    ap.add_argument("--set", choices=sorted(SETS), default="held-out")
    ap.add_argument("--no-simulate", action="store_true")
    args = ap.parse_args()
    sessions, out = Path(args.sessions), Path(args.out)
    rows = []
    for scenario, seed, seconds, outage in SETS[args.set]:
        name = f"{scenario}-s{seed}"
        path = sessions / f"{name}.mcap"
        if not path.exists():
            if args.no_simulate:
                print(f"{path}: missing", file=sys.stderr)
                continue
            print(f"simulating {name} ({seconds} s)...", file=sys.stderr, flush=True)
            extra = ["--outage-s", outage] if outage else []
            r = edge("simulate", "session", "--scenario", scenario, "--seed", seed, "--duration", seconds,
                     "--out", path, *extra)
            if r.returncode:
                print(r.stderr, file=sys.stderr)
                return 1
        print(f"replaying {name}...", file=sys.stderr, flush=True)
        r = edge("replay", path, "--fast", "--report", out / name, "--out", out / name / "out.mcap", "--json",
                 "--quiet")
        if r.returncode:
            print(r.stderr, file=sys.stderr)
            return 1
        rep = json.loads(r.stdout)
        rows.append((name, rep))
    print("| session | GPS mean / max (m) | fused mean / max (m) | fused during GPS spans, mean (m) | "
          "fused heading mean (deg) | jumps > 10 m flagged within 2 s | spans detected | false alarms (per h) | "
          "real time |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, rep in rows:
        g, f = rep["gps"]["position_error_m"], rep["fused"]["position_error_m"]
        dd = rep["fused_during_gps_degradation"]["position_error_m"]
        d = rep["degradation"]
        fa = d["false_alarms_per_hour"]
        print(f"| {name} | {g['mean']:.2f} / {g['max']:.1f} | {f['mean']:.2f} / {f['max']:.1f} | "
              f"{dd['mean']:.2f} | {rep['fused']['heading_error_deg']['mean']:.2f} | "
              f"{d['jumps_over_10m_flagged_within_2s']}/{d['jumps_over_10m']} | {d['detected']}/{d['spans']} | "
              f"{d['false_alarms']} ({fa:.1f}) | {rep['realtime_factor']:.1f}x |"
              if dd["mean"] is not None else
              f"| {name} | {g['mean']:.2f} / {g['max']:.1f} | {f['mean']:.2f} / {f['max']:.1f} | - | "
              f"{rep['fused']['heading_error_deg']['mean']:.2f} | - | - | {d['false_alarms']} ({fa:.1f}) | "
              f"{rep['realtime_factor']:.1f}x |")
    summary = out / f"summary-{args.set}.json"
    summary.parent.mkdir(parents=True, exist_ok=True)
    summary.write_text(json.dumps({n: r for n, r in rows}, indent=1))
    print(f"\n(reports in {out}/<session>/, summary {summary})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
