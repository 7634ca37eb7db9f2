"""The simulated world, its renderer and its sensor models."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from edge.geodesy import haversine_m
from sim.camera import CameraPose, Intrinsics, project
from sim.compass_model import CompassSimulator, magnetic_from_true, to_hmc_counts
from sim.gps_model import OPEN_SKY_BIAS_M, GpsSimulator, open_sky_error, schedule
from sim.landmark_art import CLASSES
from sim.render import Conditions, Renderer
from sim.world import AREAS, build_world, person_quad

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def world():
    return build_world(0)


@pytest.fixture(scope="module")
def renderer(world):
    return Renderer(world)


def test_two_areas_as_in_the_paper():
    a1, a2 = AREAS
    assert (a1.length_m, a1.width_m, a2.length_m, a2.width_m) == (70, 30, 75, 30)
    assert math.dist(a1.center_en, a2.center_en) == pytest.approx(250, abs=1)


def test_every_class_is_present_and_the_areas_differ(world):
    classes = {lm.cls for lm in world.landmarks}
    assert classes == set(CLASSES)
    per_area = {a.name: {lm.cls for lm in world.landmarks if lm.area == a.name} for a in world.areas}
    assert per_area["area1"] != per_area["area2"]
    assert "FamilyMart" in per_area["area1"] - per_area["area2"] and "Lawson" in per_area["area2"] - per_area["area1"]
    counts = {c: sum(lm.cls == c for lm in world.landmarks) for c in CLASSES}
    assert max(counts.values()) >= 3  # some classes have several instances
    for lm in world.landmarks:
        u, v = world.area(lm.area).to_local(lm.east_m, lm.north_m)
        assert abs(u) <= world.area(lm.area).length_m / 2 and abs(v) <= 15
        # The surveyed latitude/longitude agree with the ENU position.
        assert haversine_m(lm.lat_deg, lm.lon_deg, world.datum.lat_deg, world.datum.lon_deg) == pytest.approx(
            math.hypot(lm.east_m, lm.north_m), rel=0.01, abs=0.5)


def _same_up_to_roundoff(a, b, tol: float = 1e-12) -> bool:
    """Equal structure and values, floats within ``tol`` (1e-12 deg is 0.1 um; libm and SIMD
    paths differ between machines in the last bit of a latitude or longitude)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_up_to_roundoff(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_same_up_to_roundoff(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return math.isclose(a, b, rel_tol=0.0, abs_tol=tol)
    return type(a) is type(b) and a == b


def test_the_world_and_its_map_are_deterministic(world):
    again = build_world(0)
    assert again.landmark_map() == world.landmark_map()          # the same machine: bit for bit
    shipped = json.loads((ROOT / "sim" / "data" / "landmarks-seed0.json").read_text())
    built = json.loads(json.dumps(world.landmark_map()))
    assert _same_up_to_roundoff(shipped, built)                   # regenerate: edge simulate map
    moved = json.loads(json.dumps(built))
    moved["landmarks"][0]["lat_deg"] += 1e-9                      # 0.1 mm: a real change is seen
    assert not _same_up_to_roundoff(shipped, moved)


def test_camera_intrinsics_file_matches_the_c920_model():
    intr = Intrinsics.load(ROOT / "calib" / "camera-c920-320x240.json")
    assert (intr.width, intr.height) == (320, 240) and intr.hfov_deg == pytest.approx(70.0)
    assert intr == Intrinsics()


def _pose_facing(world, lm_id, dist=8.0):
    lm = world.landmarks[lm_id]
    b = math.radians(lm.facing_deg)
    e, n = lm.east_m + dist * math.sin(b), lm.north_m + dist * math.cos(b)
    look = math.degrees(math.atan2(lm.east_m - e, lm.north_m - n))
    return CameraPose(e, n, 1.25, look)


def test_a_landmark_in_front_of_the_camera_is_boxed_around_its_projection(world, renderer):
    lm_id = next(lm.id for lm in world.landmarks if lm.cls == "NoTruck")
    pose = _pose_facing(world, lm_id)
    frame = renderer.render(pose, Conditions(sky="overcast", noise_sigma=0.0))
    box = next(b for b in frame.boxes if b.landmark == lm_id)
    quad = next(q for q in world.quads if q.landmark == lm_id)
    px, _ = project(quad.corners, pose, renderer.intr)
    x0, y0 = px.min(axis=0)
    assert box.cls == "NoTruck" and box.xywh[0] == pytest.approx(x0, abs=0.5) and box.xywh[1] == pytest.approx(y0, abs=0.5)
    assert 140 < box.xywh[0] + box.xywh[2] / 2 < 180  # near the image centre
    # The pixels inside the box are mostly that landmark in the id buffer.
    x, y, w, h = (int(round(v)) for v in box.xywh)
    assert np.mean(frame.landmark_ids[y:y + h, x:x + w] == lm_id) > 0.6
    for b in frame.boxes:
        x, y, w, h = b.xywh
        assert x >= 0 and y >= 0 and x + w <= 320 and y + h <= 240


def test_a_pedestrian_in_front_of_a_sign_hides_its_box(world, renderer):
    lm_id = next(lm.id for lm in world.landmarks if lm.cls == "Crossing")
    lm = world.landmarks[lm_id]
    pose = _pose_facing(world, lm_id, dist=10.0)
    t = 0.35  # a third of the way from the sign to the camera, on the line of sight
    e = lm.east_m + t * (pose.east_m - lm.east_m)
    n = lm.north_m + t * (pose.north_m - lm.north_m)
    person = person_quad(world, e, n, (pose.east_m, pose.north_m), 0, height_m=3.5)
    clear = renderer.render(pose, Conditions(sky="overcast"))
    hidden = renderer.render(pose, Conditions(sky="overcast"), [person])
    assert any(b.landmark == lm_id for b in clear.boxes)
    assert not any(b.landmark == lm_id for b in hidden.boxes)


def test_rendering_is_deterministic(renderer, world):
    pose = _pose_facing(world, 0)
    cond = Conditions.sample(np.random.default_rng(3))
    a = renderer.render(pose, cond, rng=np.random.default_rng(1))
    b = renderer.render(pose, cond, rng=np.random.default_rng(1))
    assert a.jpeg == b.jpeg and a.boxes == b.boxes
    assert a.image.shape == (240, 320, 3) and a.image.std() > 20  # textured, not flat


def test_open_sky_gps_error_is_near_the_papers_4_9_m():
    rng = np.random.default_rng(0)
    errors = np.array([np.hypot(*open_sky_error(rng)) for _ in range(20000)])
    assert errors.mean() == pytest.approx(4.9, abs=0.15)
    assert OPEN_SKY_BIAS_M > 1.5  # most of it is slowly varying bias, not white noise


def test_gps_simulator_over_a_session_with_named_degradations(world):
    import datetime as dt

    rng = np.random.default_rng(5)
    spans = schedule("urban-canyon", 600.0, rng)
    assert spans and all(10 <= math.hypot(*d.offset_en) <= 60 and 5 <= d.end_s - d.start_s <= 60 for d in spans)
    sim = GpsSimulator(world.datum, dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), rng, spans)
    errors, big = [], []
    for t in np.arange(0, 600, 1.0):
        fix, err = sim.fix_at(float(t), np.array([0.0, 0.0, 0.0]), 90.0, 1.0)
        e = math.hypot(*err[:2])
        inside = any(d.active(t) for d in spans)
        (big if inside else errors).append((e, fix.hdop))
    assert 3.0 <= np.mean([e for e, _ in errors]) <= 7.0
    assert max(e for e, _ in big) > 15 and any(e > 15 and h < 2 for e, h in big)  # hidden ones too
    outage = schedule("outage", 600.0, np.random.default_rng(1))
    sim = GpsSimulator(world.datum, dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc), rng, outage)
    t = (outage[0].start_s + outage[0].end_s) / 2
    fix, err = sim.fix_at(t, np.zeros(3), 0.0, 0.0)
    assert err is None and fix.quality == 0 and not fix.has_fix


def test_compass_model_magnetic_heading_and_metal():
    sim = CompassSimulator(np.random.default_rng(0))
    from edge.compass.heading import magnetic_heading_deg

    for true in (0.0, 45.0, 123.0, 300.0):
        field = sim.field_chip(true, 0.0, 0.0, noise=False)
        assert magnetic_heading_deg(field) == pytest.approx(float(magnetic_from_true(true)), abs=1e-9)
    assert float(magnetic_from_true(0.0)) == pytest.approx(7.6)  # declination 7.6 W
    from sim.compass_model import MetalObject

    near = CompassSimulator(np.random.default_rng(0), metal=[MetalObject(1.0, 0.0, 0.03)])  # a vending machine
    assert abs(near.heading_error_deg(0.0, 0.0, 0.0)) > 3 and abs(near.heading_error_deg(0.0, 0.0, 10.0)) < 0.5
    for true in (0.0, 90.0, 200.0):  # the predicted pull is what the chip's field shows
        shown = magnetic_heading_deg(near.field_chip(true, 0.0, 0.0, noise=False))
        clean = magnetic_heading_deg(sim.field_chip(true, 0.0, 0.0, noise=False))
        pull = (shown - clean + 180) % 360 - 180
        assert pull == pytest.approx(near.heading_error_deg(true, 0.0, 0.0), abs=1e-6)
    counts = to_hmc_counts(np.array([[0.2, -0.1, 2.5]]))
    assert counts.tolist() == [[218, -109, -4096]]


def test_every_box_covers_the_pixels_its_landmark_shows(world, renderer):
    from sim.dataset import occluders, sample_viewpoints

    samples = sample_viewpoints(world, 40, np.random.default_rng(12))
    checked = 0
    for sample in samples:
        frame = renderer.render(sample.pose, sample.conditions, occluders(world, sample), np.random.default_rng(1))
        for b in frame.boxes:
            ys, xs = np.nonzero(frame.landmark_ids == b.landmark)
            x, y, w, h = b.xywh
            inside = (xs + 0.5 >= x - 1) & (xs + 0.5 <= x + w + 1) & (ys + 0.5 >= y - 1) & (ys + 0.5 <= y + h + 1)
            assert inside.mean() >= 0.97, (b.cls, b.xywh, inside.mean())
            checked += 1
    assert checked > 40
