"""``edge import merge``: simulated data sets of two worlds (seeds 0 and 1, the tiny preset) merged
into one detection data set, checked against the sources as load_detection_set reads them."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from cli_runner import run_cli
from edge_tools.detection.datasets import load_detection_set
from edge_tools.localization.dataset import load_geo_set


@pytest.fixture(scope="module")
def worlds(tmp_path_factory) -> list[Path]:
    """Two tiny simulated worlds, sim-s0 and sim-s1 (16 images each, about 3 s each)."""
    from sim.dataset import generate_dataset

    base = tmp_path_factory.mktemp("worlds")
    out = []
    for seed in (0, 1):
        generate_dataset(base / f"sim-s{seed}", seed=seed, preset="tiny", workers=1, progress=None)
        out.append(base / f"sim-s{seed}")
    return out


@pytest.fixture(scope="module")
def merged(worlds, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("merged") / "sim-worlds-01"
    rc, stdout = run_cli(["import", "merge", *worlds, "--out", out, "--json"])
    assert rc == 0
    return out, json.loads(stdout)


def _error(capsys, argv) -> str:
    """Runs the CLI expecting a refusal: exit 2 and one line on stderr."""
    capsys.readouterr()
    rc, _ = run_cli(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 2 and err[0].startswith("edge import merge:"), err   # the header, then the error
    assert err[1].startswith("edge: error: ")
    return err[1]


def test_counts_are_the_sums_and_files_exist(worlds, merged):
    out, summary = merged
    coco = json.loads((out / "annotations.json").read_text())
    src = [json.loads((w / "annotations.json").read_text()) for w in worlds]
    assert len(coco["images"]) == summary["images"] == sum(len(c["images"]) for c in src) == 32
    assert len(coco["annotations"]) == summary["boxes"] == sum(len(c["annotations"]) for c in src) > 0
    assert [im["id"] for im in coco["images"]] == list(range(1, 33))
    assert [a["id"] for a in coco["annotations"]] == list(range(1, len(coco["annotations"]) + 1))
    assert coco["categories"] == src[0]["categories"]
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(
        f"{w.name}-{Path(im['file_name']).name}" for w, c in zip(worlds, src) for im in c["images"])
    for split in ("train", "test"):
        names = (out / "splits" / f"{split}.txt").read_text().split()
        assert names and all((out / n).is_file() for n in names)
        assert summary[split] == len(names) == sum(len((w / "splits" / f"{split}.txt").read_text().split())
                                                   for w in worlds)
    assert not (out / "geotags.csv").exists() and not (out / "landmarks.json").exists()
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["source"] == "merged" and meta["images"] == 32
    assert [s["dataset"]["seed"] for s in meta["sources"]] == [0, 1]
    assert [s["folder"] for s in meta["sources"]] == ["sim-s0", "sim-s1"]
    # same file system: hard links, the source's bytes
    first = out / "images" / "sim-s0-000000.jpg"
    assert summary["linked"] == 32 and summary["copied"] == 0
    assert os.path.samefile(first, worlds[0] / "images" / "000000.jpg")


@pytest.mark.parametrize("split", ["train", "test"])
def test_splits_are_the_union_with_the_same_boxes(worlds, merged, split):
    out, _ = merged
    got = load_detection_set(out, split)
    expected = [(f"{w.name}-{s.image.name}", s) for w in worlds for s in load_detection_set(w, split).samples]
    assert [s.image.name for s in got.samples] == [name for name, _ in expected]
    assert got.classes == load_detection_set(worlds[0], split).classes
    for s, (_, e) in zip(got.samples, expected):
        np.testing.assert_array_equal(s.boxes, e.boxes)
        np.testing.assert_array_equal(s.labels, e.labels)
        assert s.image.read_bytes() == e.image.read_bytes()


def test_localizers_refuse_a_merged_set(merged):
    out, _ = merged
    with pytest.raises(ValueError) as exc:
        load_geo_set(out, "train")
    msg = str(exc.value)
    assert "\n" not in msg and "geotags.csv" in msg and "sim-s0, sim-s1" in msg


def test_mismatched_categories_refused(worlds, tmp_path, capsys):
    other = tmp_path / "sim-s1-renamed"
    shutil.copytree(worlds[1], other)
    coco = json.loads((other / "annotations.json").read_text())
    coco["categories"][2]["name"] = "lamp-post"
    (other / "annotations.json").write_text(json.dumps(coco))
    original = json.loads((worlds[0] / "annotations.json").read_text())["categories"][2]["name"]
    err = _error(capsys, ["import", "merge", worlds[0], other, "--out", tmp_path / "out"])
    assert "categories differ" in err and "category 3 is 'lamp-post'" in err and repr(original) in err
    assert not (tmp_path / "out").exists()


def test_same_folder_names_refused(worlds, tmp_path, capsys):
    twin = tmp_path / "elsewhere" / worlds[0].name
    shutil.copytree(worlds[0], twin)
    err = _error(capsys, ["import", "merge", worlds[0], twin, "--out", tmp_path / "out"])
    assert "two sources are named 'sim-s0'" in err


def test_existing_out_refused_without_force(worlds, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "geotags.csv").write_text("file,latitude,longitude,compass\n")
    (out / "keep.txt").write_text("not the merge's\n")
    err = _error(capsys, ["import", "merge", *worlds, "--out", out])
    assert "exists and is not empty" in err and "--force" in err
    rc, stdout = run_cli(["import", "merge", *worlds, "--out", out, "--force"])
    assert rc == 0 and "32 images" in stdout and "from 2 data sets" in stdout
    assert not (out / "geotags.csv").exists() and (out / "keep.txt").is_file()
    assert len(load_detection_set(out, "all")) == 32


def test_voc_source_refused(worlds, tmp_path, capsys):
    voc = tmp_path / "signs"
    (voc / "annotations").mkdir(parents=True)
    err = _error(capsys, ["import", "merge", worlds[0], voc, "--out", tmp_path / "out"])
    assert "Pascal VOC" in err and str(voc) in err
