"""The paper's Table 1 and Table 2 beside ours (issue 15): every method of Nilwong et al. (2019)
on the simulated paper data set, each row named as the paper's procedure as written, a
documented deviation, or the edge method; int8 against fp32; the training time of each model;
the constant-guess control and the per-area breakdown of the localizers.

    .venv/bin/python scripts/eval_paper.py [--data data/sim-paper] [--tables 1,2]

Writes ``docs/results/paper.json`` (with the commit and machine), ``docs/results/paper.md`` and
``docs/paper-table2.png``. ``--page-only`` rewrites the page and plot from the JSON.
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
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from eval_loop import provenance  # noqa: E402

from edge.detection.manifest import load_manifest  # noqa: E402

# Table 1: (row, model file stem, what it is)
DETECTORS = [("paper preset", "detector-paper-sim", "paper"), ("edge preset", "detector-edge-sim", "edge")]
# Table 2: (row, methods, extra eval args, what it is)
LOCALIZERS = [
    ("paper methods", "frcnn_ffnn,cnn,alexnet", [], None),
    ("CNN as written", "cnn", ["--member", "cnn=cnn-as-written-sim.{precision}.onnx"], "as written"),
]
THREADS = 2            # onnxruntime threads of the evaluations (--threads)
AS_WRITTEN_ALEXNET = {   # not re-run: 60 min here, and its 57 M parameters are not shipped twice
    "distance_m": 1.853e6, "compass_deg": 74.04, "commit": "5f7dd29",
    "note": "measured at commit 5f7dd29 on the earlier render of the data set (docs/results/localizers.md); "
            "the code path of raw responses is unchanged since"}


def edge(*a) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *map(str, a)], capture_output=True, text=True,
                          cwd=ROOT)


def _json(r: subprocess.CompletedProcess, what: str) -> dict:
    if r.returncode:
        raise SystemExit(f"{what}: exit {r.returncode}: {r.stderr.strip().splitlines()[-1] if r.stderr else ''}")
    return json.loads(r.stdout)


def procedure(entry: dict) -> str:
    """The paper's procedure as written, a documented deviation (named), or the edge method."""
    t = entry.get("training") or {}
    if entry.get("preset") == "edge":
        return "edge method"
    if t.get("procedure"):
        return t["procedure"]
    if entry.get("task") == "landmark-detector":  # the paper: 4 steps x 20 epochs, lr 1e-4, MATLAB's SGDM
        parts = ["AdamW with cosine decay per step (the paper names none; MATLAB's default: SGD with momentum)"]
        if t.get("step_epochs") != [20, 20, 20, 20]:
            parts.append(f"step epochs {t.get('step_epochs')} (the paper: 20 each)")
        if t.get("lr") != 1e-4:
            parts.append(f"initial learning rate {t.get('lr'):g} (the paper: 1e-4)")
        if t.get("train_images") not in (None, 1198):
            parts.append(f"{t['train_images']} of the 1198 training images")
        return "documented deviation: " + ", ".join(parts)
    if entry.get("task") == "localizer-ffnn":
        cmd = t.get("command", "")
        return ("documented deviation: trainbr for 200 epochs (MATLAB's default maximum: 1000)" if "--epochs" in cmd
                else "the paper as written")
    return "the paper as written"


def table1(data: str) -> dict:
    manifest = {m["file"]: m for m in load_manifest(ROOT / "models" / "manifest.json")["models"]}
    out = {}
    for row, stem, preset in DETECTORS:
        for precision in ("int8", "fp32"):
            f = f"{stem}.{precision}.onnx"
            print(f"table 1: {f}...", file=sys.stderr, flush=True)
            res = _json(edge("eval", "detector", "--data", data, "--model", ROOT / "models" / f, "--json",
                             "--threads", THREADS,
                             "--plots", ROOT / "out" / "eval" / stem), f)
            entry = manifest[f]
            out[f"{stem}.{precision}"] = {
                "row": row, "preset": preset, "precision": precision, "procedure": procedure(entry),
                "command": entry["training"]["command"], "duration_s": entry["training"].get("duration_s"),
                "threads": entry["training"].get("threads"),
                "map50": res["map50"], "map70": res["map70"], "ap50": res.get("ap50"), "ap70": res.get("ap70"),
                "images": res["images"], "refused_training_images": res.get("refused_training_images")}
    return out


def constant_guess(data: str, members: list[str]) -> dict:
    """The training geotags' mean position and compass, scored like a method on the test images
    that the evaluations kept (those in no member's training split, by content hash)."""
    from edge_tools.leakage import refuse_suite_training_images
    from edge_tools.localization.dataset import load_geo_set
    from edge_tools.localization.metrics import table2, table2_errors
    train, test = load_geo_set(ROOT / data, "train"), load_geo_set(ROOT / data, "test")
    test.samples = refuse_suite_training_images(test.samples, ROOT / "models", members)[0]
    n = len(test)
    lat, lon, comp = (np.full(n, train.array(k).mean()) for k in ("latitude", "longitude", "compass_deg"))
    err = table2_errors(lat, lon, comp, test.array("true_latitude"), test.array("true_longitude"),
                        test.array("true_mag_deg"))
    return {k: v for k, v in table2(err).items() if k in ("distance_m", "compass_deg")}


def table2(data: str) -> dict:
    manifest = {m["file"]: m for m in load_manifest(ROOT / "models" / "manifest.json")["models"]}
    out = {"runs": {}, "models": {}}
    out["left_out"] = []
    for row, methods, extra, _ in LOCALIZERS:
        for precision in ("int8", "fp32"):
            wanted = [m for m in methods.split(",")
                      if m != "alexnet" or (ROOT / "models" / f"alexnet-sim.{precision}.onnx").is_file()]
            if wanted != methods.split(","):
                out["left_out"].append(f"alexnet {precision}: models/alexnet-sim.{precision}.onnx is not here "
                                       "(its fp32 is not committed; the training command rebuilds it)")
            print(f"table 2: {row} ({precision})...", file=sys.stderr, flush=True)
            res = _json(edge("eval", "localization", "--data", data, "--methods", ",".join(wanted), "--precision", precision,
                             "--threads", THREADS,
                             *extra, "--json", "--plots", ROOT / "out" / "eval" / f"paper-{precision}"), row)
            out["runs"][f"{row} ({precision})"] = {
                "methods": {m: {k: v for k, v in r.items() if k in ("images", "coverage", "distance_m", "compass_deg",
                                                                    "latitude_deg", "longitude_deg")}
                            for m, r in res["methods"].items()},
                "by_area": res.get("by_area"), "by_landmarks_in_view": res.get("by_landmarks_in_view"),
                "by_area_classes_in_view": res.get("by_area_classes_in_view"), "members": res.get("members"), "notes": res.get("notes"),
                "refused_training_images": res.get("refused_training_images"), "images": res["images"]}
            for m in res["methods"]:
                f = res["members"][{"frcnn_ffnn": "frcnn_ffnn"}.get(m, m)].format(precision=precision)
                e = manifest.get(f, {})
                out["models"][f] = {"procedure": procedure(e), "command": (e.get("training") or {}).get("command"),
                                    "duration_s": (e.get("training") or {}).get("duration_s"),
                                    "bytes": e.get("bytes")}
    members = sorted({f.format(precision=p) for r in out["runs"].values() for f in (r["members"] or {}).values()
                      for p in ("int8", "fp32") if (ROOT / "models" / f.format(precision=p)).is_file()})
    out["constant_guess"] = constant_guess(data, members)
    out["alexnet_as_written"] = AS_WRITTEN_ALEXNET
    return out


def _where(what: str, p: dict) -> str:
    return (f"{what}: `{p['command']}` at commit {p['commit'][:7]}{' (dirty)' if p['dirty'] else ''}, "
            f"{p['machine']['cpus']} CPUs ({p['machine']['processor']}), {p['date_utc']}.")


def _m(x, d=1):
    return "-" if x is None else (f"{x:.{d}f}" if abs(x) < 1e4 else f"{x:.3g}")


def write_page(rec: dict, page: Path, png: Path) -> None:
    from edge_tools.localization.metrics import PAPER_TABLE2
    lines = ["# Measured: the paper's Table 1 and Table 2 beside ours (issue 15)", "",
             "Every figure below is printed by the command named above its table, simulated data "
             f"(the simulated paper data set `{rec.get('data', 'data/sim-paper')}`, its test split, scored against "
             "the simulator's truth; images found in a model's training split by content hash are refused and "
             "counted). Each row says whether it is the paper's procedure as written, a documented deviation "
             "or the edge method.", ""]
    t1 = (rec.get("table1") or {}).get("rows")
    if t1:
        lines += [_where("Table 1", rec["table1"]["provenance"]), ""]
        lines += ["## Table 1: the landmark detector", "",
                  "| row | procedure | precision | mAP @0.5 | mAP @0.7 | test images (refused) | training time (2 cores) | command |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |",
                  "| paper (Table 1) | MATLAB, as published | - | 0.828 | 0.7375 | - | - | - |"]
        for r in t1.values():
            dur = f"{r['duration_s'] / 60:.0f} min" if r.get("duration_s") else "-"
            if r.get("duration_s") and r.get("threads") == 1:
                dur += " (one thread)"
            lines.append(f"| {r['row']} | {r['procedure']} | {r['precision']} | {r['map50']:.4f} | {r['map70']:.4f} "
                         f"| {r['images']} ({r.get('refused_training_images')}) | {dur} | `{r['command']}` |")
        lines.append("")
    t2 = (rec.get("table2") or {}).get("result")
    if t2:
        lines += [_where("Table 2", rec["table2"]["provenance"]), ""]
        lines += ["## Table 2: the localizers", "",
                  "| method | procedure | precision | mean distance (m) | mean compass (deg) | paper (m / deg) | "
                  "target (1.5x paper) | training time (2 cores) | command |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        targets = {"frcnn_ffnn": (43, None), "cnn": (106, 48), "alexnet": (75, 26)}
        for run, r in t2["runs"].items():
            precision = r["members"] and ("int8" if run.endswith("(int8)") else "fp32")
            for m, fig in r["methods"].items():
                if not fig.get("images"):
                    lines.append(f"| {m} | - | {precision} | no estimate | - | - | - | - | - |")
                    continue
                f = r["members"][m].format(precision=precision)
                info = t2["models"].get(f, {})
                p = PAPER_TABLE2.get(m, {})
                tgt = targets.get(m, (None, None))
                dur = f"{info['duration_s'] / 60:.0f} min" if info.get("duration_s") else "-"
                lines.append(f"| {m} (`{f}`) | {info.get('procedure', '-')} | {precision} | "
                             f"{_m(fig['distance_m']['mean'])} | {_m(fig['compass_deg']['mean'])} | "
                             f"{_m(p.get('distance_m', {}).get('mean'))} / {_m(p.get('compass_deg', {}).get('mean'))} | "
                             f"{_m(tgt[0], 0)} m / {_m(tgt[1], 0)} deg | {dur} | `{info.get('command')}` |")
        a = t2["alexnet_as_written"]
        lines.append(f"| alexnet, as written | the paper as written | int8 | {_m(a['distance_m'])} | "
                     f"{_m(a['compass_deg'])} | 49.8 / 17.0 | - | about 60 min | (not re-run: {a['note']}) |")
        c = t2["constant_guess"]
        lines.append(f"| constant guess (control) | the training geotags' mean | - | {_m(c['distance_m']['mean'])} "
                     f"| {_m(c['compass_deg']['mean'])} | - | - | - | `{rec['table2']['provenance']['command']}` |")
        lines += ["", "Test images scored per run (refused as training images): " + "; ".join(
            f"{run}: {r['images']} ({r.get('refused_training_images')})" for run, r in t2["runs"].items()) + "."]
        lines += [f"Left out: {x}." for x in t2.get("left_out", [])]
        lines += ["", "### Per area", "",
                  "Each test image belongs to one of the data set's two areas; an estimate nearer the other "
                  "area's centre is a wrong place, not an imprecise one.", "",
                  "| run | method | area | images | mean distance (m) | mean compass (deg) | nearer the other area |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for run, r in t2["runs"].items():
            ba = r.get("by_area") or {}
            for m, areas in (ba.get("methods") or {}).items():
                for a, v in areas.items():
                    lines.append(f"| {run} | {m} | {a} | {v['images']} | {_m(v['distance_mean_m'])} | "
                                 f"{_m(v['compass_mean_deg'])} | {100 * v['nearer_another_area']:.1f} % |")
        lines += ["", "### By labelled landmarks in view", "",
                  "| run | method | landmarks in view | images | mean distance (m) | mean compass (deg) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for run, r in t2["runs"].items():
            for m, groups in (r.get("by_landmarks_in_view") or {}).items():
                for g, v in groups.items():
                    lines.append(f"| {run} | {m} | {g} | {v['images']} | {_m(v['distance_mean_m'])} | "
                                 f"{_m(v['compass_mean_deg'])} |")
        lines += ["", "### By what the labelled landmarks in view say about the area", "",
                  "A class of one area only names the area (in this data set's world: "
                  + _area_named(_area_classes(t2)) + f"; {sum(len(a) > 1 for a in _area_classes(t2).values())} of "
                  f"{len(_area_classes(t2))} classes in both); the other classes stand in both areas.", "",
                  "| run | method | landmarks in view | images | mean distance (m) | mean compass (deg) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for run, r in t2["runs"].items():
            for m, groups in ((r.get("by_area_classes_in_view") or {}).get("methods") or {}).items():
                for g, v in groups.items():
                    lines.append(f"| {run} | {m} | {g} | {v['images']} | {_m(v['distance_mean_m'])} | "
                                 f"{_m(v['compass_mean_deg'])} |")
        sep = next((r["by_area"].get("centre_separation_m") for r in t2["runs"].values() if r.get("by_area")), None)
        if sep:
            lines += ["", f"The two areas' centres lie {sep:.0f} m apart."]
        lines += ["", f"![Table 2: mean distance, paper against ours]({Path('..') / png.name})", ""]
        plot(rec, png)
    if t2:
        lines += account(t2)
    lines += rec.get("notes_md", [])
    page.write_text("\n".join(lines) + "\n")


def _area_classes(t2: dict) -> dict:
    """Per class, the areas it stands in (the first run's ``by_area_classes_in_view``)."""
    return next((r["by_area_classes_in_view"]["classes"] for r in t2["runs"].values()
                 if (r.get("by_area_classes_in_view") or {}).get("classes")), {})


def _area_named(where: dict) -> str:
    """The classes that stand in one area only, with their area, as a phrase."""
    return ", ".join(f"{c} ({a[0]})" for c, a in where.items() if len(a) == 1) or "none"


def account(t2: dict) -> list[str]:
    """The FFNN's figure against the data set's geometry, from the record's own numbers."""
    run = next((r for k, r in t2["runs"].items() if k.startswith("paper methods") and "int8" in k), None)
    if run is None or "frcnn_ffnn" not in run["methods"]:
        return []
    ffnn = run["methods"]["frcnn_ffnn"]["distance_m"]["mean"]
    groups = (run.get("by_landmarks_in_view") or {}).get("frcnn_ffnn", {})
    areas = ((run.get("by_area") or {}).get("methods") or {}).get("frcnn_ffnn", {})
    c = t2["constant_guess"]["distance_m"]["mean"]
    out = ["", "## The FFNN against the data set's geometry", "",
           f"The FFNN on detected landmarks is {ffnn:.1f} m off on average (int8), against a target of "
           f"43 m (1.5 times the paper's 28.5 m). The constant guess of the training geotags' mean is "
           f"{c:.1f} m off: the two areas' centres lie "
           f"{(run.get('by_area') or {}).get('centre_separation_m', float('nan')):.0f} m apart, so a method "
           "that cannot tell the areas apart cannot do better than about half that."]
    if groups:
        parts = [f"{g} landmarks in view: {v['images']} images, {v['distance_mean_m']:.1f} m" for g, v in groups.items()]
        out += ["", "By the number of labelled landmarks in view (the FFNN's only input is the detected "
                "boxes; with none, its input is all zeros and its answer one fixed point): " + "; ".join(parts) + "."]
        zero = groups.get("0")
        if zero:
            n = sum(v["images"] for v in groups.values())
            rest = (ffnn * n - zero["distance_mean_m"] * zero["images"]) / max(n - zero["images"], 1)
            out += ["", f"Without the {zero['images']} images that show no landmark, the FFNN's mean would be "
                    f"{rest:.1f} m (with them {ffnn:.1f} m)."]
    if areas:
        out += ["", "Per area: " + "; ".join(f"{a}: {v['distance_mean_m']:.1f} m, "
                                             f"{100 * v['nearer_another_area']:.0f} % of estimates nearer the other "
                                             "area" for a, v in areas.items()) + "."]
    named = ((run.get("by_area_classes_in_view") or {}).get("methods") or {}).get("frcnn_ffnn", {})
    sep = (run.get("by_area") or {}).get("centre_separation_m") or float("nan")
    if named:
        where = _area_classes(t2)
        both = [c for c, a in where.items() if len(a) > 1]
        out += ["", "The paper chose its areas so that their landmarks tell them apart: \"There are different "
                "types of landmarks available in each area, which distinguished one experimental area from the "
                f"another\" (Section 3.1.1). The simulated world does not: {len(both)} of its {len(where)} classes "
                f"stand in both areas ({', '.join(both)}), and only {_area_named(where)} name one. "
                "The FFNN's input is those classes' boxes, so where only classes of both areas are in view it "
                f"must guess between two places {sep:.0f} m apart: " + "; ".join(
                    f"{g}: {v['images']} images, {v['distance_mean_m']:.1f} m" for g, v in named.items()) + "."]
        one = named.get("a class of one area only")
        if one:
            met = one["distance_mean_m"] <= 43.0
            out += ["", f"With a class that names its area in view the FFNN is {one['distance_mean_m']:.1f} m off on "
                    f"average ({'within' if met else 'above'} the 43 m target; the paper's figure is 28.5 m)"
                    + (": the method works where the world gives it what the paper's world gave it. Where only "
                       "shared classes are in view, only the boxes' layout could tell the two places apart, and the "
                       "FFNN does not learn it from 1198 images; that half of the test split, which the paper's "
                       "world (as its text describes it) would not have, keeps the whole split's mean above the "
                       "target. The simulated world was not re-rendered to match: every model and loop record "
                       "rests on it." if met else ".")]
    return out


def plot(rec: dict, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from edge_tools.localization.metrics import PAPER_TABLE2
    run = next((r for k, r in rec["table2"]["result"]["runs"].items()
                if k.startswith("paper methods") and "int8" in k), None)
    if run is None:
        return
    methods = [m for m in ("frcnn_ffnn", "cnn", "alexnet") if m in run["methods"]]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, unit in ((axes[0], "distance_m", "m"), (axes[1], "compass_deg", "deg")):
        x = np.arange(len(methods))
        ax.bar(x - 0.2, [PAPER_TABLE2[m][key]["mean"] for m in methods], 0.4, label="paper (Table 2)")
        ax.bar(x + 0.2, [run["methods"][m][key]["mean"] for m in methods], 0.4, label="ours, int8")
        ax.set_xticks(x, methods)
        ax.set_ylabel(f"mean {key.split('_')[0]} error ({unit})")
        ax.legend()
    fig.suptitle("the paper's localizers on the simulated paper data set (test split)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _upgrade(rec: dict) -> dict:
    """A record whose tables hold their own provenance (older records had one for the whole
    file); the procedure labels refreshed from the manifest (they describe the training, not
    the measurement)."""
    keys = ("commit", "dirty", "command", "date_utc", "machine")
    for n in ("1", "2"):
        t = rec.get(f"table{n}")
        if t and "provenance" not in t:
            rec[f"table{n}"] = {"rows" if n == "1" else "result": t, "provenance": {k: rec[k] for k in keys}}
    manifest = {m["file"]: m for m in load_manifest(ROOT / "models" / "manifest.json")["models"]}
    if rec.get("table1"):
        for key, row in rec["table1"]["rows"].items():
            if f"{key}.onnx" in manifest:
                row["procedure"] = procedure(manifest[f"{key}.onnx"])
    if rec.get("table2"):
        for f, info in rec["table2"]["result"]["models"].items():
            if f in manifest:
                info["procedure"] = procedure(manifest[f])
    return rec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/sim-paper")
    ap.add_argument("--tables", default="1,2", help="which tables to measure (1, 2 or both)")
    ap.add_argument("--record", default=str(ROOT / "docs" / "results" / "paper.json"))
    ap.add_argument("--page", default=str(ROOT / "docs" / "results" / "paper.md"))
    ap.add_argument("--png", default=str(ROOT / "docs" / "paper-table2.png"))
    ap.add_argument("--page-only", action="store_true")
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2); figures do not depend on it")
    args = ap.parse_args()
    global THREADS
    THREADS = args.threads
    record, page, png = Path(args.record), Path(args.page), Path(args.png)
    if args.page_only:
        write_page(_upgrade(json.loads(record.read_text())), page, png)
        return 0
    if not (ROOT / args.data / "splits" / "test.txt").is_file():
        raise SystemExit(f"{args.data}: no data set (edge simulate dataset --preset paper --seed 0 --out {args.data})")
    command = "python scripts/eval_paper.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    rec = provenance(ROOT, command.strip())
    rec["data"] = args.data
    old = json.loads(record.read_text()) if record.is_file() else {}
    tables = set(args.tables.split(","))
    keys = ("commit", "dirty", "command", "date_utc", "machine")
    for n, measure in (("1", table1), ("2", table2)):
        if n in tables:
            rec[f"table{n}"] = {"rows" if n == "1" else "result": measure(args.data),
                                "provenance": {k: rec[k] for k in keys}}
        elif old.get(f"table{n}"):                 # kept, with the provenance of the run that measured it
            rec[f"table{n}"] = _upgrade(old)[f"table{n}"]
    record.write_text(json.dumps(rec, indent=1, default=float) + "\n")
    write_page(rec, page, png)
    print(f"wrote {record}, {page}, {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
