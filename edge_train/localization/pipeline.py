"""From trained localizers to shipped ones: ONNX fp32 and int8 files in ``models/``, each with
a manifest entry (sha256, input spec, normalisation, training command, metrics), and the
suite file that ties them to the detector, the surveyed landmark map and the place database,
with the uncertainty calibration measured on validation images."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from edge.detection.manifest import sha256_file, upsert_entry

from ..quantise import last_node, quantise_static
from .export import count_conv_fc_macs, export_image_model

MANIFEST = "manifest.json"


def _entry(name, file: Path, task, preset, precision, command, **extra) -> dict:
    e = {"name": name, "file": file.name, "sha256": sha256_file(file), "task": task, "preset": preset,
         "precision": precision, "format": file.suffix.lstrip("."), "bytes": file.stat().st_size}
    if file.suffix == ".onnx":
        e["opset"] = 17
    e.update(extra)
    e.setdefault("training", {})["command"] = command
    return e


def _write(models: Path, entry: dict) -> dict:
    upsert_entry(models / MANIFEST, entry)
    return entry


def _record_training(models: Path, stem: str, samples, data) -> dict:
    """Writes the content hashes of the images a localizer was trained on
    (``train-images/STEM.sha256``); the ``training`` fields that name them."""
    from edge_tools.leakage import FIELD, record_training_images
    return {FIELD: record_training_images(models, stem, [s.image for s in samples], str(data))}


# -- the paper's FFNN ---------------------------------------------------------------------
def ship_paper_ffnn(work, data, models, name: str, command: str, progress=print) -> list[dict]:
    from edge_tools.localization.dataset import load_geo_set

    from .ffnn_onnx import export_ffnn
    from .paper_ffnn import labelled_inputs, load_paper_ffnn

    work, models = Path(work), Path(models)
    net, xs, ts = load_paper_ffnn(work / "ffnn.npz")
    summary = json.loads((work / "summary.json").read_text())
    fp32 = models / f"ffnn-{name}.fp32.onnx"
    int8 = models / f"ffnn-{name}.int8.onnx"
    export_ffnn(net, xs, ts, fp32)
    gs = load_geo_set(data, "train")
    x = labelled_inputs(gs.samples, len(gs.classes)).astype(np.float32)
    # the two matrix products only: the scalings around them hold degrees (latitude 35.7,
    # longitude 139.5) that an 8-bit tensor would round by a fraction of a degree
    quantise_static(fp32, int8, [x[i:i + 1] for i in range(0, len(x), 4)], per_channel=False, op_types=("MatMul",))
    common = {
        "classes": gs.classes,
        "input": {"name": "boxes", "shape": ["n", 72], "dtype": "float32",
               "layout": "9 classes x 2 highest-scoring detections x [x, y, w, h] (top-left, size, px of the "
                         "320x240 image); zeros where absent"},
        "normalisation": {"inputs": "mapminmax to [-1, 1] inside the graph", "targets": "mapminmax reversed inside"},
        "outputs": {"estimate": "(n, 3) latitude deg, longitude deg, magnetic compass deg"},
        "architecture": {"layers": [72, 48, 3], "activation": "satlins (both layers)"},
        "trainbr": {k: summary[k] for k in ("epochs_run", "stop", "gamma", "n_params", "alpha", "beta", "sse")},
    }
    out = []
    hashes = _record_training(models, f"ffnn-{name}", gs.samples, data)
    for precision, f in (("fp32", fp32), ("int8", int8)):
        e = _entry(f"ffnn-{name}-{precision}", f, "localizer-ffnn", "paper", precision, command, **common)
        e["training"].update(hashes)
        e["training"].update({"data": str(data), "train_images": summary["train_images"],
                              "targets": "recorded geotags", "duration_s": round(summary["seconds"])})
        out.append(_write(models, e))
        progress(f"shipped {f}")
    return out


# -- whole-image networks -----------------------------------------------------------------
SMALL_CHECKPOINT_BYTES = 20_000_000


def _small_checkpoint(models: Path, name: str, state: dict) -> str | None:
    """``models/checkpoints/NAME.pt`` (the weights, for the torch timing and parity), when
    small enough to ship; None otherwise (AlexNet's 57 M parameters)."""
    (models / "checkpoints").mkdir(exist_ok=True)
    path = models / "checkpoints" / f"{name}.pt"
    torch.save(state, path)
    if path.stat().st_size > SMALL_CHECKPOINT_BYTES:
        path.unlink()
        return None
    return f"checkpoints/{name}.pt"
def _calibration_inputs(images, hw, n: int, progress=None) -> list[np.ndarray]:
    from .cnn import load_image
    picks = images[:: max(len(images) // n, 1)][:n]
    return [np.ascontiguousarray(load_image(p, hw).transpose(2, 0, 1)[None], dtype=np.float32) for p in picks]


def _parity(model: torch.nn.Module, onnx_file: Path, inputs: list[np.ndarray]) -> float:
    import onnxruntime as ort
    sess = ort.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    worst = 0.0
    model.eval()
    with torch.no_grad():
        for x in inputs:
            a = model(torch.from_numpy(x)).numpy()
            b = sess.run(None, {name: x})[0]
            worst = max(worst, float(np.abs(a - b).max()))
    return worst


def ship_paper_cnn(work, data, models, name: str, command: str, progress=print) -> list[dict]:
    """The paper's CNN or AlexNet from ``work/checkpoint.pt`` (the finished schedule)."""
    from edge_tools.localization.dataset import load_geo_set

    from .cnn import load_cnn_checkpoint

    work, models = Path(work), Path(models)
    model, state = load_cnn_checkpoint(work / "checkpoint.pt")
    cfg = state["config"]
    arch = cfg["arch"]
    hw = model.input_hw
    fp32 = models / f"{arch}-{name}.fp32.onnx"
    int8 = models / f"{arch}-{name}.int8.onnx"
    export_image_model(model, fp32, hw)
    gs = load_geo_set(data, "train")
    calib = _calibration_inputs([s.image for s in gs.samples], hw, 64)
    progress(f"quantising {fp32.name} on {len(calib)} training images")
    quantise_static(fp32, int8, calib, nodes_to_exclude=last_node(fp32, "Gemm"))
    parity = _parity(model, fp32, calib[:8])
    ckpt = _small_checkpoint(models, f"{arch}-{name}", {"config": cfg, "model": model.state_dict()})
    common = {
        "input": {"name": "image", "shape": [1, 3, hw[0], hw[1]], "width": hw[1], "height": hw[0], "layout": "NCHW",
               "channels": "RGB", "dtype": "float32", "range": "0..255",
               "resize": "stretched to the input size (aspect not kept), bilinear", "interpolation": "linear"},
        "normalisation": {"zerocenter": "the mean training image is subtracted inside the graph"},
        "outputs": {"estimate": "(1, 3) latitude deg, longitude deg, magnetic compass deg"},
        "architecture": {"arch": arch, "parameters": int(sum(p.numel() for p in model.parameters())),
                      "macs": count_conv_fc_macs(model, hw)},
        "parity": {"fp32_vs_torch_max_abs": parity},
    }
    out = []
    history = state["history"]
    limit = cfg.get("limit") or 0
    hashes = _record_training(models, f"{arch}-{name}", gs.samples[:limit] if limit else gs.samples, data)
    for precision, f in (("fp32", fp32), ("int8", int8)):
        e = _entry(f"{arch}-{name}-{precision}", f, "localizer-cnn", "paper", precision, command, **common)
        e["training"]["checkpoint"] = ckpt
        e["training"].update(hashes)
        e["training"].update({k: cfg[k] for k in ("data", "epochs", "batch", "lr", "lr_drop_every", "lr_drop",
                                                    "momentum", "l2", "seed")})
        responses = cfg.get("responses", "raw")
        solver = cfg.get("solver", "sgdm")
        augment = cfg.get("augment", "none")
        weight = cfg.get("compass_weight", 1.0)
        compass = cfg.get("compass", "degrees")
        as_written = (responses == "raw" and cfg["lr"] == 1e-6 and cfg["epochs"] == 48 and solver == "sgdm"
                      and augment == "none" and compass == "degrees" and cfg["l2"] == 1e-4)
        e["training"].update({"solver": solver, "augment": augment, "compass_weight": weight, "compass": compass, "loss": "half mean squared error (MATLAB regressionLayer)",
                              "procedure": "the paper as written" if as_written else
                              "documented deviation: " + ", ".join(
                                  ([f"responses {responses} (training mean {np.round(state['response_mean'], 6).tolist()}, "
                                    f"deviation {np.round(state['response_std'], 6).tolist()}; undone after the last layer, in float64)"]
                                   if responses != "raw" else [])
                                  + (["the compass regressed as its sine and cosine (FC 4 for the paper's FC 3; "
                                      "its degrees atan2 of them inside the graph)"] if compass == "sincos" else [])
                                  + ([f"the compass response weighted {weight:g} times a position axis in the "
                                      f"half-MSE (its deviation divided by {math.sqrt(weight):.3g})"]
                                     if weight != 1.0 else [])
                                  + ([f"solver {solver} (MATLAB's defaults)"] if solver != "sgdm" else [])
                                  + (["training images augmented (yaw-shift: brightness and colour jitter, a shift "
                                      "of up to 16 px as a camera yawing in place sees it, the compass response "
                                      "turned by the same angle)"] if augment != "none" else [])
                                  + ([f"initial learning rate {cfg['lr']:g}"] if cfg["lr"] != 1e-6 else [])
                                  + ([f"L2 regularisation {cfg['l2']:g} (MATLAB's default: 1e-4)"]
                                     if cfg["l2"] != 1e-4 else [])
                                  + ([f"{cfg['epochs']} epochs"] if cfg["epochs"] != 48 else [])),
                              "targets": f"recorded geotags, {responses} degrees", "train_images": len(gs),
                              "duration_s": round(state.get("elapsed_s", 0)),
                              "final_half_mse": history[-1]["loss"] if history else None})
        out.append(_write(models, e))
        progress(f"shipped {f} ({f.stat().st_size / 1e6:.1f} MB); fp32 parity {parity:.2e}")
    return out


def ship_edge_cnn(work, data, models, name: str, command: str, progress=print) -> list[dict]:
    """The edge CNN from ``work/best.pt`` (best validation mean error), with its sigmas
    calibrated on the validation images for each precision."""
    import onnxruntime as ort

    from edge_tools.localization.dataset import load_geo_set
    from edge_tools.localization.metrics import calibration_factor

    from .edge_cnn import (
        INPUT_HW,
        ExportLocalizer,
        load_edge_cnn,
        load_small,
        split_train_val,
        targets_of,
    )

    work, models = Path(work), Path(models)
    net = load_edge_cnn(work / "best.pt")
    state = torch.load(work / "checkpoint.pt", map_location="cpu", weights_only=False)
    cfg = state["config"]
    fp32 = models / f"edge-cnn-{name}.fp32.onnx"
    int8 = models / f"edge-cnn-{name}.int8.onnx"
    export_image_model(ExportLocalizer(net), fp32, INPUT_HW)
    gs = load_geo_set(data, "train")
    train, val = split_train_val(gs.samples, cfg["val_fraction"])
    calib = [np.ascontiguousarray(load_small(s.image).transpose(2, 0, 1)[None], dtype=np.float32)
             for s in train[:: max(len(train) // 64, 1)][:64]]
    # the decoding (atan2, exp) and the last layer stay fp32
    quantise_static(fp32, int8, calib, nodes_to_exclude=last_node(fp32, "Gemm"))
    parity = _parity(ExportLocalizer(net), fp32, calib[:8])
    ckpt = _small_checkpoint(models, f"edge-cnn-{name}", {"config": cfg, "model": net.state_dict(),
                                                          "centre": net.centre.tolist(), "scale": float(net.scale)})
    y_val = targets_of(val, cfg["labels"], gs.datum, gs.declination_deg)
    x_val = [np.ascontiguousarray(load_small(s.image).transpose(2, 0, 1)[None], dtype=np.float32) for s in val]
    out = []
    hashes = _record_training(models, f"edge-cnn-{name}", train, data)
    for precision, f in (("fp32", fp32), ("int8", int8)):
        sess = ort.InferenceSession(str(f), providers=["CPUExecutionProvider"])
        pred = np.concatenate([sess.run(None, {"image": x})[0] for x in x_val]).astype(np.float64)
        de, dn = np.abs(pred[:, 0] - y_val[:, 0]), np.abs(pred[:, 1] - y_val[:, 1])
        dh = np.abs((pred[:, 2] - y_val[:, 2] + 180) % 360 - 180)
        k_pos = calibration_factor(np.concatenate([de, dn]), np.concatenate([pred[:, 3], pred[:, 3]]))
        k_head = calibration_factor(dh, pred[:, 4])
        dist = np.hypot(de, dn)
        e = _entry(f"edge-cnn-{name}-{precision}", f, "localizer-edge-cnn", "edge", precision, command,
                   input={"name": "image", "shape": [1, 3, INPUT_HW[0], INPUT_HW[1]], "width": INPUT_HW[1],
                          "height": INPUT_HW[0], "layout": "NCHW", "channels": "RGB", "dtype": "float32",
                          "range": "0..255", "resize": "shrunk to 160x120 (INTER_AREA)", "interpolation": "area"},
                   normalisation={"formula": "(x / 255 - 0.5) / 0.25, inside the graph"},
                   outputs={"estimate": "(1, 5) east m, north m (ENU of the suite's datum), true heading deg, "
                                        "sigma m (per axis), sigma heading deg; sigmas before calibration"},
                   calibration={"position_factor": k_pos, "heading_factor": k_head, "images": len(val),
                                "target": "68.3 % of per-axis |error| within one sigma on the validation images"},
                   architecture={"parameters": int(sum(p.numel() for p in net.parameters())),
                                 "macs": count_conv_fc_macs(net, INPUT_HW)},
                   parity={"fp32_vs_torch_max_abs": parity},
                   validation={"images": len(val), "mean_m": float(dist.mean()),
                               "p95_m": float(np.percentile(dist, 95)), "heading_mean_deg": float(dh.mean())})
        e["training"].update({k: cfg[k] for k in ("data", "epochs", "batch", "lr", "weight_decay", "huber_m",
                                                    "seed", "labels", "val_fraction")})
        e["training"].update(hashes)
        e["training"].update({"best_epoch": (state.get("best") or {}).get("epoch"), "train_images": len(train),
                              "checkpoint": ckpt,
                              "duration_s": round(state.get("elapsed_s", 0)),
                              "augmentation": "photometric jitter, noise, yaw-equivalent horizontal shift"})
        out.append(_write(models, e))
        progress(f"shipped {f}: validation mean {dist.mean():.2f} m; sigma factors {k_pos:.2f}, {k_head:.2f}")
    return out


def ship_place_database(data, models, name: str, command: str, features: int = 400, progress=print) -> dict:
    from edge_tools.localization.dataset import load_geo_set
    from edge.localization.place import PlaceDatabase

    models = Path(models)
    gs = load_geo_set(data, "train")
    cam = _camera(data)
    t0 = time.time()
    db = PlaceDatabase.build([s.image for s in gs.samples],
                             np.c_[gs.array("east_m"), gs.array("north_m"), gs.array("true_heading_deg")],
                             cam, features, progress=progress)
    f = db.save(models / f"place-db-{name}.npz")
    e = _entry(f"place-db-{name}", f, "place-database", "edge", "n/a", command,
               contents={"images": len(db), "descriptors": len(db.descriptors), "features_per_image": features,
                         "poses": "surveyed poses of the training images: east m, north m, true heading deg"})
    e["training"].update({"data": str(data), "duration_s": round(time.time() - t0),
                          **_record_training(models, f"place-db-{name}", gs.samples, data)})
    progress(f"shipped {f} ({f.stat().st_size / 1e6:.1f} MB, {len(db)} images)")
    return _write(models, e)


def _camera(data) -> dict:
    meta = Path(data) / "dataset.json"
    cam = json.loads(meta.read_text()).get("camera", {}) if meta.is_file() else {}
    if "fx" not in cam:
        raise ValueError(f"{data}: dataset.json has no camera intrinsics")
    return {k: float(cam[k]) for k in ("fx", "fy", "cx", "cy")} | {"width": int(cam["width"]),
                                                                   "height": int(cam["height"])}


def ship_landmark_map(data, models, name: str, command: str) -> dict:
    models = Path(models)
    src = Path(data) / "landmarks.json"
    if not src.is_file():
        raise FileNotFoundError(f"{src}: the surveyed landmark map of the data set")
    dst = models / f"landmarks-{name}.json"
    shutil.copyfile(src, dst)
    e = _entry(f"landmarks-{name}", dst, "landmark-map", "edge", "n/a", command,
               contents={"landmarks": len(json.loads(dst.read_text())["landmarks"]),
                         "frame": "ENU metres of the map's datum; facing degrees clockwise from true north"})
    return _write(models, e)
