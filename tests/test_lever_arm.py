"""The camera's lever arm (edge/lever_arm.py): vision localizes the camera, the filter the robot's
reference point; the arm moves one to the other, its covariance swung by the heading's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from edge.adapters.vision import VisionAdapter
from edge.lever_arm import SIMULATOR_FORWARD_M, LeverArm, session_lever_arm
from edge.localization.suite import Estimate
from edge.loop.config import LoopConfig, parse_config

metres = st.floats(-3, 3)


@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(0, 360), metres, metres)
def test_camera_and_robot_are_the_arm_apart_either_way(e, n, heading, forward, left):
    arm = LeverArm(forward, left)
    ce, cn = arm.camera_from_robot(e, n, heading)
    assert math.hypot(ce - e, cn - n) == pytest.approx(math.hypot(forward, left), abs=1e-9)
    assert arm.robot_from_camera(ce, cn, heading) == pytest.approx((e, n), abs=1e-9)
    h = math.radians(heading)          # forward along the heading, left 90 deg anticlockwise of it
    assert (ce - e) * math.sin(h) + (cn - n) * math.cos(h) == pytest.approx(forward, abs=1e-9)
    assert -(ce - e) * math.cos(h) + (cn - n) * math.sin(h) == pytest.approx(left, abs=1e-9)


@given(st.floats(0, 360), metres, metres)
def test_the_covariance_is_the_linearised_one(heading, forward, left):
    """J P J^T against the spread of sampled camera poses moved to the robot."""
    arm = LeverArm(forward, left)
    cov = np.diag([0.5 ** 2, 0.8 ** 2, math.radians(4.0) ** 2])
    rng = np.random.default_rng(3)
    samples = rng.multivariate_normal([0.0, 0.0, math.radians(heading)], cov, 4000)
    moved = np.array([(*arm.robot_from_camera(x, y, math.degrees(h)), h) for x, y, h in samples])
    got = arm.robot_covariance(cov, heading)
    assert np.allclose(np.cov(moved.T), got, atol=0.03, rtol=0.12)
    assert got[2, 2] == cov[2, 2]


def test_a_vision_fix_of_the_camera_enters_as_the_robots():
    cfg = LoopConfig().vision
    est = Estimate("landmarks", 35.7, 139.5, 97.6, 10.0, 20.0, 90.0, 1.0, 2.0, source="landmarks", support=50)
    m = VisionAdapter(cfg, LeverArm(0.3, 0.0)).fix(est, 1.0, 1.1, None).measurement
    assert (m.z[0], m.z[1]) == pytest.approx((9.7, 20.0))            # facing east: the camera 0.3 m east
    plain = VisionAdapter(cfg).fix(est, 1.0, 1.1, None).measurement
    assert (plain.z[0], plain.z[1]) == (10.0, 20.0) and np.array_equal(plain.r, np.diag(np.diag(plain.r)))
    assert m.r[1, 2] != 0.0                                            # the heading swings the arm


def test_a_sessions_arm_is_read_and_old_simulated_sessions_have_the_simulators():
    assert session_lever_arm({"camera_mount": {"forward_m": 0.5, "left_m": -0.1}}) == LeverArm(0.5, -0.1)
    assert session_lever_arm({"generator": "edge simulate session"}) == LeverArm(SIMULATOR_FORWARD_M, 0.0)
    assert session_lever_arm({"generator": "edge record"}) is None
    with pytest.raises(ValueError, match="camera_mount"):
        session_lever_arm({"camera_mount": {"forward_m": "far"}})
    assert parse_config("[camera]\nforward_m = 0.4\nleft_m = -0.05\n").camera.forward_m == 0.4


def test_a_sessions_camera_height():
    from edge.lever_arm import session_camera_height_m

    assert session_camera_height_m({"camera_height_m": 1.2}) == 1.2
    assert session_camera_height_m({}) is None
    for bad in (0.0, -1.0, 30.0, float("nan"), True, "1.2"):
        with pytest.raises(ValueError, match="camera_height_m"):
            session_camera_height_m({"camera_height_m": bad})
