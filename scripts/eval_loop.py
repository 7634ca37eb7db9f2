"""The loop on simulated sessions: simulate them (where missing), replay each with
``edge replay --fast`` through the shipped models, print the targets table and record the
figures (with the commit, the machine and the command) as JSON for the results pages.

    .venv/bin/python scripts/eval_loop.py [--set issue12|held-out|fresh|second|first]
        [--sessions data/sessions] [--out out/replay] [--record docs/results/loop-after.json]
        [--root CHECKOUT --cli-module edge.cli.main] [--simulate-only] [--no-simulate] [--workers 1]

``held-out`` (seeds 33, 34, 35, 44) was never replayed before issue 6's last change; tuning used
seeds 21, 101, 103, 105 and 106. ``fresh`` (seeds 61, 62, every scenario, 120 s) were simulated for
issue 12 and replayed once per version. ``--root`` replays with another checkout's code (the
"before" of a before/after; ``--cli-module`` names its CLI module). Rendering takes about 1 s per
simulated second on 2 cores; each replay a tenth of its session.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("urban-canyon", "outage", "clear", "drift", "magnetic-disturbance")
SETS = {
    "held-out": [("urban-canyon", 33, 300, None), ("outage", 34, 420, 300), ("clear", 35, 600, None),
                 ("outage", 44, 420, 300)],
    "second": [("urban-canyon", 23, 300, None), ("outage", 24, 420, 300), ("clear", 25, 600, None)],
    "first": [("urban-canyon", 7, 300, None), ("urban-canyon", 11, 300, None), ("outage", 8, 420, 300),
              ("clear", 9, 600, None)],
    # issue 12's fresh seeds: every scenario, 120 s (the outage's first 60 s without GPS)
    "fresh": [(s, seed, 120, 60 if s == "outage" else None) for seed in (61, 62) for s in SCENARIOS],
}
SETS["issue12"] = SETS["held-out"] + SETS["fresh"]
# what the record keeps of each replay report (the rest stays in --out)
KEEP = ("scenario", "seed", "duration_s", "fused", "gps", "vision", "fused_vision_method", "fused_during_gps_degradation",
        "nis", "degradation", "time_in_state_s", "frames", "counts", "realtime_factor", "wall_s", "latency_ms",
        "odometry")


def provenance(root: Path, command: str) -> dict:
    """Commit (and whether the tree had changes), machine and command of a measurement."""
    def git(*a):
        r = subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True)
        return r.stdout.strip()

    # dirty: uncommitted changes to what is measured (the code, models, scripts), not to the docs
    changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)docs", ":(exclude)*.md")
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(changed),
            "command": command, "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                        "processor": platform.processor() or platform.machine(), "libraries": _libraries()}}


def _libraries() -> dict:
    """The versions of the libraries whose numerics the figures rest on (vision, rendering): two
    machines that differ here may differ in the figures' last digits, or more where vision's
    choices feed back through the filter."""
    from importlib import metadata
    out = {}
    for dist in ("numpy", "onnxruntime", "opencv-contrib-python-headless", "filterpy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", default=str(ROOT / "data" / "sessions"))
    ap.add_argument("--out", default=str(ROOT / "out" / "replay"))
    ap.add_argument("--set", choices=sorted(SETS), default="held-out")
    ap.add_argument("--record", help="write the figures with their provenance to this JSON")
    ap.add_argument("--merge", action="store_true",
                    help="keep the record's other sessions (measured by the same commit, else refused)")
    ap.add_argument("--root", default=str(ROOT), help="the checkout whose code replays (default: this one)")
    ap.add_argument("--cli-module", default="edge_cli.main", help="that checkout's CLI module")
    ap.add_argument("--no-simulate", action="store_true")
    ap.add_argument("--simulate-only", action="store_true", help="render the missing sessions, replay none")
    ap.add_argument("--workers", type=int, default=2, help="rendering processes")
    ap.add_argument("--only", help="these sessions of the set only (comma-separated names, e.g. outage-s34)")
    ap.add_argument("--replay-args", default="", help="more arguments for edge replay (e.g. '--latency measured')")
    args = ap.parse_args()
    root = Path(args.root).resolve()
    sessions, out = Path(args.sessions), Path(args.out)

    def edge(*a) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", args.cli_module, *map(str, a)], cwd=root, text=True,
                              capture_output=True)

    rows = []
    command = "python scripts/eval_loop.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    where = provenance(root, command)          # the code as it was when the replays began
    only = set(args.only.split(",")) if args.only else None
    for scenario, seed, seconds, outage in SETS[args.set]:
        name = f"{scenario}-s{seed}"
        if only is not None and name not in only:
            continue
        path = sessions / f"{name}.mcap"
        if not path.exists():
            if args.no_simulate:
                print(f"{path}: missing", file=sys.stderr)
                continue
            print(f"simulating {name} ({seconds} s)...", file=sys.stderr, flush=True)
            extra = ["--outage-s", outage] if outage else []
            tmp = path.with_suffix(".partial.mcap")
            r = edge("simulate", "session", "--scenario", scenario, "--seed", seed, "--duration", seconds,
                     "--out", tmp, "--workers", args.workers, *extra)
            if r.returncode:
                print(r.stderr, file=sys.stderr)
                return 1
            tmp.rename(path)
        if args.simulate_only:
            continue
        print(f"replaying {name}...", file=sys.stderr, flush=True)
        r = edge("replay", path.resolve(), "--fast", "--report", (out / name).resolve(), "--json", "--quiet",
                 *shlex.split(args.replay_args))
        if r.returncode:
            print(r.stderr, file=sys.stderr)
            return 1
        rep = json.loads(r.stdout)
        rows.append((name, rep))
    if args.simulate_only:
        return 0
    print("| session | GPS mean / max (m) | fused mean / max (m) | fused during GPS spans, mean (m) | "
          "fused heading mean (deg) | jumps > 10 m flagged within 2 s | spans detected | false alarms (per h) | "
          "real time |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, rep in rows:
        g, f = rep["gps"]["position_error_m"], rep["fused"]["position_error_m"]
        dd = rep["fused_during_gps_degradation"]["position_error_m"]
        d = rep["degradation"]
        fa = d["false_alarms_per_hour"]
        spans = (f"{dd['mean']:.2f} | " if dd["mean"] is not None else "- | ")
        print(f"| {name} | {g['mean']:.2f} / {g['max']:.1f} | {f['mean']:.2f} / {f['max']:.1f} | {spans}"
              f"{rep['fused']['heading_error_deg']['mean']:.2f} | "
              f"{d['jumps_over_10m_flagged_within_2s']}/{d['jumps_over_10m']} | {d['detected']}/{d['spans']} | "
              f"{d['false_alarms']} ({'-' if fa is None else f'{fa:.1f}'}) | {rep['realtime_factor']:.1f}x |")
    summary = out / f"summary-{args.set}.json"
    summary.parent.mkdir(parents=True, exist_ok=True)
    summary.write_text(json.dumps({n: r for n, r in rows}, indent=1))
    if args.record:
        record = {**where, "set": args.set, "simulated": True,
                  "filter_tuned_to_simulator": "partly: the GPS bias model (3.5 m, 60 s) matches the simulated "
                                               "receiver's; see docs/results/loop.md",
                  "sessions": {n: {k: r.get(k) for k in KEEP} for n, r in rows}}
        target = Path(args.record)
        if args.merge and target.is_file():
            old = json.loads(target.read_text())
            if old["commit"] != record["commit"] or old.get("dirty") or record["dirty"]:
                print(f"{target}: measured by {old['commit'][:7]}, not {record['commit'][:7]} (or with uncommitted "
                      "changes): re-measure every session instead of merging", file=sys.stderr)
                return 1
            record["sessions"] = {**old["sessions"], **record["sessions"]}
            record["command"] = old["command"] + " && " + command
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        print(f"recorded {args.record}", file=sys.stderr)
    print(f"\n(reports in {out}/<session>/, summary {summary})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
