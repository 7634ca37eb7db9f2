"""``edge train detector``, ``edge eval detector``, ``edge bench detector``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from .common import eprint, needs_extra, print_json

PRESETS = ("edge", "paper")


def register(train_sub, eval_sub, bench_sub) -> None:
    p = train_sub.add_parser("detector", help="train a landmark detector, export fp32 and int8 ONNX, "
                                              "evaluate them and add them to the manifest (needs the train extra)")
    p.add_argument("--preset", choices=PRESETS, default="edge", help="edge (default) or paper")
    p.add_argument("--data", required=True, help="a simulated data set or a Pascal VOC folder")
    p.add_argument("--name", required=True, help="model name: files models/detector-NAME.{fp32,int8}.onnx")
    p.add_argument("--models", default="models", help="where shipped models and the manifest live (default models)")
    p.add_argument("--work", help="checkpoint, log and curves (default out/train/NAME); rerun to resume")
    p.add_argument("--schedule", choices=("joint", "alternating"),
                   help="default: alternating (the four steps) for paper, joint for edge")
    p.add_argument("--epochs", type=int, default=0, help="joint epochs, or epochs per step (default 12 edge, 20 paper)")
    p.add_argument("--step-epochs", help="alternating: epochs of the four steps, e.g. 1,1,1,1")
    p.add_argument("--limit", type=int, default=0, help="train on the first N training images only")
    p.add_argument("--lr", type=float, default=0.0, help="initial learning rate (default 2e-3 edge, 1e-4 paper)")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--width", type=int, default=320, help="network input width, px (default 320)")
    p.add_argument("--height", type=int, default=240, help="network input height, px (default 240)")
    p.add_argument("--split-file", help="VOC: JSON {train: [...], test: [...]} (default: splits/ or a hash split)")
    p.add_argument("--flip", action="store_true", help="augment with left-right mirrors (real photos)")
    p.add_argument("--balance", type=float, default=0.0, metavar="T",
                   help="repeat-factor sampling: images of a class in fewer than a fraction T of the "
                        "training images come up to sqrt(T / f) times an epoch (default 0: off)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint-every", type=int, default=50, metavar="BATCHES",
                   help="also checkpoint every BATCHES batches within an epoch, so a killed run loses at most "
                        "that much (default 50; 0: at the end of each epoch only)")
    p.add_argument("--stop-after", type=int, default=0, metavar="EPOCHS",
                   help="end this run after EPOCHS epochs (the same command resumes)")
    p.set_defaults(func=cmd_train)

    p = eval_sub.add_parser("detector", help="Table 1: AP per class at IoU 0.5 and 0.7 of an ONNX detector")
    p.add_argument("--data", required=True, help="a simulated data set or a Pascal VOC folder")
    p.add_argument("--model", required=True, help="an ONNX detector listed in its folder's manifest")
    p.add_argument("--split", choices=("train", "test", "all"),
                   help="default test; a folder the model was not trained on, without splits: all")
    p.add_argument("--split-file", help="VOC split JSON (default: the one the model was trained with, if any)")
    p.add_argument("--method", choices=("all-point", "coco101"), default="all-point",
                   help="AP interpolation (default all-point, as Pascal VOC 2010+)")
    p.add_argument("--plots", help="folder for pr-curves.png and examples.png (default out/eval/<model>)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    _tiling_args(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_eval)

    p = bench_sub.add_parser("detector", help="time a detector per 320x240 frame: int8, fp32 and torch")
    p.add_argument("--model", required=True, help="the int8 ONNX detector")
    p.add_argument("--fp32", help="the fp32 ONNX model (default: the .fp32.onnx beside --model)")
    p.add_argument("--checkpoint", help="torch checkpoint for the torch time (default: the manifest's; "
                                        "needs the train extra)")
    p.add_argument("--data", help="images to time on (default: synthetic noise frames)")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--threads", type=int, default=2)
    _tiling_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)


def _tiling_args(p) -> None:
    p.add_argument("--tiles", type=int, default=1, metavar="N",
                   help="also detect on an N x N grid of overlapping crops of each image and merge, for small "
                        "objects (default 1: the whole image only; 2: the whole image and its four corners, "
                        "5 passes a frame)")
    p.add_argument("--tile-fraction", type=float, default=0.6, metavar="F",
                   help="each crop's share of the image's width and height (default 0.6)")


def cmd_train(args) -> int:
    with needs_extra("edge train detector", "train"):
        from edge_train.detection.pipeline import run
        from edge_train.detection.train import TrainConfig
    steps = [int(v) for v in args.step_epochs.split(",")] if args.step_epochs else []
    if steps and len(steps) != 4:
        raise ValueError("--step-epochs takes four numbers, one per step")
    if not 0.0 <= args.balance <= 1.0:
        raise ValueError(f"--balance {args.balance:g}: a fraction of the training images, 0 to 1")
    cfg = TrainConfig(preset=args.preset, data=args.data, out=args.work or f"out/train/{args.name}",
                      schedule=args.schedule or "", epochs=args.epochs, lr=args.lr, batch_size=args.batch_size,
                      seed=args.seed, threads=args.threads, limit=args.limit, split_file=args.split_file,
                      width=args.width, height=args.height, step_epochs=steps, stop_after=args.stop_after,
                      checkpoint_every=args.checkpoint_every,
                      flip=args.flip, balance=args.balance)
    entries = run(cfg, args.models, args.name, progress=eprint)
    for e in entries:
        m = e["metrics"]["test"]
        print(f"{e['file']}: mAP {m['map50']:.4f} @0.5, {m['map70']:.4f} @0.7 on {m['images']} test images")
    return 0


def split_file_for(model_path: Path, entry: dict, data: str) -> str | None:
    """The split file the model was trained with, when ``data`` is that data set (it holds every
    image the split lists); None for any other folder."""
    name = (entry.get("training") or {}).get("split_file")
    if not name:
        return None
    candidate = model_path.resolve().parent / Path(name).name
    trained_on = Path((entry.get("training") or {}).get("data", "")).name
    if not candidate.is_file():
        if trained_on and Path(data).resolve().name == trained_on:
            raise FileNotFoundError(f"{candidate}: the split the model was trained with is missing "
                                    "(pass --split-file to evaluate on another split)")
        return None
    listed = json.loads(candidate.read_text())
    root = Path(data)
    images = root / "images" if (root / "images").is_dir() else root
    names = [n for part in ("train", "test") for n in listed.get(part, [])]
    if names and all((images / Path(n).name).is_file() for n in names):
        return str(candidate)
    return None


def _resolve_split(args, detector) -> tuple[str, str | None, str]:
    """(split, split file, a note): a folder other than the model's training data, with no
    splits of its own, is new to the model, so all of its images are evaluated."""
    from edge_tools.detection.datasets import has_own_splits

    split_file = args.split_file or split_file_for(Path(args.model), detector.entry, args.data)
    if split_file or has_own_splits(args.data) or args.split is not None:
        return args.split or "test", split_file, ""
    training = detector.entry.get("training") or {}
    trained_on = Path(training.get("data", "")).name
    if trained_on and not training.get("split_file") and Path(args.data).resolve().name == trained_on:
        return "test", None, ""              # trained on this folder's hash split
    return "all", None, " (a folder the model was not trained on, without splits: all of its images)"


def cmd_eval(args) -> int:
    from edge.detection.runtime import Detector

    with needs_extra("edge eval detector", "tools"):
        import matplotlib  # noqa: F401  (the plots)

        from edge_tools.detection.datasets import load_detection_set
        from edge_tools.detection.evaluation import PAPER_TABLE1, evaluate_detector, format_table1
        from edge_tools.detection.report import draw_examples, plot_pr_curves
        from edge_tools.leakage import refuse_training_images

    detector = Detector(args.model, threads=args.threads, tiles=args.tiles, tile_fraction=args.tile_fraction)
    split, split_file, note = _resolve_split(args, detector)
    dataset = load_detection_set(args.data, split, classes=detector.classes, split_file=split_file)
    # no leaking evaluation: whatever the split says, an image the model was trained on is not scored
    # (--split train is the training fit, asked for by name: nothing refused there)
    refused = None
    if split != "train":
        dataset.samples, refused, message = refuse_training_images(dataset.samples, args.model, detector.entry)
        eprint(message)
    eprint(f"evaluating {args.model} on {len(dataset)} {split} images of {args.data}"
           + (f" (split {split_file})" if split_file else "") + note)
    res = evaluate_detector(detector, dataset, method=args.method, progress=eprint, keep=True)
    gts, dets = res.pop("_gts"), res.pop("_dets")
    res["split_file"] = split_file
    res["refused_training_images"] = refused
    res["tiles"], res["tile_fraction"] = args.tiles, (args.tile_fraction if args.tiles > 1 else None)
    plots = Path(args.plots or f"out/eval/{Path(args.model).stem}")
    plots.mkdir(parents=True, exist_ok=True)
    res["plots"] = [str(plot_pr_curves(gts, dets, detector.classes, plots / "pr-curves.png",
                                       title=f"{Path(args.model).name} on {dataset.root.name} ({split})",
                                       method=args.method)),
                    str(draw_examples(dataset, gts, dets, detector.classes, plots / "examples.png"))]
    if args.json:
        print_json(res)
    else:
        print(format_table1(res, PAPER_TABLE1))
        print(f"{res['images']} images" + (f" ({refused} refused: in the training split)" if refused else "")
              + f", AP {args.method}, {res['ms_per_image']:.1f} ms per image; plots in {plots}")
    return 0


def cmd_bench(args) -> int:
    import numpy as np

    from edge.detection.runtime import Detector

    model = Path(args.model)
    if args.fp32 and not Path(args.fp32).is_file():
        raise FileNotFoundError(f"{args.fp32}: no such model file")
    fp32 = Path(args.fp32) if args.fp32 else model.with_name(model.name.replace(".int8.onnx", ".fp32.onnx"))
    int8 = Detector(model, threads=args.threads, tiles=args.tiles, tile_fraction=args.tile_fraction)
    frames = _bench_frames(args.data, int8.width, int8.height, min(args.frames, 50))
    out = {"cpu": _cpu_name(), "cores": os.cpu_count(), "threads": args.threads, "frames": args.frames,
           "tiles": args.tiles,
           "input": [int8.width, int8.height],
           "macs": int8.entry.get("macs"), "models": {}}
    runners = {int8.entry.get("precision", "model"): int8}
    if fp32.is_file() and fp32 != model:
        runners["fp32"] = Detector(fp32, threads=args.threads, tiles=args.tiles, tile_fraction=args.tile_fraction)
    elif "fp32" not in runners:
        out["fp32"] = f"not measured: {fp32.name} not found (pass --fp32)"
    for name, det in runners.items():
        out["models"][name] = _time(lambda f, d=det: d.detect(f), frames, args.frames, graph=lambda x, d=det: d.run_graph(x),
                                    pre=det.preprocess)
        out["models"][name]["file"] = str(det.path)
    ckpt = args.checkpoint or _manifest_checkpoint(model, int8.entry)
    if ckpt and args.tiles > 1:
        out["torch"] = "not measured: the torch path has no tiling"
    elif ckpt:
        try:
            import torch

            from edge_train.detection.evaluate import detect_image
            from edge_train.detection.export import load_checkpoint
        except ImportError:
            out["torch"] = "not measured: the train extra (torch) is not installed"
        else:
            torch.set_num_threads(args.threads)
            tm = load_checkpoint(ckpt)
            out["models"]["torch"] = _time(lambda f: detect_image(tm, f), frames, args.frames)
            out["models"]["torch"]["file"] = str(ckpt)
    if args.json:
        print_json(out)
    else:
        macs = out["macs"] or {}
        print(f"{out['cpu']}, {out['cores']} cores")
        print(f"{model.name}: {macs.get('total_at_max_proposals', 0) / 1e6:.0f} M MACs per frame "
              f"({macs.get('conv', 0) / 1e6:.0f} M in convolutions), {args.threads} threads, {args.frames} frames")
        for name, r in out["models"].items():
            extra = f", graph alone {r['graph_median_ms']:.2f} ms" if "graph_median_ms" in r else ""
            print(f"  {name:<6} median {r['median_ms']:.2f} ms, p90 {r['p90_ms']:.2f} ms per frame{extra}")
    return 0


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def _manifest_checkpoint(model: Path, entry: dict) -> str | None:
    rel = (entry.get("training") or {}).get("checkpoint")
    if rel and (model.resolve().parent / rel).is_file():
        return str(model.resolve().parent / rel)
    return None


def _bench_frames(data, width, height, n):
    import cv2
    import numpy as np

    if data:
        with needs_extra("edge bench --data", "tools"):
            from edge_tools.detection.datasets import load_detection_set

        ds = load_detection_set(data, "all")
        frames = [cv2.imread(str(s.image), cv2.IMREAD_COLOR) for s in ds.samples[:n]]
        if any(f is None for f in frames):
            raise OSError(f"{data}: some images cannot be read")
        return frames
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for _ in range(n)]


def _time(fn, frames, total, graph=None, pre=None) -> dict:
    import numpy as np

    if not frames:
        raise ValueError("no frames to time")
    for f in frames[:5]:
        fn(f)
    ts = []
    for i in range(total):
        t = time.perf_counter()
        fn(frames[i % len(frames)])
        ts.append(time.perf_counter() - t)
    r = {"median_ms": 1000 * float(np.median(ts)), "p90_ms": 1000 * float(np.percentile(ts, 90)),
         "mean_ms": 1000 * float(np.mean(ts))}
    if graph is not None:
        xs = [pre(f)[0] for f in frames]
        gs = []
        for i in range(total):
            t = time.perf_counter()
            graph(xs[i % len(xs)])
            gs.append(time.perf_counter() - t)
        r["graph_median_ms"] = 1000 * float(np.median(gs))
    return r
