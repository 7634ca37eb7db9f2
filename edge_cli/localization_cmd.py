"""``edge train localizer``, ``edge train localization-suite``, ``edge eval localization``,
``edge bench localizer``."""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path

from .common import eprint, needs_extra, print_json

TRAINABLE = ("ffnn", "cnn", "alexnet", "edge-cnn", "place")


def register(train_sub, eval_sub, bench_sub) -> None:
    p = train_sub.add_parser("localizer", help="train one localizer (the paper's ffnn, cnn, alexnet; the edge "
                                               "edge-cnn; the place database), export fp32 and int8 ONNX and add "
                                               "them to the manifest (needs the train extra)")
    p.add_argument("--method", choices=TRAINABLE, required=True)
    p.add_argument("--data", required=True, help="a geotagged data set (the simulator's: geotags.csv, splits/)")
    p.add_argument("--name", default="sim", help="model name suffix: models/<method>-NAME.*.onnx (default sim)")
    p.add_argument("--models", default="models", help="where shipped models and the manifest live (default models)")
    p.add_argument("--work", help="checkpoint, log and curves (default out/train/<method>-NAME); rerun to resume")
    p.add_argument("--epochs", type=int, default=0,
                   help="cnn/alexnet: default 48 (the paper's); edge-cnn: default 60; ffnn: trainbr epochs "
                        "(default 1000, MATLAB's)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (cnn, alexnet, edge-cnn)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stop-after", type=int, default=0, metavar="EPOCHS",
                   help="cnn, alexnet, edge-cnn: end this run after EPOCHS epochs (the same command resumes); "
                        "ffnn: a finished run with the same settings is exported again, not retrained")
    p.add_argument("--responses", choices=("raw", "normalised"), default="raw",
                   help="cnn, alexnet: regress the raw degrees (default, the paper as written) or responses "
                        "standardised by their training mean and deviation (MATLAB's advice; folded back at export)")
    p.add_argument("--solver", choices=("sgdm", "adam"), default="sgdm",
                   help="cnn, alexnet: the optimiser (default sgdm, the paper's; adam: MATLAB's adam defaults)")
    p.add_argument("--l2", type=float, default=1e-4,
                   help="cnn, alexnet: L2 regularisation (weight decay; default 1e-4, MATLAB's)")
    p.add_argument("--compass", choices=("degrees", "sincos"), default="degrees",
                   help="cnn, alexnet: regress the compass in degrees (default, the paper's FC 3) or as its sine and "
                        "cosine (FC 4, with --responses normalised; the graph still writes degrees)")
    p.add_argument("--compass-weight", type=float, default=1.0, metavar="W",
                   help="cnn, alexnet with --responses normalised: the compass response's share of the loss, as W "
                        "times a position axis's (its standardising deviation divided by sqrt(W); default 1)")
    p.add_argument("--augment", choices=("none", "yaw-shift"), default="none",
                   help="cnn, alexnet: none (default, the paper as written) or yaw-shift: each training image "
                        "jittered in brightness and colour and shifted as a camera yawing in place sees it, the "
                        "compass response turned by the same angle")
    p.add_argument("--lr", type=float, default=0.0,
                   help="cnn, alexnet: initial learning rate (default 1e-6, the paper's); divided by 10 every 20 epochs")
    p.add_argument("--labels", choices=("truth", "geotag"), default="truth",
                   help="edge-cnn: train on the surveyed poses (default) or on the recorded geotags")
    p.set_defaults(func=cmd_train)

    p = train_sub.add_parser("localization-suite", help="ship the landmark map and write the suite file that ties "
                                                         "the localizers together, with sigmas calibrated on "
                                                         "validation images")
    p.add_argument("--data", required=True)
    p.add_argument("--name", default="sim")
    p.add_argument("--models", default="models")
    p.add_argument("--detector", default="detector-edge-sim.{precision}.onnx")
    p.add_argument("--threads", type=int, default=2)
    p.set_defaults(func=cmd_suite)

    p = eval_sub.add_parser("localization", help="Table 2 of the paper for every localizer of a models folder")
    p.add_argument("--data", required=True, help="a geotagged data set")
    p.add_argument("--models", default="models", help="the folder with the suite file (default models)")
    p.add_argument("--suite", help="the suite file (default: the only localization-*.json in --models)")
    p.add_argument("--split", choices=("train", "test", "all"), default="test")
    p.add_argument("--precision", choices=("int8", "fp32"), default="int8")
    p.add_argument("--methods", help="comma-separated subset (default all): frcnn_ffnn,cnn,alexnet,edge_cnn,"
                                     "place,geometric,edge,edge_compass")
    p.add_argument("--reference", choices=("truth", "geotag"), default="truth",
                   help="score against the simulator's truth (default) or the recorded geotags (the paper's)")
    p.add_argument("--limit", type=int, default=0, help="the first N images only")
    p.add_argument("--member", action="append", default=[], metavar="KEY=FILE",
                   help="use FILE (in --models, {precision} allowed) for the suite's member KEY, e.g. "
                        "cnn=cnn-as-written-sim.{precision}.onnx for an ablation row; repeatable")
    p.add_argument("--plots", help="folder for cdf.png and error-map.png (default out/eval/localization-<split>)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    p.add_argument("--record", action="store_true", help="write each method's Table 2 figures into the manifest")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_eval)

    p = bench_sub.add_parser("localizer", help="time the whole-image localizers per frame: int8, fp32, torch")
    p.add_argument("--models", default="models")
    p.add_argument("--suite", help="the suite file (default: the only localization-*.json in --models)")
    p.add_argument("--methods", default="cnn,edge_cnn", help="comma-separated: cnn, alexnet, edge_cnn")
    p.add_argument("--data", help="images to time on (default: synthetic noise frames)")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)


def _command() -> str:
    return "edge " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def cmd_train(args) -> int:
    with needs_extra("edge train localizer", "train"):
        import torch  # noqa: F401

        from edge_train.localization import pipeline
    method = args.method
    work = Path(args.work or f"out/train/{method}-{args.name}")
    models = Path(args.models)
    models.mkdir(parents=True, exist_ok=True)
    command = _command()
    if method == "ffnn":
        from edge_train.localization.paper_ffnn import finished_run, train_paper_ffnn
        epochs = args.epochs or 1000
        if finished_run(work, args.data, epochs, args.seed):
            eprint(f"{work}: a finished trainbr run with these settings; exporting it")
        else:
            train_paper_ffnn(args.data, work, epochs=epochs, seed=args.seed, progress=eprint)
        pipeline.ship_paper_ffnn(work, args.data, models, args.name, command, progress=eprint)
    elif method in ("cnn", "alexnet"):
        from edge_train.localization.cnn import CNNTrainConfig, CNNTrainer
        cfg = CNNTrainConfig(data=args.data, arch=method, work=str(work), epochs=args.epochs or 48,
                             seed=args.seed, threads=args.threads, stop_after=args.stop_after,
                             responses=args.responses, lr=args.lr or 1e-6, solver=args.solver,
                             augment=args.augment, compass_weight=args.compass_weight,
                             compass=args.compass, l2=args.l2)
        if _trained(CNNTrainer(cfg), work):
            pipeline.ship_paper_cnn(work, args.data, models, args.name, command, progress=eprint)
    elif method == "edge-cnn":
        from edge_train.localization.edge_cnn import EdgeCNNConfig, EdgeCNNTrainer
        cfg = EdgeCNNConfig(data=args.data, work=str(work), epochs=args.epochs or 60, seed=args.seed,
                            threads=args.threads, labels=args.labels, stop_after=args.stop_after)
        if _trained(EdgeCNNTrainer(cfg), work):
            pipeline.ship_edge_cnn(work, args.data, models, args.name, command, progress=eprint)
    else:
        pipeline.ship_place_database(args.data, models, args.name, command, progress=eprint)
    return 0


def _trained(trainer, work) -> bool:
    """Runs (or resumes) a trainer; whether its schedule is finished, so the model can ship."""
    trainer.run()
    if not trainer.finished:
        eprint(f"{work}: {trainer.epoch} of {trainer.cfg.epochs} epochs done; run the same command to go on")
    return trainer.finished


def cmd_suite(args) -> int:
    with needs_extra("edge train localization-suite", "train"):
        from edge_train.localization.suite_build import build_suite
    build_suite(args.data, args.models, args.name, args.detector, _command(), threads=args.threads, progress=eprint)
    return 0


def _members(pairs) -> dict[str, str]:
    out = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key or not value or "/" in value:
            raise ValueError(f"--member {pair!r}: expected KEY=FILE, a file name in --models")
        out[key] = value                   # its placeholders are checked with the suite's own members
    return out


def _suite(args, methods=None, precision="int8"):
    from edge.localization.suite import LocalizationSuite, find_suite
    path = Path(args.suite) if args.suite else find_suite(args.models)
    return LocalizationSuite(path, precision=precision, threads=args.threads, methods=methods,
                             members=_members(getattr(args, "member", None)))


def cmd_eval(args) -> int:
    with needs_extra("edge eval localization", "tools"):
        import matplotlib  # noqa: F401  (the plots)

        from edge_tools.localization.dataset import load_geo_set
        from edge_tools.localization.evaluation import (
            evaluate_localization,
            format_table2,
            plot_localization,
            public,
        )

    if args.record and args.member:
        raise ValueError("--record with --member: the figures would be written to the suite's own entries")
    methods = tuple(m.strip() for m in args.methods.split(",")) if args.methods else None
    suite = _suite(args, methods, args.precision)
    gs = load_geo_set(args.data, args.split)
    if args.limit:
        gs.samples = gs.samples[: args.limit]
    refused = None
    if args.split != "train":
        from edge_tools.leakage import refuse_suite_training_images
        files = {f.format(precision=args.precision) for f in suite.config["models"].values()}
        members = sorted(f for f in files if (suite.file.parent / f).is_file())
        gs.samples, refused, msg = refuse_suite_training_images(gs.samples, suite.file.parent, members)
        eprint(msg)
    eprint(f"localizing {len(gs)} {args.split} images of {args.data} with {', '.join(suite.methods)} "
           f"({args.precision})")
    res = evaluate_localization(suite, gs, args.reference, progress=eprint)
    plots = Path(args.plots or f"out/eval/localization-{args.split}")
    res["plots"] = plot_localization(res, plots, f"{len(gs)} {args.split} images of {Path(args.data).name}, "
                                                 f"{args.precision}")
    out = public(res)
    out["refused_training_images"] = refused
    out["members"] = dict(suite.config["models"])
    if args.record:
        _record(suite, out)
    if args.json:
        print_json(out)
    else:
        print(format_table2(out))
        print(f"plots: {', '.join(res['plots'])}")
    return 0


def _record(suite, res: dict) -> None:
    """Writes each member model's figures into its manifest entry (the file is unchanged)."""
    from edge.detection.manifest import load_manifest, upsert_entry
    manifest_file = suite.file.parent / "manifest.json"
    members = {"frcnn_ffnn": "frcnn_ffnn", "cnn": "cnn", "alexnet": "alexnet", "edge_cnn": "edge_cnn"}
    files = {m: suite.config["models"][k].format(precision=suite.precision) for m, k in members.items()
             if k in suite.config["models"]}
    files.update({m: suite.file.name for m in ("geometric", "place", "edge", "edge_compass")})
    data = load_manifest(manifest_file)
    by_file = {e["file"]: e for e in data["models"]}
    for method, fig in res["methods"].items():
        entry = by_file.get(files.get(method, ""))
        if entry is None or not fig.get("images"):
            continue
        entry.setdefault("metrics", {}).setdefault(res["split"], {})[method] = {
            "images": fig["images"], "coverage": fig["coverage"], "reference": res["reference"],
            "distance_m": fig["distance_m"], "compass_deg": fig["compass_deg"],
            **({"uncertainty": fig["uncertainty"]} if "uncertainty" in fig else {})}
    for entry in by_file.values():
        upsert_entry(manifest_file, entry)


def cmd_bench(args) -> int:
    import numpy as np

    from .detector_cmd import _bench_frames, _cpu_name, _time

    wanted = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = set(wanted) - {"cnn", "alexnet", "edge_cnn"}
    if bad:
        raise ValueError(f"--methods: unknown {sorted(bad)}; choose from cnn, alexnet, edge_cnn")
    out = {"cpu": _cpu_name(), "cores": os.cpu_count(), "threads": args.threads, "frames": args.frames, "methods": {}}
    frames = _bench_frames(args.data, 320, 240, min(args.frames, 50))
    for m in wanted:
        row = {}
        for precision in ("int8", "fp32"):
            suite = _suite(args, (m,), precision)
            model = suite.cnn if m == "cnn" else suite.alexnet if m == "alexnet" else suite.edge_cnn
            x = [model.prepare(f) for f in frames]
            r = _time(lambda f, mod=model: mod.estimate(f), frames, args.frames)
            gs = []
            for i in range(args.frames):
                t = time.perf_counter()
                model.session.run(None, {model.input_name: x[i % len(x)]})
                gs.append(time.perf_counter() - t)
            r["graph_median_ms"] = 1e3 * float(np.median(gs))
            r["file"] = str(model.path)
            r["macs"] = (model.entry.get("architecture") or {}).get("macs")
            row[precision] = r
        row["torch"] = _torch_time(m, suite, frames, args)
        out["methods"][m] = row
    if args.json:
        print_json(out)
    else:
        print(f"{out['cpu']}, {out['cores']} cores, {args.threads} threads, {args.frames} frames")
        for m, row in out["methods"].items():
            macs = (row["int8"].get("macs") or 0) / 1e6
            print(f"{m}: {macs:.0f} M MACs per frame")
            for name, r in row.items():
                if isinstance(r, str):
                    print(f"  {name:<6} {r}")
                else:
                    graph = f" (graph alone {r['graph_median_ms']:.2f} ms)" if "graph_median_ms" in r else ""
                    print(f"  {name:<6} median {r['median_ms']:.2f} ms, p90 {r['p90_ms']:.2f} ms per frame{graph}")
    return 0


def _torch_time(method: str, suite, frames, args):
    try:
        import torch
    except ImportError:
        return "not measured: the train extra (torch) is not installed"
    torch.set_num_threads(args.threads)
    model = suite.cnn if method == "cnn" else suite.alexnet if method == "alexnet" else suite.edge_cnn
    rel = (model.entry.get("training") or {}).get("checkpoint")
    if not rel:
        return f"not measured: {model.path.name} ships no torch checkpoint (train it to time torch)"
    ckpt = model.path.parent / rel
    if not ckpt.is_file():
        return f"not measured: {ckpt} not found"
    if method == "edge_cnn":
        from edge_train.localization.edge_cnn import ExportLocalizer, load_edge_cnn
        net = ExportLocalizer(load_edge_cnn(ckpt)).eval()
    else:
        from edge_train.localization.cnn import load_cnn_checkpoint
        net, _ = load_cnn_checkpoint(ckpt)

    def run(f):
        with torch.no_grad():
            net(torch.from_numpy(model.prepare(f)))

    from .detector_cmd import _time
    r = _time(run, frames, args.frames)
    r["file"] = str(ckpt)
    return r

