"""Wheelchair kinematics: a robot pushed or driven along the street.

A unicycle model integrated at 100 Hz: speed up to 1.5 m/s with limited acceleration,
yaw rate up to 35 deg/s with limited yaw acceleration (smooth turns), U-turns at the
ends of the area, crossings to the other sidewalk at the crosswalks, and stops of a
few seconds. ENU metres, headings degrees clockwise from true north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edge.angles import wrap_180, wrap_360

from .world import Area

MAX_SPEED_MPS = 1.5
MAX_YAW_RATE_DPS = 35.0


@dataclass
class Trajectory:
    t: np.ndarray  # s
    east: np.ndarray
    north: np.ndarray
    heading_deg: np.ndarray  # true
    speed_mps: np.ndarray
    yaw_rate_dps: np.ndarray
    area: str

    def at(self, t: float) -> dict:
        """The state at time ``t`` (linear interpolation; heading through its unwrap)."""
        i = int(np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2))
        a = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        a = float(np.clip(a, 0.0, 1.0))
        dh = float(wrap_180(self.heading_deg[i + 1] - self.heading_deg[i]))

        def lerp(x):
            return float(x[i] + a * (x[i + 1] - x[i]))

        return {
            "east": lerp(self.east), "north": lerp(self.north),
            "heading_deg": float(wrap_360(self.heading_deg[i] + a * dh)),
            "speed_mps": lerp(self.speed_mps), "yaw_rate_dps": lerp(self.yaw_rate_dps),
        }


def _waypoints(area: Area, crossings: list[float], rng: np.random.Generator, n: int = 60) -> list[tuple[float, float]]:
    half = area.length_m / 2 - 4.0
    side = rng.choice([-1.0, 1.0])
    u = -half
    pts = []
    direction = 1.0
    for _ in range(n):
        end = direction * half
        # Cross the street at a crosswalk on the way, sometimes.
        on_way = [c for c in crossings if (c - u) * direction > 2 and (end - c) * direction > 2]
        if on_way and rng.random() < 0.5:
            c = on_way[0]
            pts += [(c, side * 4.8), (c, -side * 4.8)]
            side = -side
            u = c
            continue
        v = side * float(rng.uniform(4.3, 5.3))
        pts.append((end, v))
        pts.append((end - direction * 1.5, side * 4.0))  # swing out for the U-turn
        u = end - direction * 1.5
        direction = -direction
    return pts


def survey_waypoints(area: Area, crossings: list[float]) -> list[tuple[float, float]]:
    """A survey of the street's sidewalks: along one to the end and back (both directions: the
    facades face one way, the signs both), across at a crosswalk, the other one the same way."""
    half = area.length_m / 2 - 4.0
    cross = crossings[0] if crossings else 0.0
    pts = []
    for side in (1.0, -1.0):
        pts += [(half, side * 4.8), (half - 1.5, side * 4.0), (-half, side * 5.0), (-half + 1.5, side * 4.2)]
        if side > 0:
            pts += [(cross, side * 4.8), (cross, -side * 4.8), (-half, -side * 4.8), (-half + 1.5, -side * 4.0)]
    return pts


def survey_path(area: Area, crossings: list[float], duration_s: float, rng: np.random.Generator,
                dt: float = 0.01) -> Trajectory:
    """The survey drive (:func:`survey_waypoints`), no stops; at the end the robot waits."""
    return _follow(area, survey_waypoints(area, crossings), duration_s, rng, dt, stops=False)


def survey_duration_s(area: Area, crossings: list[float], seed: int) -> float:
    """How long the survey route of a session of ``seed`` takes (s; its cruise speed is drawn from
    the session's generator, seed + 1), with 5 s of waiting at the end."""
    tr = survey_path(area, crossings, 900.0, np.random.default_rng(seed + 1))
    moving = np.flatnonzero(tr.speed_mps > 0.05)
    return float(tr.t[moving[-1]]) + 5.0


def wheelchair_path(area: Area, crossings: list[float], duration_s: float, rng: np.random.Generator,
                    dt: float = 0.01) -> Trajectory:
    return _follow(area, _waypoints(area, crossings, rng), duration_s, rng, dt, stops=True)


def _follow(area: Area, pts, duration_s: float, rng: np.random.Generator, dt: float, stops: bool) -> Trajectory:
    start_u, start_v = -(area.length_m / 2 - 4.0), pts[0][1]
    e, n = area.to_enu(start_u, start_v)
    e, n = float(e), float(n)
    heading = area.heading_of(+1)
    speed, yaw_rate = 0.0, 0.0
    cruise = float(rng.uniform(0.9, 1.4))
    stop_until = -1.0
    k = 0
    steps = int(duration_s / dt) + 1
    out = np.empty((steps, 6))
    targets = [tuple(float(x) for x in area.to_enu(tu, tv)) for tu, tv in pts]
    for i in range(steps):
        t = i * dt
        te, tn = targets[min(k, len(pts) - 1)]
        dist = math.hypot(te - e, tn - n)
        if dist < 1.2 and k < len(pts) - 1:
            k += 1
        done = k == len(pts) - 1 and dist < 1.2 and not stops   # the survey's last waypoint: wait there
        desired = math.degrees(math.atan2(te - e, tn - n))
        err = float(wrap_180(desired - heading))
        rate_cmd = 0.0 if done else min(max(1.5 * err, -MAX_YAW_RATE_DPS), MAX_YAW_RATE_DPS)
        yaw_rate += min(max(rate_cmd - yaw_rate, -90 * dt), 90 * dt)
        if stops and t >= stop_until and rng.random() < 0.015 * dt and t > 5:
            stop_until = t + float(rng.uniform(3, 10))
        speed_cmd = 0.0 if t < stop_until or done else min(cruise * max(math.cos(math.radians(err)), 0.15), MAX_SPEED_MPS)
        speed += min(max(speed_cmd - speed, -0.8 * dt), 0.4 * dt)
        heading = float(wrap_360(heading + yaw_rate * dt))
        e += speed * dt * math.sin(math.radians(heading))
        n += speed * dt * math.cos(math.radians(heading))
        out[i] = (t, e, n, heading, speed, yaw_rate)
    return Trajectory(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 5], area.name)
