"""Table 2 maths: wrapped compass errors, the paper's haversine, standard errors and the
calibration of stated sigmas."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge_tools.localization.metrics import (PAPER_TABLE2, calibration_factor, compass_error_deg, summarise, table2,
                                       table2_errors, within_sigma)

angles = st.floats(-720, 720, allow_nan=False)


@given(angles, angles)
def test_compass_error_is_the_short_way_round(a, b):
    e = float(compass_error_deg(a, b))
    assert 0.0 <= e <= 180.0
    # the same as the smallest |a - b + 360 k|
    best = min(abs(a - b + 360.0 * k) for k in range(-4, 5))
    assert e == pytest.approx(best, abs=1e-6)


def test_compass_error_examples():
    assert compass_error_deg(359.0, 1.0) == pytest.approx(2.0)
    assert compass_error_deg(10.0, 190.0) == pytest.approx(180.0)
    assert compass_error_deg(0.0, 0.0) == 0.0


def test_distance_uses_the_papers_earth_radius():
    # one thousandth of a degree of latitude on a sphere of 6378.1 km
    err = table2_errors([35.001], [139.0], [0.0], np.array([35.0]), np.array([139.0]), np.array([0.0]))
    assert err["distance_m"][0] == pytest.approx(6378.1e3 * math.radians(0.001), rel=1e-9)
    assert err["latitude_deg"][0] == pytest.approx(0.001)


def test_summary_standard_error_is_sample_sigma_over_root_n():
    v = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    s = summarise(v)
    assert s["mean"] == pytest.approx(4.0)
    assert s["min"] == 1.0 and s["max"] == 10.0
    assert s["se"] == pytest.approx(np.std(v, ddof=1) / math.sqrt(5))
    assert s["median"] == 3.0
    assert s["p95"] == pytest.approx(np.percentile(v, 95))
    assert math.isnan(summarise([])["mean"])


def test_table2_has_every_row():
    rng = np.random.default_rng(0)
    err = table2_errors(35 + rng.normal(0, 1e-4, 20), 139 + rng.normal(0, 1e-4, 20), rng.uniform(0, 360, 20),
                        np.full(20, 35.0), np.full(20, 139.0), np.zeros(20))
    t = table2(err)
    assert set(t) == {"latitude_deg", "longitude_deg", "compass_deg", "distance_m"}
    assert set(PAPER_TABLE2) == {"frcnn_ffnn", "cnn", "alexnet"}
    assert PAPER_TABLE2["frcnn_ffnn"]["distance_m"]["mean"] == pytest.approx(28.4739)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.2, 5.0), st.integers(0, 1000))
def test_calibration_factor_makes_68_percent_fall_within(true_scale, seed):
    rng = np.random.default_rng(seed)
    sigma = rng.uniform(0.5, 3.0, 4000)
    err = np.abs(rng.normal(0, sigma * true_scale))
    k = calibration_factor(err, sigma)
    assert within_sigma(err, k * sigma) == pytest.approx(0.6827, abs=0.01)
    assert k == pytest.approx(true_scale, rel=0.1)          # a Gaussian's 68 % point is one sigma


def test_area_class_groups_say_which_images_the_classes_alone_place(tmp_path):
    """A class that stands in one area only names that area; an image with only classes of
    both areas cannot be placed by its classes; a data set without landmarks.json has no
    grouping; the breakdown counts every scored image once."""
    import json
    from pathlib import Path
    from types import SimpleNamespace

    from edge_tools.localization.evaluation import (AREA_CLASS_GROUPS, area_class_groups, area_classes,
                                                    group_breakdown)
    (tmp_path / "landmarks.json").write_text(json.dumps({"classes": ["Shop", "Sign"], "landmarks": [
        {"cls": "Shop", "area": "area1"}, {"cls": "Sign", "area": "area1"}, {"cls": "Sign", "area": "area2"}]}))
    samples = [SimpleNamespace(labels=np.array(lab, int)) for lab in ([1], [2, 2], [], [2, 1])]
    gs = SimpleNamespace(root=tmp_path, classes=["Shop", "Sign"], samples=samples)
    assert area_classes(tmp_path) == {"Shop": ["area1"], "Sign": ["area1", "area2"]}
    groups = area_class_groups(gs, area_classes(tmp_path))
    assert groups == [AREA_CLASS_GROUPS[0], AREA_CLASS_GROUPS[1], AREA_CLASS_GROUPS[2], AREA_CLASS_GROUPS[0]]
    assert area_classes(Path(tmp_path / "none")) is None
    errors = {"m": {"index": np.array([0, 1, 3]), "distance_m": np.array([10.0, 200.0, 30.0]),
                    "compass_deg": np.array([1.0, 2.0, 3.0])}}
    out = group_breakdown(errors, groups, AREA_CLASS_GROUPS)["m"]
    assert list(out) == [AREA_CLASS_GROUPS[0], AREA_CLASS_GROUPS[1]]        # image 2 gave no estimate
    assert out[AREA_CLASS_GROUPS[0]] == {"images": 2, "distance_mean_m": 20.0, "compass_mean_deg": 2.0}
