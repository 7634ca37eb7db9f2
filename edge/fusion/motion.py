"""The motion model of the filter: constant turn rate and velocity (CTRV) in the local ENU
frame. Pure functions.

State x = [east m, north m, heading rad, speed m/s, yaw rate rad/s]; the heading is clockwise
from true north (so the velocity is v (sin psi, cos psi) in (east, north)) and the yaw rate
is positive clockwise.
"""

from __future__ import annotations

import math

import numpy as np

EAST, NORTH, HEADING, SPEED, YAW_RATE = range(5)
DIM = 5


def wrap_pi(a):
    """An angle (rad) in [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def ctrv(x: np.ndarray, dt: float) -> np.ndarray:
    """The state after ``dt`` seconds of constant speed and yaw rate."""
    e, n, psi, v, w = (float(c) for c in x)
    # the arc's chord: v/w (cos psi - cos(psi + w dt)) = v dt sinc(w dt / 2) sin(psi + w dt / 2), and
    # likewise north; this form keeps its digits as w -> 0 (the straight line is its limit)
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-8 else 1.0 - half * half / 6.0)
    e2 = e + chord * math.sin(psi + half)
    n2 = n + chord * math.cos(psi + half)
    return np.array([e2, n2, float(wrap_pi(psi + w * dt)), v, w])


def ctrv_jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    """d ctrv / d x, analytic; below a yaw rate of 1e-4 rad/s the series about the straight line
    (to the first order in the yaw rate), where the turning formula would lose its digits."""
    _, _, psi, v, w = (float(c) for c in x)
    j = np.eye(DIM)
    s0, c0 = math.sin(psi), math.cos(psi)
    j[HEADING, YAW_RATE] = dt
    if abs(w) > 1e-4:
        s1, c1 = math.sin(psi + w * dt), math.cos(psi + w * dt)
        j[EAST, HEADING] = v / w * (s1 - s0)
        j[EAST, SPEED] = (c0 - c1) / w
        j[EAST, YAW_RATE] = -v / w ** 2 * (c0 - c1) + v / w * s1 * dt
        j[NORTH, HEADING] = v / w * (c1 - c0)
        j[NORTH, SPEED] = (s1 - s0) / w
        j[NORTH, YAW_RATE] = -v / w ** 2 * (s1 - s0) + v / w * c1 * dt
    else:                               # the series in w dt, to the first order past the line
        d2 = dt * dt
        j[EAST, HEADING] = v * (dt * c0 - 0.5 * w * d2 * s0)
        j[EAST, SPEED] = dt * s0 + 0.5 * w * d2 * c0
        j[EAST, YAW_RATE] = v * (0.5 * d2 * c0 - w * d2 * dt * s0 / 3.0)
        j[NORTH, HEADING] = -v * (dt * s0 + 0.5 * w * d2 * c0)
        j[NORTH, SPEED] = dt * c0 - 0.5 * w * d2 * s0
        j[NORTH, YAW_RATE] = -v * (0.5 * d2 * s0 + w * d2 * dt * c0 / 3.0)
    return j


def ctrv_jacobian_numeric(x: np.ndarray, dt: float, h: float = 1e-6) -> np.ndarray:
    """d ctrv / d x by central differences (the heading's difference wrapped): the oracle of
    :func:`ctrv_jacobian`'s tests. The yaw rate steps by 1e-3 rad/s, past :func:`ctrv`'s
    straight-line branch."""
    jac = np.zeros((DIM, DIM))
    for k in range(DIM):
        d = np.zeros(DIM)
        d[k] = 1e-3 if k == YAW_RATE else h
        a, b = ctrv(x + d, dt), ctrv(x - d, dt)
        diff = a - b
        diff[HEADING] = wrap_pi(diff[HEADING])
        jac[:, k] = diff / (2 * d[k])
    return jac


def process_noise(x: np.ndarray, dt: float, accel_sigma: float, yaw_accel_sigma: float) -> np.ndarray:
    """Q of white longitudinal acceleration (m/s^2) and yaw acceleration (rad/s^2) over dt."""
    psi = float(x[HEADING])
    g = np.zeros((DIM, 2))
    g[EAST, 0] = 0.5 * dt * dt * math.sin(psi)
    g[NORTH, 0] = 0.5 * dt * dt * math.cos(psi)
    g[SPEED, 0] = dt
    g[HEADING, 1] = 0.5 * dt * dt
    g[YAW_RATE, 1] = dt
    return g @ np.diag([accel_sigma ** 2, yaw_accel_sigma ** 2]) @ g.T
