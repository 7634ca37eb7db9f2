"""The shipped localizers end to end: real ONNX Runtime sessions, the real place database and
landmark map, on views of the simulated street they were built for (the tiny preset of world
seed 0, rendered here: the same 16 views as images 0-15 of the paper data set, some of them
survey images, so each is left out of the place database while it is queried), through the
single call and through ``edge eval localization``."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_cli.main import main
from edge_tools.localization.dataset import load_geo_set
from edge.localization.suite import ALL_METHODS, LocalizationSuite, find_suite

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """16 views of world 0 (the shipped models' street), about 3 s to render."""
    from sim.dataset import generate_dataset
    out = tmp_path_factory.mktemp("street0")
    generate_dataset(out, seed=0, preset="tiny", workers=1, progress=None)
    return out


@pytest.fixture(scope="module")
def suite():
    return LocalizationSuite(find_suite(MODELS), precision="int8", threads=2)


def test_one_call_returns_every_method_with_its_uncertainty(street, suite):
    gs = load_geo_set(street, "all")
    s = gs.samples[0]
    res = suite.localize(cv2.imread(str(s.image)), compass_deg=s.compass_deg, exclude_survey_image=s.image.name)
    assert {"frcnn_ffnn", "cnn", "edge_cnn", "edge", "edge_compass"} <= set(res.estimates)
    assert set(res.estimates) <= set(ALL_METHODS)
    # AlexNet's model is too big to ship: present where it was built here, else named as missing
    assert ("alexnet" in res.estimates) == (MODELS / "alexnet-sim.int8.onnx").is_file() != ("alexnet" in suite.missing)
    for name, e in res.estimates.items():
        assert e.method == name
        assert 0.0 <= e.compass_deg < 360.0 and 0.0 <= e.heading_deg < 360.0
        assert math.isfinite(e.latitude) and math.isfinite(e.longitude)
        # magnetic = true - declination, both frames agree
        assert (e.heading_deg - e.compass_deg - suite.declination_deg + 180) % 360 - 180 == pytest.approx(0, abs=1e-6)
    for name in ("edge_cnn", "edge", "edge_compass"):
        assert res.estimates[name].sigma_m > 0 and res.estimates[name].sigma_heading_deg > 0
    for name in ("frcnn_ffnn", "cnn", "alexnet"):
        if name in res.estimates:
            assert res.estimates[name].sigma_m is None    # the paper's methods state none


def test_edge_localizes_views_of_its_street(street, suite):
    """Leave-one-out against the survey images: the fused edge estimate is within a few metres
    for most views, and the compass variant's heading within a few degrees."""
    gs = load_geo_set(street, "all")
    dist, head = [], []
    for s in gs.samples:
        res = suite.localize(cv2.imread(str(s.image)), compass_deg=s.compass_deg,
                             exclude_survey_image=s.image.name)
        e, c = res.estimates["edge"], res.estimates["edge_compass"]
        dist.append(math.hypot(e.east_m - s.east_m, e.north_m - s.north_m))
        head.append(abs((c.heading_deg - s.true_heading_deg + 180) % 360 - 180))
    assert np.median(dist) < 3.0
    assert np.median(head) < 3.0


def test_a_tampered_member_is_refused(tmp_path):
    import shutil

    from edge.detection.manifest import ModelIntegrityError
    for name in ("manifest.json", "localization-sim.json", "landmarks-sim.json", "detector-edge-sim.int8.onnx"):
        shutil.copy(MODELS / name, tmp_path / name)
    LocalizationSuite(find_suite(tmp_path), methods=("geometric",))      # loads as shipped
    (tmp_path / "landmarks-sim.json").write_text((tmp_path / "landmarks-sim.json").read_text() + " ")
    with pytest.raises(ModelIntegrityError):
        LocalizationSuite(find_suite(tmp_path), methods=("geometric",))


def test_eval_localization_prints_table2_and_writes_plots(street, tmp_path, capsys):
    plots = tmp_path / "plots"
    rc = main(["eval", "localization", "--data", str(street), "--models", str(MODELS), "--split", "all",
               "--methods", "frcnn_ffnn,cnn,edge_cnn,place,edge", "--plots", str(plots), "--json"])
    assert rc == 0
    out = capsys.readouterr()
    res = json.loads(out.out)
    # the views that are training images of a shipped model (byte for byte, by its sidecar) are refused
    from edge_tools.leakage import image_sha256, load_training_hashes
    trained = set().union(*(load_training_hashes(f) for f in (MODELS / "train-images").glob("*.sha256")))
    leaked = sum(image_sha256(p) in trained for p in sorted((street / "images").glob("*.jpg")))
    assert leaked > 0                                      # the tiny set's views are images 0-15 of the paper set
    assert res["refused_training_images"] == leaked and f"refused {leaked} of 16 images" in out.err
    assert res["images"] == 16 - leaked and res["reference"] == "truth"
    assert set(res["methods"]) == {"frcnn_ffnn", "cnn", "edge_cnn", "place", "edge"}
    for m, areas in res["by_area"]["methods"].items():
        assert sum(a["images"] for a in areas.values()) == res["methods"][m]["images"]
        assert all(0 <= a["nearer_another_area"] <= 1 for a in areas.values())
    by_classes = res["by_area_classes_in_view"]                 # the simulator writes landmarks.json
    assert by_classes["classes"] and all(set(a) <= {"area1", "area2"} and a for a in by_classes["classes"].values())
    for m, groups in by_classes["methods"].items():
        assert sum(g["images"] for g in groups.values()) == res["methods"][m]["images"]
    for m in res["methods"].values():
        if not m["images"]:
            continue
        for key in ("distance_m", "compass_deg", "latitude_deg", "longitude_deg"):
            assert set(m[key]) >= {"mean", "min", "max", "se", "median", "p95"}
            assert m[key]["min"] <= m[key]["median"] <= m[key]["max"]
        assert 0 <= m["compass_deg"]["max"] <= 180
    assert "uncertainty" in res["methods"]["edge"]
    assert res["paper"]["cnn"]["distance_m"]["mean"] == pytest.approx(70.5796)
    for png in ("cdf.png", "error-map.png"):
        assert (plots / png).stat().st_size > 10_000


def test_a_member_can_be_replaced_for_an_ablation_row(street, tmp_path, capsys):
    """``--member cnn=FILE`` scores another model in the CNN's place (the paper's procedure as
    written beside the documented deviation); a member the suite does not have is refused."""
    rc = main(["eval", "localization", "--data", str(street), "--models", str(MODELS), "--methods", "cnn",
               "--member", "cnn=cnn-as-written-sim.{precision}.onnx", "--plots", str(tmp_path), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["members"]["cnn"] == "cnn-as-written-sim.{precision}.onnx"
    assert res["methods"]["cnn"]["distance_m"]["mean"] > 10_000       # the as-written CNN: hundreds of km off
    assert main(["eval", "localization", "--data", str(street), "--models", str(MODELS),
                 "--member", "posenet=x.onnx", "--plots", str(tmp_path)]) == 2
    assert "no member posenet" in capsys.readouterr().err


def test_a_model_not_in_the_folder_is_left_out_by_default_and_refused_by_name(tmp_path):
    for f in MODELS.iterdir():
        if f.is_file() and not f.name.startswith("alexnet-"):
            (tmp_path / f.name).symlink_to(f)
    suite = LocalizationSuite(find_suite(tmp_path), methods=None)
    assert "alexnet" not in suite.methods and suite.alexnet is None
    assert suite.missing == {"alexnet": tmp_path / "alexnet-sim.int8.onnx"}
    with pytest.raises(FileNotFoundError, match="alexnet-sim.int8.onnx"):
        LocalizationSuite(find_suite(tmp_path), methods=("alexnet",))


def test_unknown_methods_are_refused():
    with pytest.raises(ValueError, match="unknown methods"):
        LocalizationSuite(find_suite(MODELS), methods=("posenet",))
