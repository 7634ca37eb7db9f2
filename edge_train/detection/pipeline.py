"""Train -> export fp32 -> quantise int8 -> check parity -> evaluate -> ship (models/ + manifest).
What ``edge train detector`` runs."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from edge_tools.detection.datasets import load_detection_set
from edge_tools.detection.evaluation import evaluate_detector
from edge_tools.leakage import FIELD, drop_leaked, load_training_hashes, record_training_images
from edge.detection.manifest import MANIFEST, sha256_file, upsert_entry
from edge.detection.runtime import Detector

from .export import count_macs, export_onnx, quantise
from .parity import parity_report
from .train import Trainer, TrainConfig

POSTPROCESS = {"score_threshold": 0.05, "nms_threshold": 0.5, "max_detections": 100,
               "box_weights": [10.0, 10.0, 5.0, 5.0]}


def save_small_checkpoint(model, path: Path) -> None:
    """The final weights and config only (no optimiser, no history): small enough to commit."""
    torch.save({"detector": model.config.to_dict(), "models": {"B": model.state_dict()}}, path)


def entry(name: str, file: Path, model, precision: str, train_cfg: TrainConfig, command: str, duration_s: float,
          macs: dict, n_train: int, train_hashes: str | None = None) -> dict:
    c = model.config
    return {
        "name": f"{name}-{precision}", "file": file.name, "sha256": sha256_file(file), "task": "landmark-detector",
        "preset": c.preset, "precision": precision, "format": "onnx", "opset": 17, "classes": c.classes,
        "input": {"name": "image", "shape": [1, 3, c.height, c.width], "width": c.width, "height": c.height,
                  "layout": "NCHW", "channels": "RGB", "dtype": "float32",
                  "resize": "letterbox: aspect kept, image at the top-left, padded with grey 128"},
        "normalisation": {"scale": 1 / 255, "mean": c.mean, "std": c.std, "formula": "(x / 255 - mean) / std"},
        "outputs": {"rois": "(P, 4) proposals, x1 y1 x2 y2 input px",
                    "class_probs": "(P, K+1) softmax, background first",
                    "box_deltas": "(P, 4K) class-specific (dx, dy, dw, dh) against rois, weights box_weights"},
        "postprocess": POSTPROCESS,
        "architecture": {"backbone": c.preset, "anchor_sizes": c.anchor_sizes, "anchor_ratios": c.anchor_ratios,
                         "pooling": c.pooling, "fc": c.fc, "proposals": c.post_nms_test},
        "macs": macs,
        "training": {"command": command, "data": train_cfg.data, "split_file": train_cfg.split_file,
                     "train_images": n_train, "schedule": train_cfg.schedule, "epochs": train_cfg.epochs,
                     "step_epochs": train_cfg.step_epochs, "lr": train_cfg.lr, "batch_size": train_cfg.batch_size,
                     "zoom": train_cfg.zoom, "flip": train_cfg.flip, "balance": train_cfg.balance,
                     "seed": train_cfg.seed, "threads": train_cfg.threads, "duration_s": round(duration_s),
                     "checkpoint": f"checkpoints/{name}.pt", FIELD: train_hashes},
        "metrics": {},
    }


def run(cfg: TrainConfig, models_dir, name: str, calibration_images: int = 100, progress=print) -> list[dict]:
    models_dir = Path(models_dir)
    models_dir.mkdir(parents=True, exist_ok=True)
    (models_dir / "checkpoints").mkdir(exist_ok=True)
    command = "edge " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[0].endswith("edge") else \
        f"edge train detector --preset {cfg.preset} --data {cfg.data} --name {name}"
    t0 = time.time()
    trainer = Trainer(cfg)
    model = trainer.run()
    if model is None:
        progress(f"training stopped early (--stop-after); rerun the same command to resume from {cfg.out}")
        return []
    duration = trainer.elapsed_s or (time.time() - t0)
    cfg = trainer.cfg
    save_small_checkpoint(model, models_dir / "checkpoints" / f"{name}.pt")
    fp32 = export_onnx(model, models_dir / f"detector-{name}.fp32.onnx")
    progress(f"exported {fp32}")
    train_set = load_detection_set(cfg.data, "train", split_file=cfg.split_file)
    trained_on = train_set.samples[: cfg.limit] if cfg.limit else train_set.samples   # as the Trainer
    if len(trained_on) != len(trainer.cache):
        raise ValueError(f"{cfg.data}: its training split now holds {len(trained_on)} images, the model was "
                         f"trained on {len(trainer.cache)}; not recording their hashes")
    hashes = record_training_images(models_dir, f"detector-{name}", trained_on, cfg.data)
    progress(f"wrote {models_dir / hashes} (content hashes of the {len(trained_on)} training images)")
    rng = np.random.default_rng(0)
    calib = [train_set.samples[i].image for i in
             sorted(rng.choice(len(train_set), min(calibration_images, len(train_set)), replace=False))]
    int8 = quantise(fp32, models_dir / f"detector-{name}.int8.onnx", calib, model.config)
    progress(f"quantised {int8} (calibrated on {len(calib)} training images)")
    macs = count_macs(model)
    entries = []
    for precision, path in (("fp32", fp32), ("int8", int8)):
        e = entry(name, path, model, precision, cfg, command, duration, macs, len(trainer.cache), hashes)
        upsert_entry(models_dir / MANIFEST, e)
        entries.append(e)
    test = load_detection_set(cfg.data, "test", classes=model.config.classes, split_file=cfg.split_file)
    test.samples, refused = drop_leaked(test.samples, load_training_hashes(models_dir / hashes))
    if not test.samples:
        raise ValueError(f"{cfg.data}: every test image is in the training split (by content hash); "
                         "nothing left to evaluate")
    if refused:
        progress(f"refused {len(refused)} of {len(test) + len(refused)} test images found in the training split "
                 "(by content hash)")
    report = parity_report(model, Detector(fp32), [s.image for s in test.samples[:8]])
    progress(f"parity torch vs onnxruntime fp32 on {report['images']} test images: {report['detections']} detections, "
             f"max box {report['max_box_px']:.2e} px, max score {report['max_score']:.2e}, "
             f"{report['mismatched_images']} images with other detections")
    if not report["same_detections"] or report["max_box_px"] > 1e-3 or report["max_score"] > 1e-4:
        progress("WARNING: the fp32 ONNX model does not reproduce the torch model within 1e-3 px / 1e-4; "
                 "see metrics.parity_vs_torch in the manifest")
    for e, path in zip(entries, (fp32, int8)):
        res = evaluate_detector(Detector(path), test, progress=progress)
        e["metrics"] = {"test": {**{k: res[k] for k in ("images", "map50", "map70", "ap50", "ap70", "method")},
                                 "refused_training_images": len(refused)},
                        "parity_vs_torch": report if e["precision"] == "fp32" else None}
        e["sha256"] = sha256_file(path)
        upsert_entry(models_dir / MANIFEST, e)
        progress(f"{path.name}: mAP {res['map50']:.4f} @0.5, {res['map70']:.4f} @0.7 on {res['images']} test images")
    return entries
