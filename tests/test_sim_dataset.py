"""The simulated data set: layout, determinism, labels inside images, geotags."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from sim.dataset import generate_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    sa = generate_dataset(a, seed=7, preset="tiny", workers=2, progress=None)
    # The same seed in another process, with another hash seed and one worker.
    code = f"from sim.dataset import generate_dataset; generate_dataset({str(b)!r}, seed=7, preset='tiny', " \
           "workers=1, progress=None)"
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONHASHSEED": "123"},
                   timeout=300)
    return a, b, sa, json.loads((b / "dataset.json").read_text())


def test_layout_and_counts(tiny):
    a, _, summary, _ = tiny
    coco = json.loads((a / "annotations.json").read_text())
    assert summary["images"] == len(coco["images"]) == 16 and summary["train"] == 12 and summary["test"] == 4
    assert [c["name"] for c in coco["categories"]] == summary["classes"]
    train = (a / "splits" / "train.txt").read_text().split()
    test = (a / "splits" / "test.txt").read_text().split()
    assert not set(train) & set(test) and len(train) + len(test) == 16
    for im in coco["images"]:
        with Image.open(a / im["file_name"]) as img:
            assert img.size == (320, 240) and img.format == "JPEG"
    for ann in coco["annotations"]:
        x, y, w, h = ann["bbox"]
        assert x >= 0 and y >= 0 and x + w <= 320 + 1e-6 and y + h <= 240 + 1e-6 and w >= 6 and h >= 6
    assert (a / "landmarks.json").exists() and summary["areas"] == {"area1": 8, "area2": 8}


def test_same_seed_same_data_whatever_the_workers(tiny):
    a, b, _, _ = tiny
    for name in ("annotations.json", "geotags.csv", "splits/train.txt", "dataset.json", "landmarks.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for img in sorted((a / "images").glob("*.jpg")):
        assert img.read_bytes() == (b / "images" / img.name).read_bytes()


def test_geotags_are_sensor_readings_beside_the_truth(tiny):
    a, *_ = tiny
    rows = list(csv.DictReader(open(a / "geotags.csv")))
    assert len(rows) == 16
    for r in rows:
        assert 35.70 < float(r["latitude"]) < 35.72 and 139.51 < float(r["longitude"]) < 139.53
        assert 0 <= float(r["compass"]) < 360 and 0 <= float(r["heading_true_deg"]) < 360
        gap = (float(r["heading_mag_deg"]) - float(r["heading_true_deg"])) % 360
        assert gap == pytest.approx(7.6, abs=0.02)  # magnetic = true + 7.6 at Koganei
    from edge.geodesy import haversine_m

    for r in rows:  # the geotag is the truth moved by the recorded GPS error
        moved = haversine_m(float(r["latitude"]), float(r["longitude"]), float(r["true_latitude"]),
                            float(r["true_longitude"]), radius_m=6371008.8)
        assert moved == pytest.approx(float(r["gps_error_m"]), abs=0.05)
    assert 1.0 < np.mean([float(r["gps_error_m"]) for r in rows]) < 10.0
    assert math.isfinite(np.mean([float(r["compass_error_deg"]) for r in rows]))
