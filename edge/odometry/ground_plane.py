"""The camera's motion over a flat ground, from the ground's image in two frames. Pure functions.

A camera ``height_m`` above a plane sees a ground pixel at a known place: its ray meets the
plane. Seen again from the next frame, that point fixes the camera's motion with the scale
the height gives (no monocular scale ambiguity). The robot drives on the plane, so its camera
keeps its height: the motion is a rotation (three angles: yaw, and the pitch and roll the
platform wobbles by) and a displacement along the plane (forward and right), five unknowns,
solved by Gauss-Newton with Huber weights on the reprojection error.

Frames: the camera's (x right, y down, z forward), metres; image coordinates normalised
(``(u - cx) / fx``, undistorted). ``pitch_deg`` is the camera's tilt up from the plane
(positive: looking up; a camera looking down at the ground has a negative pitch), ``roll_deg``
clockwise as seen from behind. Yaw is positive clockwise seen from above (to the right), as
headings are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_RANGE_M = 25.0       # ground points farther than this carry little of the displacement
MIN_DEPRESSION = 0.02    # rays less than about 1 deg below the horizon: left out (range ill-conditioned)
PLAIN_ITERATIONS = 3     # Gauss-Newton's first steps unweighted, then Huber's weights
CONVERGED = 1e-7         # a step below this (m, rad) ends the iterations
NOT_CONVERGED = 1e-4     # a last step above this after all of them: no solution
HALVINGS = 12            # a step that raises the loss is halved up to this often (from far off, a full
                         # Gauss-Newton step overshoots and the iterations wander)
MIN_DEPTH_M = 0.1        # image_after: a point nearer the camera's plane than this (or behind it) has no image
MAX_CONDITION = 1e10     # the normal equations' condition number beyond which the points fix nothing


@dataclass(frozen=True)
class PlanarMotion:
    """The camera's motion from frame 1 to frame 2: ``forward_m`` and ``right_m`` along the plane
    (frame 1's forward and right, projected onto the plane), ``yaw_rad`` (clockwise), ``cov``
    the 3x3 covariance of (forward, right, yaw), ``rms`` the robust residual scale (normalised
    image units), ``points`` the correspondences used, ``iterations`` Gauss-Newton's."""

    forward_m: float
    right_m: float
    yaw_rad: float
    cov: np.ndarray
    rms: float
    points: int
    iterations: int


def ground_normal(pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """The unit normal from the camera down to the plane, in the camera frame (the simulator's
    conventions, ``sim.camera.CameraPose``): level (0, 1, 0); looking down (negative pitch), "down"
    leans towards the camera's forward axis (+z); rolled clockwise, towards its right (+x)."""
    th, ph = math.radians(pitch_deg), math.radians(roll_deg)
    return np.array([math.cos(th) * math.sin(ph), math.cos(th) * math.cos(ph), -math.sin(th)])


def plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(forward, right): the camera's z and x axes projected onto the plane, orthonormal."""
    n = normal / np.linalg.norm(normal)
    f = np.array([0.0, 0.0, 1.0]) - n[2] * n
    f /= np.linalg.norm(f)
    r = np.cross(n, f)                  # down x forward = right (x right, y down, z forward)
    return f, r


def back_project(xy: np.ndarray, height_m: float, normal: np.ndarray,
                 max_range_m: float = MAX_RANGE_M) -> tuple[np.ndarray, np.ndarray]:
    """Each normalised image point's ray onto the plane ``normal . X = height_m``: (points (n, 3),
    the mask of rays that meet it below the horizon within ``max_range_m``)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))])
    down = rays @ normal
    ok = down > MIN_DEPRESSION * np.linalg.norm(rays, axis=1)
    scale = np.where(ok, height_m / np.where(ok, down, 1.0), 0.0)
    pts = rays * scale[:, None]
    ok &= np.linalg.norm(pts, axis=1) <= max_range_m
    return pts[ok], ok


def rotation(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of the rotation vector ``w`` (rad)."""
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(theta) / theta * k + (1.0 - math.cos(theta)) / theta ** 2 * (k @ k)


def _in_frame2(p: np.ndarray, pts: np.ndarray, f_axis: np.ndarray, r_axis: np.ndarray) -> np.ndarray:
    """Frame 1's points in frame 2 (m) under the motion ``p`` = (rotation vector of R, forward,
    right): X2 = R (X1 - c), with c = forward f + right r frame 2's centre and R the transpose of
    frame 2's axes, both in frame 1."""
    c = p[3] * f_axis + p[4] * r_axis
    return (pts - c) @ rotation(p[:3]).T


def _project(p: np.ndarray, pts: np.ndarray, f_axis: np.ndarray, r_axis: np.ndarray) -> np.ndarray:
    """Frame 2's normalised image of frame 1's points under the motion ``p`` (:func:`_in_frame2`)."""
    x2 = _in_frame2(p, pts, f_axis, r_axis)
    return x2[:, :2] / x2[:, 2:3]


def image_after(pts1: np.ndarray, forward_m: float, right_m: float, yaw_rad: float,
                normal: np.ndarray) -> np.ndarray:
    """Frame 2's normalised image of frame 1's ground points ``pts1`` (camera frame 1, m) after a
    planar motion: ``forward_m`` and ``right_m`` along the plane, turned ``yaw_rad`` clockwise
    about the plane's normal, no wobble (the inverse of :func:`solve_planar_motion` on such a
    motion). Where the next frame should see them, given a motion to try; NaN for a point the
    motion puts less than ``MIN_DEPTH_M`` in front of the camera (driven past)."""
    f_axis, r_axis = plane_axes(normal)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    p = np.array([*(-float(yaw_rad) * n), float(forward_m), float(right_m)])   # clockwise seen from
    x2 = _in_frame2(p, np.asarray(pts1, float).reshape(-1, 3), f_axis, r_axis)   # above: about "up"
    ahead = x2[:, 2] >= MIN_DEPTH_M
    out = np.full((len(x2), 2), np.nan)
    out[ahead] = x2[ahead, :2] / x2[ahead, 2:3]
    return out


def _yaw(w: np.ndarray, f_axis: np.ndarray, r_axis: np.ndarray) -> float:
    """The clockwise turn (rad) of the platform for the rotation vector ``w`` of R: where its
    forward axis on the plane (``f_axis``, the camera's mount pitch taken out) points in frame 2,
    seen on frame 1's plane. A wobble (pitch or roll of the platform) turns it by nothing."""
    forward2 = rotation(w).T @ f_axis
    return math.atan2(float(forward2 @ r_axis), float(forward2 @ f_axis))


def _loss(r: np.ndarray, huber: float | None) -> float:
    """Half the sum of squares of the residuals ``r``, or Huber's loss with that threshold."""
    a = np.abs(r)
    if huber is None:
        return 0.5 * float(a @ a)
    return float(np.sum(np.where(a <= huber, 0.5 * a * a, huber * a - 0.5 * huber * huber)))


def solve_planar_motion(pts1: np.ndarray, xy2: np.ndarray, normal: np.ndarray, huber: float = 2e-3,
                        iterations: int = 20) -> PlanarMotion | None:
    """The motion that takes frame 1's ground points ``pts1`` (camera frame 1, m) to their images
    ``xy2`` in frame 2 (normalised); ``huber``: the Huber threshold (normalised units, about
    0.5 px at 320x240; the first ``PLAIN_ITERATIONS`` are plain least squares, which converge from
    the still camera in a few steps where Huber's would crawl). None where the points do not fix
    it (fewer than 6, an ill-conditioned system, points behind the camera, no convergence)."""
    pts1 = np.asarray(pts1, float).reshape(-1, 3)
    xy2 = np.asarray(xy2, float).reshape(-1, 2)
    if len(pts1) < 6:
        return None
    f_axis, r_axis = plane_axes(normal)
    p = np.zeros(5)
    eps = 1e-6
    jac = None
    it = 0
    proj = _project(p, pts1, f_axis, r_axis)
    for it in range(1, iterations + 1):
        if not np.all(np.isfinite(proj)):
            return None
        r0 = (proj - xy2).ravel()
        jac = np.empty((len(r0), 5))
        for k in range(5):
            d = np.zeros(5)
            d[k] = eps
            jac[:, k] = ((_project(p + d, pts1, f_axis, r_axis) - xy2).ravel() - r0) / eps
        a = np.abs(r0)
        w = np.ones_like(a) if it <= PLAIN_ITERATIONS else np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-300))
        lhs = jac.T @ (jac * w[:, None])
        if not np.all(np.isfinite(lhs)) or np.linalg.cond(lhs) > MAX_CONDITION:
            return None
        step = -np.linalg.solve(lhs, jac.T @ (w * r0))
        threshold = None if it <= PLAIN_ITERATIONS else huber
        loss = _loss(r0, threshold)
        accepted = None                             # the projection at the step taken: the next residuals
        for _ in range(HALVINGS):
            trial = _project(p + step, pts1, f_axis, r_axis)
            if np.all(np.isfinite(trial)) and _loss((trial - xy2).ravel(), threshold) <= loss:
                accepted = trial
                break
            step = 0.5 * step
        p += step
        proj = accepted if accepted is not None else _project(p, pts1, f_axis, r_axis)
        if np.abs(step).max() < CONVERGED:
            break
    else:
        if np.abs(step).max() > NOT_CONVERGED:        # Huber's reweighting creeps, it does not wander
            return None
    r0 = (proj - xy2).ravel()
    # the residuals' scale, robustly (a median of squares: 0.455 is chi-square(1)'s median)
    s2 = float(np.median(r0 ** 2) / 0.455)
    cov5 = s2 * np.linalg.inv(jac.T @ jac)
    # yaw: the platform's heading change; its sigma through the rotation's covariance
    yaw = _yaw(p[:3], f_axis, r_axis)
    sel = np.zeros((3, 5))
    sel[0, 3] = sel[1, 4] = 1.0
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        sel[2, k] = (_yaw(p[:3] + d, f_axis, r_axis) - yaw) / eps
    cov = sel @ cov5 @ sel.T
    return PlanarMotion(float(p[3]), float(p[4]), yaw, 0.5 * (cov + cov.T), math.sqrt(s2), len(pts1), it)
