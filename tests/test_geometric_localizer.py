"""The geometric localizer on exact projections of the surveyed map through the camera model."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from edge.angles import wrap_180
from edge.localization.geometric import GeometricConfig, Observation, load_landmark_map, locate
from sim.camera import CameraPose, Intrinsics, project

ROOT = Path(__file__).parents[1]
MAP = load_landmark_map(ROOT / "sim" / "data" / "landmarks-seed0.json")
CFG = GeometricConfig.from_intrinsics(ROOT / "calib" / "camera-c920-320x240.json")
INTR = Intrinsics.from_json(json.loads((ROOT / "calib" / "camera-c920-320x240.json").read_text()))


def observe(pose: CameraPose, noise_px: float = 0.0, rng=None, log_height_noise: float = 0.05):
    obs = []
    for lm in MAP:
        if not lm.visible_from(pose.east_m, pose.north_m):
            continue
        h = 0.0 if lm.ground else lm.height_m / 2
        pts = np.array([[lm.east_m, lm.north_m, lm.up_m + h], [lm.east_m, lm.north_m, lm.up_m - h]])
        px, z = project(pts, pose, INTR)
        if (z <= 0.5).any() or not (0 < px[0, 0] < 320) or not (0 < px[:, 1].mean() < 240):
            continue
        dist = math.hypot(lm.east_m - pose.east_m, lm.north_m - pose.north_m)
        if dist > 40:
            continue
        height = abs(px[1, 1] - px[0, 1]) if not lm.ground else 8.0
        u = px[0, 0]
        if rng is not None:
            u += rng.normal(0, noise_px)
            height *= math.exp(rng.normal(0, log_height_noise))
        obs.append(Observation(lm.cls, u, height))
    return obs


@pytest.mark.slow                                  # 25 robust solves over every data association: ~7 s
@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.floats(-25, 25), st.floats(-12, 12), st.floats(0, 360))
def test_exact_views_give_the_pose_back(e, n, heading):
    pose = CameraPose(e, n, 1.0, heading)
    obs = observe(pose)
    assume(len(obs) >= 2)
    fix = locate(obs, MAP, CFG)
    if all(o.cls == "BicycleLane" for o in obs) and len(obs) < 3:
        assert fix is None                 # bearings alone: 2 equations, 3 unknowns
        return
    assert fix is not None
    err = math.hypot(fix.east_m - e, fix.north_m - n)
    if fix.ambiguous:                      # said so, and the covariance spans the rival
        assert err < 0.05 or err < 3 * fix.sigma_m
        return
    assert err < 0.05
    assert abs(wrap_180(fix.heading_deg - heading)) < 0.05


def test_one_landmark_needs_the_compass_and_a_prior_picks_the_place():
    pose = CameraPose(0.0, -5.0, 1.0, 0.0)
    one = [o for o in observe(pose) if o.cls == "FamilyMart"][:1]
    assert one
    assert locate(one, MAP, CFG) is None
    alone = locate(one, MAP, CFG, compass_deg=0.0)
    assert alone is not None and alone.used_compass
    assert alone.ambiguous                  # every class stands in both areas
    fix = locate(one, MAP, CFG, compass_deg=0.0, prior=(1.0, -4.0, 3.0))
    assert fix is not None
    assert math.hypot(fix.east_m - 0.0, fix.north_m + 5.0) < 0.5      # the prior pulls a little


def test_bearings_alone_from_ground_markings_do_not_fix_a_pose():
    pose = CameraPose(-6.5, -10.0, 1.0, 20.0)
    ground = [o for o in observe(pose) if o.cls == "BicycleLane"]
    bearings_only = [Observation(o.cls, o.u_px, 8.0) for o in ground][:2]
    if len(bearings_only) == 2:
        assert locate(bearings_only, MAP, CFG) is None
    two = [Observation("BicycleLane", 100.0, 8.0), Observation("BicycleLane", 220.0, 8.0)]
    assert locate(two, MAP, CFG) is None          # 2 bearings, 3 unknowns


@pytest.mark.slow                                  # 150 noisy poses: ~5 s
def test_noisy_views_are_within_their_stated_uncertainty():
    """With detection noise as the configuration states it (bearing 0.8 deg, log size 0.15),
    the covariance is honest."""
    rng = np.random.default_rng(0)
    noise_px = CFG.fx * math.tan(math.radians(CFG.bearing_sigma_deg))
    z, n_ok = [], 0
    for k in range(150):
        e, n, h = rng.uniform(-25, 25), rng.uniform(-12, 12), rng.uniform(0, 360)
        pose = CameraPose(e, n, 1.0, h)
        obs = observe(pose, noise_px=noise_px, rng=rng, log_height_noise=CFG.log_range_sigma)
        if len(obs) < 2:
            continue
        fix = locate(obs, MAP, CFG, compass_deg=h + rng.normal(0, 3.0))
        if fix is None:
            continue
        n_ok += 1
        err = np.array([fix.east_m - e, fix.north_m - n])
        z.append(float(err @ np.linalg.solve(fix.covariance[:2, :2], err)))
    assert n_ok > 30
    # chi-square with 2 degrees of freedom: P(z <= 2.3) = 0.68; allow a broad band
    inside = np.mean(np.array(z) <= 2.3)
    assert 0.5 < inside < 0.95, inside
