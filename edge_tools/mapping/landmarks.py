"""The detector's landmarks triangulated across keyframes into a landmark map.

Each detection is a ray in the map's plane: from its keyframe's position, at the keyframe's true
heading plus the column's bearing offset. Rays of one class that cross (keyframes at least
``MIN_BASELINE_M`` apart, rays at least ``MIN_ANGLE_DEG`` apart, the crossing in front of both
within ``MAX_RANGE_M``) vote for a place; the place with the most crossings nearby is refined by
least squares over every ray of the class that passes it (bearing residual under
``GATE_DEG``), kept where at least ``MIN_RAYS`` rays from ``MIN_VIEWS`` keyframes spanning
``MIN_SPAN_DEG`` of viewing directions support it, and its rays are removed; repeat. Size and
height above the camera come from each ray's box and range (medians), the facing from the
viewing directions (the face looks toward those who saw it). Frames: ENU metres of the map's
datum; bearings degrees clockwise from true north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from edge.angles import wrap_180

MIN_BASELINE_M = 1.5
MIN_ANGLE_DEG = 4.0
MAX_RANGE_M = 35.0
CLUSTER_M = 1.5
GATE_DEG = 2.5
MIN_RAYS = 5
MIN_VIEWS = 4
MIN_SPAN_DEG = 20.0            # narrower: the crossing lies along the rays, its range poorly fixed


@dataclass(frozen=True)
class Ray:
    cls: str
    keyframe: int
    east_m: float
    north_m: float
    bearing_deg: float          # true
    box_w_px: float
    box_h_px: float
    v_center_px: float
    fx: float
    fy: float
    cy: float


def _intersect(p1, d1, p2, d2):
    """The crossing of two rays (origin, unit direction), with both ranges; None if parallel."""
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-9:
        return None
    q = p2 - p1
    t1 = (q[0] * d2[1] - q[1] * d2[0]) / den
    t2 = (q[0] * d1[1] - q[1] * d1[0]) / den
    return p1 + t1 * d1, t1, t2


def _direction(bearing_deg):
    b = np.radians(bearing_deg)
    return np.stack([np.sin(b), np.cos(b)], axis=-1)


def _least_squares(points, dirs):
    a = np.zeros((2, 2))
    rhs = np.zeros(2)
    for p, d in zip(points, dirs):
        m = np.eye(2) - np.outer(d, d)
        a += m
        rhs += m @ p
    if np.linalg.cond(a) > 1e8:
        return None
    return np.linalg.solve(a, rhs)


def triangulate(rays: list[Ray], camera_height_m: float, next_id: int = 0) -> tuple[list[dict], dict]:
    """Landmarks (the map's JSON rows) and statistics (rays used, bearing residuals in px)."""
    out, residual_px, used = [], [], 0
    for cls in sorted({r.cls for r in rays}):
        rs = [r for r in rays if r.cls == cls]
        pts = np.array([(r.east_m, r.north_m) for r in rs], float).reshape(-1, 2)
        dirs = _direction(np.array([r.bearing_deg for r in rs], float)).reshape(-1, 2)
        alive = np.ones(len(rs), bool)
        while alive.sum() >= MIN_RAYS:
            idx = np.flatnonzero(alive)
            crossings = []
            for a_i, i in enumerate(idx):
                for j in idx[a_i + 1:]:
                    if rs[i].keyframe == rs[j].keyframe or np.hypot(*(pts[i] - pts[j])) < MIN_BASELINE_M:
                        continue
                    if abs(wrap_180(rs[i].bearing_deg - rs[j].bearing_deg)) < MIN_ANGLE_DEG:
                        continue
                    hit = _intersect(pts[i], dirs[i], pts[j], dirs[j])
                    if hit is None:
                        continue
                    x, t1, t2 = hit
                    if 1.0 < t1 < MAX_RANGE_M and 1.0 < t2 < MAX_RANGE_M:
                        crossings.append(x)
            if len(crossings) < MIN_RAYS - 1:
                break
            c = np.array(crossings)
            # the crossing with most others within CLUSTER_M (a k-d tree: several surveys give tens
            # of thousands of crossings, whose all-pairs distances would not fit in memory)
            near = cKDTree(c).query_ball_point(c, CLUSTER_M, return_length=True)
            best = c[int(np.argmax(near))]
            x = best
            members = idx
            for _ in range(3):                     # refine: the rays that pass the place, then their crossing
                rel = x[None, :] - pts[idx]
                rng = np.hypot(rel[:, 0], rel[:, 1])
                ahead = (rel * dirs[idx]).sum(axis=1) > 0
                pred = np.degrees(np.arctan2(rel[:, 0], rel[:, 1]))
                err = np.abs(wrap_180(pred - np.array([rs[i].bearing_deg for i in idx])))
                ok = ahead & (rng < MAX_RANGE_M) & (rng > 1.0) & (err < GATE_DEG)
                members = idx[ok]
                if len(members) < MIN_RAYS:
                    break
                refined = _least_squares(pts[members], dirs[members])
                if refined is None:
                    break
                x = refined
            views = {rs[i].keyframe for i in members}
            if len(members) < MIN_RAYS or len(views) < MIN_VIEWS:
                # the best place has too little support: nothing more of this class is mappable
                break
            look = np.degrees(np.arctan2(pts[members, 0] - x[0], pts[members, 1] - x[1]))   # landmark -> viewer
            span = float(np.ptp(np.unwrap(np.radians(look)))) * 180.0 / math.pi
            alive[members] = False
            if span < MIN_SPAN_DEG:
                continue                           # seen from one direction only: its place is poorly fixed
            rng = np.hypot(pts[members, 0] - x[0], pts[members, 1] - x[1])
            h_m = np.array([rs[i].box_h_px / rs[i].fy for i in members]) * rng
            w_m = np.array([rs[i].box_w_px / rs[i].fx for i in members]) * rng
            up = camera_height_m + np.array([(rs[i].cy - rs[i].v_center_px) / rs[i].fy for i in members]) * rng
            facing = float(np.degrees(np.arctan2(np.sin(np.radians(look)).mean(), np.cos(np.radians(look)).mean())))
            pred = np.degrees(np.arctan2(x[0] - pts[members, 0], x[1] - pts[members, 1]))
            res_deg = wrap_180(pred - np.array([rs[i].bearing_deg for i in members]))
            residual_px += list(np.array([rs[i].fx for i in members]) * np.tan(np.radians(res_deg)))
            used += len(members)
            ground = float(np.median(up)) < 0.3
            out.append({"id": next_id + len(out), "cls": cls, "east_m": round(float(x[0]), 3),
                        "north_m": round(float(x[1]), 3), "up_m": round(max(float(np.median(up)), 0.0), 3),
                        "width_m": round(float(np.median(w_m)), 3), "height_m": round(float(np.median(h_m)), 3),
                        "facing_deg": None if ground else round(facing % 360.0, 1),
                        "two_sided": bool(span > 150.0), "rays": int(len(members)), "views": len(views),
                        "span_deg": round(span, 1)})
    res = np.abs(np.array(residual_px, float))
    stats = {"rays": len(rays), "rays_used": used, "landmarks": len(out),
             "reprojection_px": {"mean": float(res.mean()) if len(res) else None,
                                 "p95": float(np.percentile(res, 95)) if len(res) else None}}
    return out, stats
