"""Training, export and quantisation of the detector (the train extra): a real, short run
through the whole pipeline on a tiny simulated data set, and torch-vs-onnxruntime parity."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import import_or_fail, skip_or_fail

torch = import_or_fail("torch", "TRAIN", "the train extra (torch) is not installed")

from edge_tools.detection.datasets import load_detection_set  # noqa: E402
from edge.detection.manifest import sha256_file  # noqa: E402
from edge.detection.preprocess import letterbox, normalise  # noqa: E402
from edge.detection.runtime import Detector  # noqa: E402
from edge_train.detection.export import export_onnx, load_checkpoint, quantise  # noqa: E402
from edge_train.detection.model import ExportGraph, FasterRCNN, preset_config  # noqa: E402

MODELS = Path(__file__).parents[1] / "models"


def edge_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def graph_outputs_agree(model, onnx_path, images, width, height):
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    graph = ExportGraph(model.eval())
    for bgr in images:
        rgb, _ = letterbox(bgr, width, height)
        x = normalise(rgb, model.config.mean, model.config.std)
        with torch.no_grad():
            want = [t.numpy() for t in graph(torch.from_numpy(x))]
        got = sess.run(None, {"image": x})
        assert [g.shape for g in got] == [w.shape for w in want]
        np.testing.assert_allclose(got[0], want[0], atol=1e-3)      # proposals, px
        np.testing.assert_allclose(got[1], want[1], atol=1e-4)      # class probabilities
        np.testing.assert_allclose(got[2], want[2], atol=1e-3)      # deltas


@pytest.mark.timeout(600)
def test_train_resume_export_quantise_and_ship(tiny_sim_dataset, tmp_path):
    models, work = tmp_path / "models", tmp_path / "work"
    common = ["train", "detector", "--preset", "edge", "--data", str(tiny_sim_dataset), "--name", "tiny",
              "--models", str(models), "--work", str(work), "--epochs", "2", "--limit", "8"]
    first = edge_cli(*common, "--stop-after", "1")
    assert first.returncode == 0, first.stderr
    assert (work / "checkpoint.pt").is_file() and not (models / "detector-tiny.fp32.onnx").exists()
    assert "stopped after 1 epochs" in (work / "train.log").read_text()
    second = edge_cli(*common)
    assert second.returncode == 0, second.stderr
    log = (work / "train.log").read_text()
    assert "resumed from" in log and "[joint epoch 2/2]" in log and "[joint epoch 1/2]" in log.split("resumed")[0]
    for name in ("curves.png", "history.csv", "evals.json"):
        assert (work / name).stat().st_size > 0
    manifest = json.loads((models / "manifest.json").read_text())
    files = {m["file"]: m for m in manifest["models"]}
    assert set(files) == {"detector-tiny.fp32.onnx", "detector-tiny.int8.onnx"}
    test = load_detection_set(tiny_sim_dataset, "test")
    for f, e in files.items():
        assert e["sha256"] == sha256_file(models / f)
        assert e["metrics"]["test"]["images"] == len(test)
        assert set(e["metrics"]["test"]["ap50"]) == set(test.classes)
        assert e["training"]["train_images"] == 8 and e["training"]["epochs"] == 2
    assert (models / "checkpoints" / "tiny.pt").is_file()
    # the fp32 graph computes what the torch model computes
    model = load_checkpoint(models / "checkpoints" / "tiny.pt")
    images = [cv2.imread(str(s.image)) for s in test.samples[:3]]
    graph_outputs_agree(model, models / "detector-tiny.fp32.onnx", images, 320, 240)
    # the int8 graph runs in onnxruntime and keeps its quantised convolutions
    import onnx
    ops = {n.op_type for n in onnx.load(str(models / "detector-tiny.int8.onnx")).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear", "NonMaxSuppression", "GridSample"} <= ops
    det = Detector(models / "detector-tiny.int8.onnx", threads=1)
    assert det.detect(images[0]).boxes.shape[1:] == (4,)
    # a resume with other settings is refused rather than mixing two schedules
    changed = [a if a != "2" else "3" for a in common]
    third = edge_cli(*changed)
    assert third.returncode == 2 and "other settings (epochs 2 != 3)" in third.stderr


def test_paper_preset_exports_with_roi_pooling(tmp_path, tiny_sim_dataset):
    torch.manual_seed(0)
    cfg = preset_config("paper", [f"c{i}" for i in range(9)], width=96, height=72)
    model = FasterRCNN(cfg).eval()
    with torch.no_grad():                                   # spread the untrained scores apart
        model.rpn.head.cls_logits.weight.normal_(0, 0.3)
    path = export_onnx(model, tmp_path / "paper.onnx")
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (72, 96, 3), dtype=np.uint8) for _ in range(2)]
    graph_outputs_agree(model, path, images, 96, 72)
    ds = load_detection_set(tiny_sim_dataset, "train")
    int8 = quantise(path, tmp_path / "paper.int8.onnx", [s.image for s in ds.samples[:4]], cfg)
    import onnxruntime as ort
    x = normalise(letterbox(images[0], 96, 72)[0], cfg.mean, cfg.std)
    rois, probs, deltas = ort.InferenceSession(str(int8)).run(None, {"image": x})
    assert rois.shape[1] == 4 and probs.shape == (rois.shape[0], 10) and deltas.shape == (rois.shape[0], 36)


SHIPPED = [p for p in sorted(MODELS.glob("detector-*.fp32.onnx"))
           if (MODELS / "checkpoints" / (p.name.split("detector-")[1].split(".fp32")[0] + ".pt")).is_file()]


@pytest.mark.parametrize("onnx_path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_fp32_detections_equal_torch(onnx_path, tiny_sim_dataset, road_signs_or_none):
    """The parity check of the issue: same boxes within 1e-3 px, scores within 1e-4."""
    from edge_train.detection.parity import parity_report

    name = onnx_path.name.split("detector-")[1].split(".fp32")[0]
    model = load_checkpoint(MODELS / "checkpoints" / f"{name}.pt")
    det = Detector(onnx_path, threads=2)
    if "road-signs" in name:
        if road_signs_or_none is None:
            skip_or_fail("road-sign photos not available", "SHARED_DATA")
        paths = sorted((road_signs_or_none / "images").glob("*.jpg"))[:6]
    else:
        paths = [s.image for s in load_detection_set(tiny_sim_dataset, "all").samples[:6]]
    report = parity_report(model, det, paths)
    assert report["same_detections"], report
    assert report["max_box_px"] <= 1e-3 and report["max_score"] <= 1e-4, report
    if report["detections"] == 0:   # a model that detects nothing here (the shortened paper run): the raw graph, then
        graph_outputs_agree(model, onnx_path, [cv2.imread(str(p)) for p in paths], det.width, det.height)


class _Killed(Exception):
    pass


@pytest.mark.timeout(600)
def test_a_run_killed_mid_epoch_resumes_at_its_last_batch_checkpoint(tiny_sim_dataset, tmp_path):
    """A long epoch (the paper preset's take 30 minutes here) is not lost to a kill: the trainer
    checkpoints every ``checkpoint_every`` batches, and a resumed run replays the epoch's data
    order and ends with the same weights as a run never stopped."""
    from edge_train.detection.train import Trainer, TrainConfig

    def config(out):
        return TrainConfig(preset="edge", data=str(tiny_sim_dataset), out=str(out), epochs=1, batch_size=2,
                           threads=1, width=96, height=72, eval_images=0, checkpoint_every=2)

    whole = Trainer(config(tmp_path / "whole")).run()
    saves = []

    class KilledAfterFirstBatchCheckpoint(Trainer):
        def save(self):
            super().save()
            saves.append(self.iteration)
            if self.iteration == 2:
                raise _Killed

    with pytest.raises(_Killed):
        KilledAfterFirstBatchCheckpoint(config(tmp_path / "split")).run()
    state = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=False)
    assert (state["stage"], state["epoch"], state["iteration"]) == (0, 0, 2)
    resumed = Trainer(config(tmp_path / "split"))
    assert resumed.iteration == 2
    split = resumed.run()
    assert len(resumed.history) == len(Trainer(config(tmp_path / "whole")).history)
    for (k, a), (_, b) in zip(whole.state_dict().items(), split.state_dict().items()):
        torch.testing.assert_close(a, b, msg=f"{k} differs after the resume")
