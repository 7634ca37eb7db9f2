"""Place recognition: the relative yaw from the essential matrix (synthetic geometry, exact
answer known) and a real database of simulated images queried with its own and new views."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.localization.place import PlaceDatabase, PlaceRecognizer, relative_yaw_deg

K = np.array([[228.5, 0, 160.0], [0, 228.5, 120.0], [0, 0, 1]])


def _project(points_world, cam_xz, yaw_deg):
    """Camera at (x, z) on the ground plane, yawed right by yaw_deg; world x right, y down,
    z forward (the database camera's frame)."""
    t = math.radians(yaw_deg)
    # world -> camera: rotate by -yaw about the down axis
    r = np.array([[math.cos(t), 0, -math.sin(t)], [0, 1, 0], [math.sin(t), 0, math.cos(t)]])
    p = (points_world - np.array([cam_xz[0], 0.0, cam_xz[1]])) @ r.T
    uv = p @ K.T
    return uv[:, :2] / uv[:, 2:], p[:, 2]


@settings(max_examples=25, deadline=None)
@given(st.floats(-25, 25), st.integers(0, 10_000))
def test_relative_yaw_is_exact_for_a_turn_in_place(yaw, seed):
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-12, 12, 200), rng.uniform(-3, 1.5, 200), rng.uniform(6, 30, 200)]
    a, za = _project(pts, (0.0, 0.0), 0.0)
    b, zb = _project(pts, (0.0, 0.0), yaw)
    ok = (za > 1) & (zb > 1) & (a[:, 0] >= 0) & (a[:, 0] < 320) & (b[:, 0] >= 0) & (b[:, 0] < 320)
    if ok.sum() < 20:
        return
    got, inliers = relative_yaw_deg(a[ok], b[ok], K)
    assert inliers >= 0.9 * ok.sum()
    assert got == pytest.approx(yaw, abs=0.2)      # positive: the query turned clockwise (right)


@settings(max_examples=25, deadline=None)
@given(st.floats(-25, 25), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.integers(0, 10_000))
def test_relative_yaw_with_a_small_step_is_close(yaw, dx, dz, seed):
    """Half a metre of translation against a scene 10 to 40 m deep moves it by little."""
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-15, 15, 300), rng.uniform(-3, 1.5, 300), rng.uniform(10, 40, 300)]
    a, za = _project(pts, (0.0, 0.0), 0.0)
    b, zb = _project(pts, (dx, dz), yaw)
    ok = (za > 1) & (zb > 1) & (a[:, 0] >= 0) & (a[:, 0] < 320) & (b[:, 0] >= 0) & (b[:, 0] < 320)
    if ok.sum() < 20:
        return
    got, inliers = relative_yaw_deg(a[ok], b[ok] + rng.normal(0, 0.3, b[ok].shape), K)
    assert got is not None and inliers >= 15
    assert got == pytest.approx(yaw, abs=2.0)


def test_too_few_points_give_nothing():
    assert relative_yaw_deg(np.zeros((5, 2)), np.zeros((5, 2)), K) == (None, 0)


@pytest.fixture(scope="module")
def database(tiny_sim_dataset, tmp_path_factory):
    from edge_tools.localization.dataset import load_geo_set
    gs = load_geo_set(tiny_sim_dataset, "all")
    cam = {"fx": 228.5, "fy": 228.5, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240}
    db = PlaceDatabase.build([s.image for s in gs.samples],
                             np.c_[gs.array("east_m"), gs.array("north_m"), gs.array("true_heading_deg")], cam)
    path = db.save(tmp_path_factory.mktemp("place") / "db.npz")
    return gs, PlaceDatabase.load(path)


def test_saved_database_round_trips(database):
    gs, db = database
    assert len(db) == len(gs)
    assert len(db.descriptors) == len(db.owner) == len(db.points)
    pts, desc = db.image(0)
    assert len(pts) == len(desc) > 50


def test_a_survey_image_is_found_at_its_own_pose(database):
    gs, db = database
    rec = PlaceRecognizer(db, use=1)
    hits = 0
    for i, s in enumerate(gs.samples):
        fix = rec.query(cv2.imread(str(s.image)))
        if fix is None:
            continue
        if fix.matches[0].index == i:
            hits += 1
            assert math.hypot(fix.east_m - s.east_m, fix.north_m - s.north_m) < 1e-6
            assert abs((fix.heading_deg - s.true_heading_deg + 180) % 360 - 180) < 1.0
    assert hits >= 0.8 * len(gs)


def test_a_turned_view_reports_the_turn(database):
    """The survey image shifted sideways stands for a camera turned in place: the heading
    follows the shift's angle."""
    gs, db = database
    rec = PlaceRecognizer(db, use=1)
    checked = 0
    for s in gs.samples:
        img = cv2.imread(str(s.image))
        dx = 24
        m = np.float32([[1, 0, dx], [0, 1, 0]])
        shifted = cv2.warpAffine(img, m, (320, 240), borderMode=cv2.BORDER_REPLICATE)
        fix = rec.query(shifted)
        if fix is None or fix.matches[0].yaw_deg is None:
            continue
        checked += 1
        # content moved right: the camera turned left by about atan(dx / fx)
        assert fix.matches[0].yaw_deg == pytest.approx(-math.degrees(math.atan(dx / 228.5)), abs=2.5)
    assert checked >= len(gs) // 2
