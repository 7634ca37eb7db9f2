"""``edge eval detector`` and ``edge bench detector`` on the shipped models, and the data set
readers on the real road-sign photos."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import skip_or_fail_unless

from edge_tools.detection.datasets import hash_split, load_detection_set

MODELS = Path(__file__).parents[1] / "models"
SIM_INT8 = MODELS / "detector-edge-sim.int8.onnx"
ROAD_INT8 = MODELS / "detector-edge-road-signs.int8.onnx"
needs_sim_model = skip_or_fail_unless(SIM_INT8.is_file(), "the edge-sim detector is not shipped yet", "MODELS")
needs_road_model = skip_or_fail_unless(ROAD_INT8.is_file(), "the road-sign detector is not shipped yet", "MODELS")


def edge_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_voc_reader_on_the_real_road_signs(road_signs):
    ds = load_detection_set(road_signs, "all")
    assert ds.kind == "voc" and len(ds) == 600
    assert ds.classes == ["speedlimit", "crosswalk", "trafficlight", "stop"]
    assert ds.boxes_per_class() == {"speedlimit": 540, "crosswalk": 142, "trafficlight": 103, "stop": 60}
    test = load_detection_set(road_signs, "test", split_file=MODELS / "road-signs-split.json")
    train = load_detection_set(road_signs, "train", split_file=MODELS / "road-signs-split.json")
    assert len(test) + len(train) == 600
    assert not {s.image.name for s in test.samples} & {s.image.name for s in train.samples}
    assert all(hash_split(s.image.name) == "test" for s in test.samples)


def test_sim_reader_uses_the_data_set_splits(tiny_sim_dataset):
    train = load_detection_set(tiny_sim_dataset, "train")
    test = load_detection_set(tiny_sim_dataset, "test")
    assert (len(train), len(test)) == (12, 4)
    assert train.classes[0] == "FamilyMart" and len(train.classes) == 9
    for s in train.samples:
        assert s.boxes.shape == (len(s.labels), 4)
        assert (s.boxes[:, 2:] > s.boxes[:, :2]).all() and ((s.labels >= 1) & (s.labels <= 9)).all()


@needs_sim_model
def test_eval_detector_json_and_plots(tiny_sim_dataset, tmp_path):
    r = edge_cli("eval", "detector", "--data", str(tiny_sim_dataset), "--model", str(SIM_INT8),
                 "--split", "all", "--json", "--plots", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    for key in ("ap50", "ap70", "map50", "map70", "images", "model"):
        assert key in res
    assert res["images"] == 16 and len(res["ap50"]) == 9
    assert 0.0 <= res["map70"] <= res["map50"] <= 1.0
    for png in ("pr-curves.png", "examples.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    table = edge_cli("eval", "detector", "--data", str(tiny_sim_dataset), "--model", str(SIM_INT8),
                     "--split", "all", "--plots", str(tmp_path))
    assert table.returncode == 0, table.stderr
    assert "paper@0.5" in table.stdout and "0.8280" in table.stdout        # the paper's column
    mean_row = [line for line in table.stdout.splitlines() if line.startswith("mean")][0]
    assert mean_row.split()[1:3] == [f"{res['map50']:.4f}", f"{res['map70']:.4f}"]   # ours


@needs_road_model
def test_road_sign_detector_on_its_held_out_photos(road_signs, tmp_path):
    """The evaluation of real photos uses the split the model was not trained on (found
    through the manifest). The issue's target (mAP 0.80) is measured by this same command and
    reported in the README; here a floor guards against a broken model or pipeline."""
    r = edge_cli("eval", "detector", "--data", str(road_signs), "--model", str(ROAD_INT8), "--json",
                 "--plots", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["split_file"].endswith("road-signs-split.json")
    assert res["images"] == len(load_detection_set(road_signs, "test", split_file=MODELS / "road-signs-split.json"))
    assert res["ap50"]["speedlimit"] > 0.9 and res["map50"] > 0.5
    # the manifest's figure within 0.01: int8 kernels and image decoding shift a few detections
    # between onnxruntime and OpenCV releases (0.6506 with onnxruntime 1.32 and OpenCV 5.1
    # against the manifest's 0.6563), so an exact match would test the installed wheels
    assert res["map50"] == pytest.approx(_manifest_metric(ROAD_INT8, "map50"), abs=0.01)


@needs_sim_model
def test_bench_reports_macs_and_all_three_times():
    r = edge_cli("bench", "detector", "--model", str(SIM_INT8), "--frames", "10", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["macs"]["conv"] > 1e8
    expected = {"int8", "fp32"} | ({"torch"} if _has_torch() else set())
    assert expected <= set(res["models"])
    assert all(v["median_ms"] > 0 for v in res["models"].values())


def _manifest_metric(model: Path, key: str) -> float:
    manifest = json.loads((model.parent / "manifest.json").read_text())
    return [m for m in manifest["models"] if m["file"] == model.name][0]["metrics"]["test"][key]


def _has_torch() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def test_eval_refuses_a_model_outside_the_manifest(tmp_path, tiny_sim_dataset):
    stray = tmp_path / "stray.onnx"
    stray.write_bytes(b"x")
    r = edge_cli("eval", "detector", "--data", str(tiny_sim_dataset), "--model", str(stray))
    assert r.returncode == 2 and "not listed" in r.stderr


def write_voc(folder: Path, dataset) -> None:
    """Pascal VOC XML files for a loaded data set (LabelImg's layout)."""
    (folder / "annotations").mkdir(parents=True)
    (folder / "images").mkdir()
    import shutil
    for s in dataset.samples:
        shutil.copy(s.image, folder / "images" / s.image.name)
        objects = "".join(
            f"<object><name>{dataset.classes[int(l) - 1]}</name><bndbox><xmin>{b[0]}</xmin><ymin>{b[1]}</ymin>"
            f"<xmax>{b[2]}</xmax><ymax>{b[3]}</ymax></bndbox></object>" for b, l in zip(s.boxes, s.labels))
        (folder / "annotations" / f"{s.image.stem}.xml").write_text(
            f"<annotation><filename>{s.image.name}</filename><size><width>320</width><height>240</height>"
            f"<depth>3</depth></size>{objects}</annotation>")


@needs_sim_model
def test_a_voc_copy_scores_as_the_original_and_is_evaluated_whole(tiny_sim_dataset, tmp_path):
    ds = load_detection_set(tiny_sim_dataset, "all")
    voc = tmp_path / "sim-as-voc"
    write_voc(voc, ds)
    ra = edge_cli("eval", "detector", "--data", str(tiny_sim_dataset), "--model", str(SIM_INT8),
                  "--split", "all", "--json", "--plots", str(tmp_path / "a"))
    assert ra.returncode == 0, ra.stderr
    a = json.loads(ra.stdout)
    r = edge_cli("eval", "detector", "--data", str(voc), "--model", str(SIM_INT8), "--json",
                 "--plots", str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    b = json.loads(r.stdout)
    assert b["split"] == "all" and b["images"] == 16 and "not trained on" in r.stderr
    assert b["ap50"] == pytest.approx(a["ap50"]) and b["map70"] == pytest.approx(a["map70"])


@needs_road_model
def test_new_road_sign_photos_are_evaluated_whole(road_signs, tmp_path):
    """Photos from elsewhere (here: a handful copied to a new folder of the same name) are all
    new to the model: no split applies; those that are the model's own training photos are
    still refused by content."""
    import shutil
    new = tmp_path / "road-signs"
    (new / "annotations").mkdir(parents=True)
    (new / "images").mkdir()
    split = json.loads((MODELS / "road-signs-split.json").read_text())
    test_names, train_names = sorted(split["test"])[:5], sorted(split["train"])[:2]
    for name in test_names + train_names:
        stem = Path(name).stem
        shutil.copy(road_signs / "images" / f"{stem}.jpg", new / "images")
        shutil.copy(road_signs / "annotations" / f"{stem}.xml", new / "annotations")
    r = edge_cli("eval", "detector", "--data", str(new), "--model", str(ROAD_INT8), "--json",
                 "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["images"] == 5 and res["split"] == "all" and res["split_file"] is None
    assert res["refused_training_images"] == 2
    assert "refused 2 of 7 images" in r.stderr
