"""The `structure` method end to end on rendered images: a map folder whose 3D points are the
simulator's own geometry (each keyframe's SIFT features at the depth the renderer saw, so the
map is exact and what is tested is the localization, not the reconstruction), loaded by the
localization suite, and frames between the keyframes localized against it: with the filter's
prior, without one (a vote of the frame's features over every map point chooses the keyframes),
with a prior that is wrong, and refused in a place the map does not hold."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.localization.place import PlaceDatabase
from edge.localization.structure import SiftFeatures, StructureMap
from edge.localization.suite import LocalizationSuite, Prior, find_suite
from edge.map.folder import write_manifest
from edge.map.footprint import Footprint
from edge.geodesy import Datum
from sim.camera import CameraPose, Intrinsics
from sim.render import Conditions, Renderer
from sim.world import build_world

ROOT = Path(__file__).resolve().parents[1]
HEIGHT_M = 1.25


@pytest.fixture(scope="module")
def street_views():
    """Keyframes 1 m apart along a sidewalk, each with its SIFT features at their true depth."""
    world = build_world(0)
    renderer = Renderer(world)
    intr = Intrinsics()
    area = world.areas[0]
    heading = area.heading_of(+1)
    sift = SiftFeatures()
    images, poses, xyz, desc, seen = [], [], [], [], []
    for i, u in enumerate(np.arange(-24.0, 12.0, 1.0)):
        e, n = area.to_enu(u, -1.0)
        pose = CameraPose(float(e), float(n), HEIGHT_M, heading)
        frame = renderer.render(pose, Conditions(), rng=np.random.default_rng(i))
        grey = cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        pts, d, _, _ = sift.detect(grey)
        col, row = pts[:, 0].astype(int).clip(0, intr.width - 1), pts[:, 1].astype(int).clip(0, intr.height - 1)
        rng_m = frame.range_m[row, col]
        keep = np.isfinite(rng_m) & (rng_m < 60.0)
        ray = np.column_stack([(pts[keep, 0] - intr.cx) / intr.fx, (pts[keep, 1] - intr.cy) / intr.fy,
                               np.ones(keep.sum())])
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        world_pts = pose.position + (ray @ pose.rotation().T) * rng_m[keep, None]
        seen.append(np.arange(len(xyz), len(xyz) + len(world_pts)))
        xyz.extend(world_pts)
        desc.extend(d[keep])
        images.append((f"s0-{i:08.2f}", grey))
        poses.append((float(e), float(n), heading))
    return world, renderer, intr, area, heading, images, poses, xyz, desc, seen


def _street_map(street_views, out: Path, keyframe_sigma_m=None, keyframe_model=None):
    world, renderer, intr, area, heading, images, poses, xyz, desc, seen = street_views
    out.mkdir()
    cam = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width, "height": intr.height}
    PlaceDatabase.build(images, np.array(poses), cam).save(out / "place-db.npz")
    StructureMap.from_lists(np.array(xyz), np.array(desc), seen, np.full(len(poses), HEIGHT_M), keyframe_sigma_m,
                            keyframe_model).save(out / "structure.npz")
    (out / "landmarks.json").write_text(json.dumps({"landmarks": []}))
    (out / "footprint.json").write_text(json.dumps(Footprint(np.array(poses)[:, :2], 15.0).to_json()))
    suite_cfg = json.loads(find_suite(ROOT / "models").read_text())
    write_manifest(out, name="street", datum=Datum(**suite_cfg["datum"]), declination_deg=0.0, camera=cam,
                   files={"place_db": "place-db.npz", "landmarks": "landmarks.json", "footprint": "footprint.json",
                          "structure": "structure.npz"}, built={"command": "tests/test_structure_map.py"}, stats={})
    return LocalizationSuite(find_suite(ROOT / "models"), map_dir=out, methods=("structure",))


@pytest.fixture(scope="module")
def street(street_views, tmp_path_factory):
    _, renderer, _, area, heading, *_ = street_views
    return _street_map(street_views, tmp_path_factory.mktemp("structure") / "street"), renderer, area, heading


def _query(renderer, area, u, v, heading, seed=99):
    e, n = area.to_enu(u, v)
    pose = CameraPose(float(e), float(n), HEIGHT_M, heading, pitch_deg=1.0, roll_deg=-0.5)
    cond = Conditions(sun_azimuth_deg=120.0, exposure=0.9, noise_sigma=3.0)
    frame = renderer.render(pose, cond, rng=np.random.default_rng(seed))
    return cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR), float(e), float(n)


def test_a_frame_between_keyframes_is_localized_with_the_filters_prior(street):
    suite, renderer, area, heading = street
    assert suite.structure is not None and suite.methods == ["structure"]
    assert suite.place is None                                   # structure alone runs no place search
    for u, v, dh in ((-10.5, -0.4, 3.0), (2.3, -1.8, -4.0)):
        img, e, n = _query(renderer, area, u, v, heading + dh)
        prior = Prior(e + 3.0, n - 2.0, 4.0, heading, 10.0)      # the filter a few metres off
        timings = {}
        est = suite.localize(img, prior=prior, timings=timings).estimates["structure"]
        assert math.hypot(est.east_m - e, est.north_m - n) < 0.3
        assert abs((est.heading_deg - (heading + dh) + 180) % 360 - 180) < 1.0
        assert est.source == "structure" and est.support >= 20 and 0.3 <= est.sigma_m < 1.0
        assert set(timings) == {"detector", "structure"}


def test_without_a_prior_the_vote_over_every_map_point_chooses_the_keyframes(street):
    suite, renderer, area, heading = street
    u = -6.5                                                     # keyframe 17 and 18 are at -7 and -6
    img, e, n = _query(renderer, area, u, -1.0, heading)
    pts, desc = suite.structure.features(img)
    places = suite.structure.candidates_anywhere(desc)
    assert places and 17 in places[0] and 18 in places[0] and len(places[0]) == 7
    est = suite.localize(img).estimates.get("structure")
    assert est is not None and math.hypot(est.east_m - e, est.north_m - n) < 0.3


def test_a_filter_placed_wrong_does_not_hide_the_right_place(street):
    """The filter placed 25 m up the street with a confident sigma (a multipath fix it started
    on): the keyframes near it do not see this view, and the vote still finds where it is."""
    suite, renderer, area, heading = street
    img, e, n = _query(renderer, area, 5.0, -1.0, heading)
    wrong = Prior(*area.to_enu(-20.0, -1.0).tolist(), 3.0, heading, 5.0)
    assert set(suite.structure_keyframes(wrong)).isdisjoint(range(26, 33))
    est = suite.localize(img, prior=wrong).estimates["structure"]
    assert math.hypot(est.east_m - e, est.north_m - n) < 0.3


def test_where_the_vote_names_no_place_the_prior_chooses(street_views, tmp_path):
    """With no voted place to try (``vote_places`` 0: the configured search, not a stand-in), the
    keyframes near the filter's prior are the candidates; with neither, no fix."""
    _, renderer, _, area, heading, *_ = street_views
    suite = _street_map(street_views, tmp_path / "street")
    suite.structure.cfg = replace(suite.structure.cfg, vote_places=0)
    img, e, n = _query(renderer, area, -10.5, -0.4, heading)
    assert "structure" not in suite.localize(img).estimates
    est = suite.localize(img, prior=Prior(e + 3.0, n - 2.0, 4.0, heading, 10.0)).estimates["structure"]
    assert math.hypot(est.east_m - e, est.north_m - n) < 0.3


def test_a_place_the_map_does_not_hold_gives_no_fix(street):
    suite, renderer, area, heading = street
    other = renderer.world.areas[1]
    img, e, n = _query(renderer, other, 0.0, -1.0, other.heading_of(+1))
    # the filter wrongly in the mapped street: the keyframes there do not match this view
    wrong = Prior(*area.to_enu(-6.0, -1.0).tolist(), 3.0, heading, 10.0)
    assert "structure" not in suite.localize(img, prior=wrong).estimates
    # the filter right, off the map: no keyframe near, nothing tried
    assert "structure" not in suite.localize(img, prior=Prior(e, n, 3.0, other.heading_of(+1), 10.0)).estimates


def test_a_fix_names_the_model_its_inliers_belong_to_and_carries_its_placement(street_views, tmp_path):
    """A map of two models (keyframes 0-17 and 18-35, placement sigmas 0.8 and 1.6 m): a frame
    among the second's keyframes is fixed against its points, and the estimate names that model
    and its placement sigma (the filter holds it as the model's offset, issue 13); the estimate's
    sigma is the fix's own and the placement together."""
    _, renderer, _, area, heading, *_ = street_views
    model = np.repeat([0, 1], 18).astype(np.int32)
    suite = _street_map(street_views, tmp_path / "two", np.where(model == 0, 0.8, 1.6), model)
    loaded = StructureMap.load(tmp_path / "two" / "structure.npz")
    assert np.array_equal(loaded.keyframe_model, model) and loaded.model_sigma_m(1) == pytest.approx(1.6)
    img, e, n = _query(renderer, area, -24.0 + 26.5, -1.0, heading)       # between keyframes 26 and 27
    est = suite.localize(img, prior=Prior(e + 2.0, n - 1.0, 3.0, heading, 10.0)).estimates["structure"]
    assert math.hypot(est.east_m - e, est.north_m - n) < 0.3
    assert est.map_model == 1 and est.map_sigma_m == pytest.approx(1.6)
    assert 1.6 < est.sigma_m < math.hypot(1.6, 1.0)
    # a map that does not say which model placed a keyframe: no model named, the median sigma added
    plain = _street_map(street_views, tmp_path / "plain", np.full(36, 1.6))
    est = plain.localize(img, prior=Prior(e + 2.0, n - 1.0, 3.0, heading, 10.0)).estimates["structure"]
    assert est.map_model is None and est.map_sigma_m is None and est.sigma_m > 1.6


def test_two_models_a_survey_bias_apart_are_tied_back(street_views):
    """The street split in two models, the second placed 2 m east and 1 m south of the first (a
    survey receiver's bias over its few seconds): its keyframes localized against the first's
    points measure that, and the tie moves the loose model back."""
    from edge_tools.mapping.tie import PlacedModel, find_links, solve_shifts

    _, _, intr, _, _, images, poses, xyz, desc, seen = street_views
    xyz, desc = np.asarray(xyz), np.asarray(desc)
    cam = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width, "height": intr.height}
    bias = np.array([2.0, -1.0, 0.0])
    models = []
    for rows, shift, sigma in ((np.arange(0, 18), np.zeros(3), 0.5), (np.arange(18, 36), bias, 3.5)):
        own = np.unique(np.concatenate([seen[r] for r in rows]))
        local = {int(p): j for j, p in enumerate(own)}
        centres = np.array([[poses[r][0], poses[r][1], HEIGHT_M] for r in rows]) + shift
        models.append(PlacedModel(rows, centres, np.array([poses[r][2] for r in rows]), xyz[own] + shift, desc[own],
                                  np.full(len(own), 3, np.int32),
                                  [np.array([local[int(p)] for p in seen[r]]) for r in rows], sigma))
    links = find_links(models, [g for _, g in images], cam, per_model=8, progress=None)
    by_pair = {(ln.a, ln.b): ln for ln in links}
    assert set(by_pair) == {(0, 1), (1, 0)}
    assert np.asarray(by_pair[(0, 1)].offset) == pytest.approx(bias[:2], abs=0.3)   # 0's views in 1's points
    assert np.asarray(by_pair[(1, 0)].offset) == pytest.approx(-bias[:2], abs=0.3)
    assert all(ln.n >= 3 for ln in links)
    shifts, post = solve_shifts(np.array([m.sigma_m for m in models]), links)
    assert shifts[1] == pytest.approx(-bias[:2], abs=0.4) and np.hypot(*shifts[0]) < 0.2
    assert post[1] < 1.0


def test_with_the_place_method_configured_its_fix_comes_beside_structures(street):
    suite, renderer, area, heading = street
    img, e, n = _query(renderer, area, -6.5, -1.0, heading)
    both = LocalizationSuite(find_suite(ROOT / "models"), map_dir=suite.map.root, methods=("structure", "place"))
    timings = {}
    out = both.localize(img, timings=timings).estimates
    assert "place" in timings and "place" in out
    assert math.hypot(out["structure"].east_m - e, out["structure"].north_m - n) < 0.3
