"""Issue 15 item 6, no leaking evaluation: an explicit split file wins over a data set's own
splits, and an evaluation refuses every image whose content is in the model's training split."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import skip_or_fail_unless

from edge_tools.detection.datasets import load_detection_set
from edge_tools.importers.dataset import import_dataset

MODELS = Path(__file__).parents[1] / "models"
SIM_INT8 = MODELS / "detector-edge-sim.int8.onnx"
needs_sim_model = skip_or_fail_unless(SIM_INT8.is_file(), "the edge-sim detector is not shipped yet", "MODELS")


def write_voc_set(folder: Path, n: int, cls: str = "FamilyMart", size=(96, 72)) -> list[str]:
    """``n`` real little JPEG photos of noise with one box each, in Pascal VOC layout; their names."""
    (folder / "images").mkdir(parents=True)
    (folder / "annotations").mkdir()
    w, h = size
    names = []
    for i in range(n):
        name = f"img{i:02d}.jpg"
        img = np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)
        cv2.rectangle(img, (10, 10), (50, 40), (0, 0, 255), -1)
        assert cv2.imwrite(str(folder / "images" / name), img)
        (folder / "annotations" / f"img{i:02d}.xml").write_text(
            f"<annotation><filename>{name}</filename><size><width>{w}</width><height>{h}</height>"
            f"<depth>3</depth></size><object><name>{cls}</name><bndbox><xmin>10</xmin><ymin>10</ymin>"
            f"<xmax>50</xmax><ymax>40</ymax></bndbox></object></annotation>")
        names.append(name)
    return names


def edge_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_an_explicit_split_file_wins_over_an_imported_copys_own_splits(tmp_path):
    """The bug: ``edge import dataset`` gives its copy a random splits/, and the copy (COCO
    layout) was read with that split even when a split file was given."""
    names = write_voc_set(tmp_path / "voc", 20)
    import_dataset(tmp_path / "voc" / "images", tmp_path / "voc" / "annotations", tmp_path / "copy", seed=1)
    assert (tmp_path / "copy" / "splits" / "test.txt").is_file()
    split = {"train": names[:15], "test": names[15:]}
    split_file = tmp_path / "split.json"
    split_file.write_text(json.dumps(split))
    own_test = {Path(n).name for n in (tmp_path / "copy" / "splits" / "test.txt").read_text().split()}
    assert own_test != set(split["test"])                     # the copy's own split differs
    for part in ("train", "test"):
        for root in (tmp_path / "copy", tmp_path / "voc"):    # imported copy (COCO) and the VOC folder
            ds = load_detection_set(root, part, split_file=split_file)
            assert [s.image.name for s in ds.samples] == split[part], (root.name, part)
    assert {s.image.name for s in load_detection_set(tmp_path / "copy", "test").samples} == own_test


def test_a_training_image_under_another_name_is_refused_and_counted(tmp_path):
    from edge_tools.leakage import (drop_leaked, image_sha256, load_training_hashes, training_hashes_for,
                                    write_training_hashes)

    names = write_voc_set(tmp_path / "train", 4)
    train = [tmp_path / "train" / "images" / n for n in names]
    sidecar = write_training_hashes(train + train[:1], tmp_path / "models" / "train-images" / "m.sha256", "train")
    lines = sidecar.read_text().splitlines()
    assert lines[0] == "# sha256 of the file bytes of 5 training images of train (4 distinct)"
    assert lines[1:] == sorted(image_sha256(p) for p in train) and all(len(h) == 64 for h in lines[1:])
    hashes = load_training_hashes(sidecar)
    evaluated = [tmp_path / "photo-a.jpg", tmp_path / "photo-b.jpg"]
    shutil.copy(train[2], evaluated[0])                            # a training photo, renamed
    img = cv2.imread(str(train[2]))
    img[0, 0] = 255 - img[0, 0]                                    # one pixel changed: another image
    cv2.imwrite(str(evaluated[1]), img)
    ds = load_detection_set(tmp_path / "train", "all")
    kept, refused = drop_leaked(ds.samples + evaluated, hashes)    # Samples and paths alike
    assert refused == names + ["photo-a.jpg"] and kept == [evaluated[1]]
    # the manifest entry names the sidecar relative to the model's folder
    model = tmp_path / "models" / "m.onnx"
    assert training_hashes_for(model, {"training": {"train_images_sha256": "train-images/m.sha256"}}) == hashes
    assert training_hashes_for(model, {"training": {}}) is None
    with pytest.raises(FileNotFoundError, match="leakage cannot be checked"):
        training_hashes_for(model, {"training": {"train_images_sha256": "train-images/gone.sha256"}})
    with pytest.raises(ValueError, match="outside"):
        training_hashes_for(model, {"training": {"train_images_sha256": "../train/images/img00.jpg"}})
    sidecar.write_text(sidecar.read_text() + "not-a-hash\n")
    with pytest.raises(ValueError, match=r"m\.sha256:6: not a SHA-256"):
        load_training_hashes(sidecar)


def shipped_model_with_sidecar(tmp_path: Path, trained_on: list[Path] | None) -> Path:
    """The shipped edge-sim int8 detector in a models folder of its own, whose manifest entry
    names a sidecar of ``trained_on`` (None: names none)."""
    from edge_tools.leakage import record_training_images

    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(SIM_INT8, models / SIM_INT8.name)
    entry = [m for m in json.loads((MODELS / "manifest.json").read_text())["models"] if m["file"] == SIM_INT8.name][0]
    entry["training"] = {k: v for k, v in entry["training"].items() if k != "train_images_sha256"}
    if trained_on is not None:
        entry["training"]["train_images_sha256"] = record_training_images(models, "detector-edge-sim", trained_on, "t")
    (models / "manifest.json").write_text(json.dumps({"models": [entry]}))
    return models / SIM_INT8.name


@pytest.mark.slow              # runs a shipped detector over its images
@needs_sim_model
def test_eval_detector_refuses_training_images_and_says_how_many(tmp_path):
    names = write_voc_set(tmp_path / "photos", 6)
    (tmp_path / "trained").mkdir()
    trained = []
    for n in names[:2]:                                            # the model "trained" on two of them,
        trained.append(tmp_path / "trained" / f"train-{n}")        # under other names elsewhere
        shutil.copy(tmp_path / "photos" / "images" / n, trained[-1])
    model = shipped_model_with_sidecar(tmp_path, trained)
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model", str(model), "--json",
                 "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["refused_training_images"] == 2 and res["images"] == 4 and res["split"] == "all"
    assert "refused 2 of 6 images found in the model's training split (by content hash)" in r.stderr
    # an explicit split file still wins, and the rule applies to what it lists
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"train": names[3:], "test": names[:3]}))
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model", str(model), "--json",
                 "--split-file", str(split), "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert (res["split"], res["images"], res["refused_training_images"]) == ("test", 1, 2)
    # nothing left: one line, exit 2
    split.write_text(json.dumps({"train": names[2:], "test": names[:2]}))
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model", str(model),
                 "--split-file", str(split), "--plots", str(tmp_path / "plots"))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines()[-1] == (
        f"edge: error: all 2 images are in the training split of {model.name} (by content hash): "
        "nothing left to evaluate")
    assert "Traceback" not in r.stderr


@pytest.mark.slow              # runs a shipped detector over its images
@needs_sim_model
def test_a_model_without_training_hashes_is_evaluated_with_a_warning(tmp_path):
    write_voc_set(tmp_path / "photos", 3)
    model = shipped_model_with_sidecar(tmp_path, None)
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model", str(model), "--json",
                 "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["images"] == 3 and res["refused_training_images"] is None
    warning = [line for line in r.stderr.splitlines() if "leakage cannot be checked" in line]
    assert warning == [f"warning: {model.name} names no training-image hashes (training.train_images_sha256 "
                       "in its manifest): leakage cannot be checked"]


ROAD_INT8 = MODELS / "detector-edge-road-signs.int8.onnx"
ROAD_HASHES = MODELS / "train-images" / "detector-edge-road-signs.sha256"
needs_road_hashes = skip_or_fail_unless(ROAD_HASHES.is_file() and ROAD_INT8.is_file(),
                                        "the road-sign detector or its training hashes are not shipped yet "
                                        "(scripts/record_training_hashes.py)", "MODELS")


@needs_road_hashes
def test_the_issue_case_an_imported_copy_of_the_road_signs(road_signs, tmp_path):
    """The issue's numbers: an imported copy's own split held 129 training photos among its 156
    "test" photos; the model's split file now wins (116 test photos, none refused), and the
    copy's own split is caught by content (129 refused)."""
    from edge_tools.leakage import drop_leaked, load_training_hashes

    copy = tmp_path / "road-signs-copy"
    import_dataset(road_signs / "images", road_signs / "annotations", copy)
    hashes = load_training_hashes(ROAD_HASHES)
    split_file = MODELS / "road-signs-split.json"
    test = load_detection_set(copy, "test", split_file=split_file)
    assert [s.image.name for s in test.samples] == json.loads(split_file.read_text())["test"]
    assert drop_leaked(test.samples, hashes)[1] == []
    own = load_detection_set(copy, "test")
    kept, refused = drop_leaked(own.samples, hashes)
    assert (len(own), len(refused), len(kept)) == (156, 129, 27)


@pytest.mark.slow              # runs a shipped detector over its images
@needs_road_hashes
def test_eval_road_sign_detector_refuses_renamed_training_photos(road_signs, tmp_path):
    split = json.loads((MODELS / "road-signs-split.json").read_text())
    new = tmp_path / "new-photos"
    (new / "annotations").mkdir(parents=True)
    (new / "images").mkdir()
    for i, name in enumerate(split["train"][:3] + split["test"][:2]):
        stem = Path(name).stem
        shutil.copy(road_signs / "images" / name, new / "images" / f"new{i}.jpg")
        xml = (road_signs / "annotations" / f"{stem}.xml").read_text()
        (new / "annotations" / f"new{i}.xml").write_text(xml.replace(f"<filename>{name}<", f"<filename>new{i}.jpg<"))
    r = edge_cli("eval", "detector", "--data", str(new), "--model", str(ROAD_INT8), "--json",
                 "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert (res["images"], res["refused_training_images"]) == (2, 3)
    assert "refused 3 of 5 images found in the model's training split (by content hash)" in r.stderr


def _has_torch() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
@skip_or_fail_unless(_has_torch(), "the train extra (torch) is not installed", "TRAIN")
@pytest.mark.timeout(300)
def test_train_detector_ships_the_hashes_of_what_it_trained_on(tmp_path):
    """``edge train detector`` (a 1-epoch 64x48 model on 4 photos, about 15 s) writes the sidecar
    of exactly the images it trained on (--limit respected) and names it in both entries."""
    from edge_tools.leakage import image_sha256, load_training_hashes

    write_voc_set(tmp_path / "photos", 10)
    models = tmp_path / "models"
    r = edge_cli("train", "detector", "--data", str(tmp_path / "photos"), "--name", "t", "--models", str(models),
                 "--work", str(tmp_path / "work"), "--width", "64", "--height", "48", "--epochs", "1",
                 "--limit", "4", timeout=280)
    assert r.returncode == 0, r.stderr
    entries = json.loads((models / "manifest.json").read_text())["models"]
    assert [e["training"]["train_images_sha256"] for e in entries] == ["train-images/detector-t.sha256"] * 2
    train = load_detection_set(tmp_path / "photos", "train").samples
    assert load_training_hashes(models / "train-images" / "detector-t.sha256") == \
        {image_sha256(s.image) for s in train[:4]}
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model",
                 str(models / "detector-t.int8.onnx"), "--split", "all", "--json", "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    everything = load_detection_set(tmp_path / "photos", "all").samples
    assert (res["images"], res["refused_training_images"]) == (len(everything) - 4, 4)
    # --split train is the training fit, asked for by name: nothing refused
    r = edge_cli("eval", "detector", "--data", str(tmp_path / "photos"), "--model",
                 str(models / "detector-t.int8.onnx"), "--split", "train", "--json", "--plots", str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert (res["images"], res["refused_training_images"]) == (len(train), None)
