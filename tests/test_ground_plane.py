"""The ground-plane motion solver (edge/odometry/ground_plane.py): exact on exact data, for any
planar motion, mounting and camera height; the frames' conventions checked on their own."""

from __future__ import annotations

import math

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.odometry.ground_plane import (back_project, ground_normal, image_after, plane_axes, rotation,
                                       solve_planar_motion)


def _camera_axes(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Frame 2's axes in frame 1 for a camera that turned clockwise by ``yaw`` about the plane's
    normal (frame 1's "down" for a level camera) and wobbled by ``pitch`` / ``roll`` (rad)."""
    return rotation(np.array([0.0, yaw, 0.0])) @ rotation(np.array([pitch, 0.0, 0.0])) @ rotation(np.array([0.0, 0.0, roll]))


@settings(max_examples=60, deadline=None)
@given(forward=st.floats(-1.5, 1.5), right=st.floats(-0.4, 0.4), yaw_deg=st.floats(-8, 8),
       wobble_deg=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), height=st.floats(0.4, 2.5),
       mount_pitch=st.floats(-25, 5), seed=st.integers(0, 10_000))
def test_exact_correspondences_give_the_motion_back(forward, right, yaw_deg, wobble_deg, height, mount_pitch, seed):
    rng = np.random.default_rng(seed)
    n = ground_normal(mount_pitch)
    f_axis, r_axis = plane_axes(n)
    # ground points 3-15 m ahead, up to 4 m to either side, in frame 1
    along, across = rng.uniform(3.0, 15.0, 80), rng.uniform(-4.0, 4.0, 80)
    pts = along[:, None] * f_axis + across[:, None] * r_axis + height * n
    # frame 2: turned by yaw about the plane's normal, wobbled, moved along the plane
    level = np.column_stack([r_axis, n, f_axis])          # frame 1's axes -> the plane-aligned ones
    axes2 = level @ _camera_axes(math.radians(yaw_deg), *np.radians(wobble_deg)) @ level.T
    c = forward * f_axis + right * r_axis
    x2 = (pts - c) @ axes2                                # coordinates in frame 2: axes2^T (X - c)
    assert np.all(x2[:, 2] > 0.5)
    xy2 = x2[:, :2] / x2[:, 2:3]
    m = solve_planar_motion(pts, xy2, n)
    assert m is not None
    assert m.forward_m == pytest_approx(forward)
    assert m.right_m == pytest_approx(right)
    assert math.degrees(m.yaw_rad) == pytest_approx(yaw_deg, 1e-5)
    assert m.rms < 1e-8 and m.points == 80


@settings(max_examples=60, deadline=None)
@given(forward=st.floats(-1.5, 1.5), right=st.floats(-0.4, 0.4), yaw_deg=st.floats(-8, 8), height=st.floats(0.4, 2.5),
       mount_pitch=st.floats(-25, 5), seed=st.integers(0, 10_000))
def test_image_after_is_what_the_solver_inverts(forward, right, yaw_deg, height, mount_pitch, seed):
    """The seeds' prediction (where a motion puts frame 1's ground points in frame 2) is the
    solver's own model: the motion comes back from it exactly, the same sign conventions."""
    rng = np.random.default_rng(seed)
    n = ground_normal(mount_pitch)
    f_axis, r_axis = plane_axes(n)
    along, across = rng.uniform(3.0, 15.0, 60), rng.uniform(-4.0, 4.0, 60)
    pts = along[:, None] * f_axis + across[:, None] * r_axis + height * n
    m = solve_planar_motion(pts, image_after(pts, forward, right, math.radians(yaw_deg), n), n)
    assert m is not None
    assert m.forward_m == pytest_approx(forward) and m.right_m == pytest_approx(right)
    assert math.degrees(m.yaw_rad) == pytest_approx(yaw_deg, 1e-5)
    np.testing.assert_allclose(image_after(pts, 0.0, 0.0, 0.0, n), pts[:, :2] / pts[:, 2:3])   # still: the same image
    past = image_after(pts, 16.0, 0.0, 0.0, n)           # driven past every point (3-15 m ahead): no image
    assert np.isnan(past).all()


def pytest_approx(x, tol=1e-6):
    import pytest
    return pytest.approx(x, abs=tol)


def test_the_sign_conventions():
    """A level camera that moves 1 m forward sees the ground come towards it (down the image);
    one that turns right sees the world move left; the yaw is clockwise (a heading's sense)."""
    n = ground_normal(0.0)
    assert np.allclose(n, [0, 1, 0])
    f_axis, r_axis = plane_axes(n)
    assert np.allclose(f_axis, [0, 0, 1]) and np.allclose(r_axis, [1, 0, 0])
    pts, ok = back_project(np.array([[0.0, 0.25], [0.0, -0.1]]), 1.25, n)
    assert ok.tolist() == [True, False]                    # below the horizon only
    assert np.allclose(pts[0], [0.0, 1.25, 5.0])
    right_turn = _camera_axes(math.radians(5), 0, 0)
    ahead = np.array([[0.0, 0.0, 10.0]]) @ right_turn       # a point ahead, seen after the turn
    assert ahead[0, 0] < 0                                  # now to the left
    looking_down = ground_normal(-10.0)
    assert looking_down[2] > 0 and abs(np.linalg.norm(looking_down) - 1) < 1e-12   # "down" is partly ahead
    assert ground_normal(0.0, 10.0)[0] > 0                                          # rolled right: to the right


@given(pitch=st.floats(-30, 30), roll=st.floats(-20, 20), heading=st.floats(0, 360))
def test_the_normal_is_the_simulators_down(pitch, roll, heading):
    from sim.camera import CameraPose
    axes = CameraPose(0.0, 0.0, 1.2, heading, pitch, roll).rotation()   # columns: camera axes in ENU
    assert np.allclose(ground_normal(pitch, roll), axes.T @ [0.0, 0.0, -1.0], atol=1e-12)


@given(w=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)))
def test_rotation_is_rodrigues(w):
    w = np.array(w)
    expected, _ = cv2.Rodrigues(w)
    assert np.allclose(rotation(w), expected, atol=1e-9)


def test_too_few_points_or_points_that_fix_nothing():
    n = ground_normal(0.0)
    pts = np.array([[0.0, 1.25, 5.0]] * 5)
    assert solve_planar_motion(pts, np.zeros((5, 2)), n) is None
    same = np.tile([[0.5, 1.25, 5.0]], (10, 1))              # one point ten times: singular
    assert solve_planar_motion(same, np.tile([[0.1, 0.25]], (10, 1)), n) is None
