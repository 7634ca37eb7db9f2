"""Runtime figures for the results pages, recorded with their commit, machine and command into
``docs/results/runtime.json`` (each part replaces its own entry):

    .venv/bin/python scripts/measure_runtime.py imports        # import time of `edge run --check`, of the loop
    .venv/bin/python scripts/measure_runtime.py install        # the robot install's size (a fresh venv, runtime only)
    .venv/bin/python scripts/measure_runtime.py determinism SESSION.mcap   # two replays, their reports compared
    .venv/bin/python scripts/measure_runtime.py tests          # `pytest -m "not slow"` and the whole suite, timed

Say beside any timing whether anything else ran on the machine (``--note``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_loop import provenance  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "results" / "runtime.json"


def import_times(repeat: int = 5) -> dict:
    """Median seconds to import what `edge run --check` imports (the CLI and the loop's service)
    and the loop alone, in fresh interpreters; the five largest cumulative imports of the first."""
    out = {}
    for name, code in (("edge_run_check", "import edge_cli.main, edge_cli.run_cmd, edge.loop.service"),
                       ("loop", "import edge.loop.loop"), ("filterpy", "import filterpy.kalman")):
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
            times.append(time.perf_counter() - t0)
        times.sort()
        out[name] = {"median_s": times[len(times) // 2], "runs": repeat, "code": code}
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", out["edge_run_check"]["code"]], cwd=ROOT,
                       capture_output=True, text=True, check=True)
    rows = []
    for line in r.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)", line)
        if m and len(m.group(3)) <= 2:                  # top-level imports only
            rows.append((int(m.group(2)) / 1e6, m.group(4)))
    out["largest_top_level_imports_s"] = [{"module": n, "cumulative_s": s} for s, n in sorted(rows, reverse=True)[:5]]
    out["note"] = "python startup included (about 0.02 s)"
    return out


def install_size() -> dict:
    """A fresh venv with `pip install .` (the runtime, no extras): its size and what it holds."""
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "robot"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        pip = venv / "bin" / "pip"
        t0 = time.perf_counter()
        subprocess.run([str(pip), "install", "--quiet", str(ROOT)], check=True)
        seconds = time.perf_counter() - t0
        du = subprocess.run(["du", "-sm", str(venv)], capture_output=True, text=True, check=True)
        freeze = subprocess.run([str(pip), "freeze"], capture_output=True, text=True, check=True).stdout.split()
        check = subprocess.run([str(venv / "bin" / "python"), "-c",
                                "import sys, edge.loop.service, edge.loop.replay; "
                                "bad = [m for m in ('matplotlib', 'torch', 'sim', 'edge_train', 'edge_tools', 'scipy')"
                                " if m in sys.modules]; print(','.join(bad))"],
                               capture_output=True, text=True, check=True)
    return {"venv_mb": int(du.stdout.split()[0]), "install_s": seconds, "packages": sorted(freeze),
            "runtime_imports_of_tools": check.stdout.strip().split(",") if check.stdout.strip() else []}


def determinism(session: str) -> dict:
    """Two replays of one session in two processes: the sha256 of each report without its wall
    times (edge_tools.replay_report.WALL_KEYS), and whether they are equal."""
    digests, walls = [], []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-m", "edge_cli.main", "replay", session, "--fast", "--json", "--quiet"],
                           cwd=ROOT, capture_output=True, text=True, check=True)
        from edge_tools.replay_report import without_wall_times

        report = json.loads(r.stdout)
        walls.append(report["wall_s"])
        digests.append(hashlib.sha256(json.dumps(without_wall_times(report), sort_keys=True).encode()).hexdigest())
    return {"session": session, "sha256": digests, "identical": digests[0] == digests[1], "wall_s": walls}


def tests() -> dict:
    out = {}
    for name, extra in (("not_slow", ["-m", "not slow"]), ("all", [])):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra], cwd=ROOT,
                           capture_output=True, text=True)
        log = ROOT / "out" / "logs" / f"pytest-{name}.log"        # what failed, where anything did
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(r.stdout + r.stderr)
        tail = [line for line in r.stdout.splitlines() if re.search(r"\d+ (passed|failed)", line)]
        out[name] = {"wall_s": time.perf_counter() - t0, "summary": tail[-1] if tail else None, "exit": r.returncode}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=("imports", "install", "determinism", "tests"))
    ap.add_argument("session", nargs="?")
    ap.add_argument("--note", default="", help="what else ran on the machine meanwhile")
    args = ap.parse_args()
    if args.part == "determinism" and not args.session:
        ap.error("determinism needs a SESSION.mcap")
    command = "python scripts/measure_runtime.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    where = provenance(ROOT, command)          # the code as it was when the measurement began
    value = {"imports": import_times, "install": install_size, "tests": tests,
             "determinism": lambda: determinism(args.session)}[args.part]()
    record = json.loads(RECORD.read_text()) if RECORD.is_file() else {}
    record[args.part] = {**where, "note": args.note, "value": value}
    RECORD.parent.mkdir(parents=True, exist_ok=True)
    RECORD.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(json.dumps(value, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
