"""Issue 14's fault suite as an evaluation command: the seeded fuzzers of every reader that takes
outside input (NMEA, compass CSV, sessions, configuration), the fault-injection runs of
``edge run`` on pseudo-terminals and emulators, and (``--soak``) a long run of the service.
Writes the figures with their provenance to a JSON and the results page from it.

    .venv/bin/python scripts/fault_suite.py [--fuzz-s 60] [--seed 1] [--inject all|none|NAME,...]
                                            [--soak-s 1800] [--record docs/results/faults.json]
    .venv/bin/python scripts/fault_suite.py --page-only     # the page from the committed JSON

The CI's bounded run is the tests (tests/test_*_faults.py, about 10 s a fuzzer); this command
is the longer one.
"""

from __future__ import annotations

import argparse
import importlib
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT))
from eval_loop import provenance  # noqa: E402

FUZZERS = ("nmea", "compass", "session", "config")


def run_fuzzers(seed: int, budget_s: float, progress=print) -> list[dict]:
    out = []
    for name in FUZZERS:
        module = importlib.import_module(f"edge_tools.faults.{name}")
        progress(f"fuzzing {name} for {budget_s:g} s (seed {seed})")
        t0 = time.monotonic()
        report = module.fuzz(seed, budget_s)
        progress(f"  {report.inputs} inputs in {time.monotonic() - t0:.1f} s: {report.crashes} crashes, "
                 f"{report.hangs} hangs, {report.wrong_accepts} wrong accepts")
        for example in report.examples:
            progress(f"    {example}")
        out.append(report.to_json())
    return out


def _measured_at(record: dict, key: str) -> list[str]:
    """A line naming the commit that measured this part, where it is not the record's own."""
    commit = (record.get("measured_at") or {}).get(key)
    if not commit or commit == record["provenance"]["commit"]:
        return []
    command = (record.get("commands") or {}).get(key)
    by = f" by `{command}`" if command and command != record["command"] else ""
    return [f"Measured at commit `{commit[:10]}`{by} (kept with `--keep`: this part's code is unchanged since).", ""]


def page(record: dict) -> str:
    prov = record["provenance"]
    lines = [
        "# Fault suite (issue 14)",
        "",
        f"Printed by `{record['command']}` at commit `{prov['commit'][:10]}`"
        f"{' (dirty tree)' if prov.get('dirty') else ''} on {prov['machine']['cpus']} CPUs "
        f"({prov['machine']['platform']}, Python {prov['machine']['python']}), {prov['date_utc']}. "
        "Everything here is real code on real inputs: the fuzzers feed the project's readers; the "
        "fault-injection runs start the real `edge run` on pseudo-terminals, the register-level compass "
        "emulator and a video file, and read its NMEA back.",
        "",
        "## Fuzzers",
        "",
        *_measured_at(record, "fuzz"),
        "| reader | seed | inputs | seconds | crashes | hangs | wrong accepts |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for f in record.get("fuzz", []):
        lines.append(f"| {f['name']} | {f['seed']} | {f['inputs']} | {f['seconds']:.0f} | {f['crashes']} | "
                     f"{f['hangs']} | {f['wrong_accepts']} |")
    if record.get("fuzz"):
        total = sum(f["inputs"] for f in record["fuzz"])
        lines += ["", f"{total} inputs in all."]
    if record.get("inject"):
        lines += ["", "## Fault injection through `edge run`", "", *_measured_at(record, "inject"),
                  "A crash is the service dying, a traceback or a non-zero exit on SIGTERM; a hang is an output gap "
                  "over 2 s or a stop over 10 s; a wrong accept is an output fix over 50 m from the truth or a fault "
                  "that never shows as a health state.", "",
                  "| scenario | s | epochs read / expected | lost | max gap s | far fixes | health reached | "
                  "crashes | hangs | wrong accepts |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]
        for r in record["inject"]:
            lines.append(f"| {r['scenario']} | {r['seconds']:.0f} | {r['epochs_read']} / {r['epochs_expected']} | "
                         f"{r['epochs_lost']} | {r['max_gap_s']} | {r['fixes_far_from_truth']} | "
                         f"{', '.join(r['health'])} | {r['crashes']} | {r['hangs']} | {r['wrong_accepts']} |")
    soak = record.get("soak")
    if soak:
        lines += ["", "## Soak", "", *_measured_at(record, "soak"),
                  f"`edge run` for {soak['seconds']:.0f} s: {soak['epochs_read']} NMEA epochs read of "
                  f"{soak['epochs_expected']} expected ({soak['epochs_lost']} lost, largest gap {soak['max_gap_s']} s); "
                  f"resident memory {soak['rss_mib_first']} MiB first, {soak['rss_mib_last']} MiB last "
                  f"(max {soak['rss_mib_max']}; slope over the second half {soak['rss_mib_per_hour_second_half']} MiB/h); "
                  f"descriptors {soak['fds']}; threads {soak['threads']}; exit {soak['exit_code']} after SIGTERM in "
                  f"{soak['stop_s']} s; traceback {soak['traceback']}.",
                  "", "![soak](faults-soak.png)"]
    return "\n".join(lines) + "\n"


def plot_soak(soak: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = soak["samples"]
    if not s:
        return
    t = [r[0] / 60 for r in s]
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for ax, k, label in zip(axes, (1, 2, 3), ("resident memory, MiB", "open descriptors", "threads")):
        ax.plot(t, [r[k] / 1024 if k == 1 else r[k] for r in s])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("minutes of edge run")
    fig.suptitle("edge run soak")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fuzz-s", type=float, default=60.0, help="seconds per fuzzer (0: none)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--inject", default="all", help="all, none, or scenario names separated by commas")
    ap.add_argument("--soak-s", type=float, default=0.0, help="seconds of soak (1800 for the issue's 30 minutes)")
    ap.add_argument("--record", default=str(ROOT / "docs/results/faults.json"))
    ap.add_argument("--page", default=str(ROOT / "docs/results/faults.md"))
    ap.add_argument("--page-only", action="store_true")
    ap.add_argument("--keep", action="store_true",
                    help="keep the record's parts this run does not measure (each keeps the commit that measured it)")
    args = ap.parse_args(argv)
    record_path = Path(args.record)
    if args.page_only:
        record = json.loads(record_path.read_text())
    else:
        from edge_tools.faults.inject import SCENARIOS, run_scenarios
        from edge_tools.faults.soak import soak

        command = "python scripts/fault_suite.py " + shlex.join(argv if argv is not None else sys.argv[1:])
        record = {"command": command.strip(), "provenance": provenance(ROOT, command)}
        if args.fuzz_s > 0:
            record["fuzz"] = run_fuzzers(args.seed, args.fuzz_s)
        names = [] if args.inject == "none" else list(SCENARIOS) if args.inject == "all" else args.inject.split(",")
        unknown = [n for n in names if n not in SCENARIOS]
        if unknown:
            raise SystemExit(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
        if names:
            record["inject"] = run_scenarios(names, models=str(ROOT / "models"))
        if args.soak_s > 0:
            record["soak"] = soak(args.soak_s, models=str(ROOT / "models"))
        for key in ("fuzz", "inject", "soak"):      # each part names the commit that measured it
            if key in record:
                record.setdefault("measured_at", {})[key] = record["provenance"]["commit"]
                record.setdefault("commands", {})[key] = record["command"]
        if record_path.exists() and args.keep:      # parts this run did not measure, with their own commit
            old = json.loads(record_path.read_text())
            for key in ("fuzz", "inject", "soak"):
                if key not in record and old.get(key):
                    record[key] = old[key]
                    record.setdefault("measured_at", {})[key] = (old.get("measured_at") or {}).get(
                        key, old["provenance"]["commit"])
                    record.setdefault("commands", {})[key] = (old.get("commands") or {}).get(key, old["command"])
        record_path.parent.mkdir(parents=True, exist_ok=True)
        record_path.write_text(json.dumps(record, indent=1) + "\n")
    if record.get("soak"):
        plot_soak(record["soak"], Path(args.page).with_name("faults-soak.png"))
    Path(args.page).write_text(page(record))
    print(page(record))
    bad = [f["name"] for f in record.get("fuzz") or [] if f["crashes"] or f["hangs"] or f["wrong_accepts"]]
    bad += [r["scenario"] for r in record.get("inject") or [] if not r["passed"]]
    if bad:
        print(f"fault suite: failures in {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
