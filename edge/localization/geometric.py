"""The geometric localizer: position and heading from bearings (and sizes) of detected
landmarks whose positions are surveyed, by robust least squares. No training.

Frames: ENU metres from the map's datum; headings in degrees clockwise from true north. A
detection's bearing is the camera heading plus atan((u - cx) / fx) (u: the box centre's
column, px); a landmark of known height h_m seen h_px tall lies at depth fy * h_m / h_px
along the optical axis, so at horizontal range depth / cos(bearing offset). Ground markings
give bearings only. Data association tries every assignment of detections to map
landmarks of their class, keeps those the landmarks' faces allow (a one-sided sign is not
seen from behind) and picks the one of least robust cost.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..angles import wrap_180
from ..fusion.chi2 import chi2_quantile

ASSOCIATION_GATE_CHI2 = chi2_quantile(0.999, 2)     # where a prior allows a rival association


@dataclass(frozen=True)
class MapLandmark:
    id: int
    cls: str
    east_m: float
    north_m: float
    up_m: float
    width_m: float
    height_m: float
    facing_deg: float | None          # None: a ground marking
    two_sided: bool = False

    @property
    def ground(self) -> bool:
        return self.facing_deg is None

    def visible_from(self, east_m: float, north_m: float) -> bool:
        """Whether the face can be seen from a point (ground markings and two-sided signs:
        always; others: from the half-plane their face looks toward)."""
        if self.ground or self.two_sided:
            return True
        f = math.radians(self.facing_deg)
        return (east_m - self.east_m) * math.sin(f) + (north_m - self.north_m) * math.cos(f) > 0


def load_landmark_map(path) -> list[MapLandmark]:
    data = json.loads(Path(path).read_text())
    return [MapLandmark(int(l["id"]), l["cls"], float(l["east_m"]), float(l["north_m"]), float(l["up_m"]),
                        float(l["width_m"]), float(l["height_m"]), l.get("facing_deg"), bool(l.get("two_sided")))
            for l in data["landmarks"]]


@dataclass(frozen=True)
class Observation:
    """One detection: class, box centre column ``u`` (px) and box height (px)."""

    cls: str
    u_px: float
    height_px: float


@dataclass
class GeometricFix:
    east_m: float
    north_m: float
    heading_deg: float
    covariance: np.ndarray            # (3, 3): east, north (m), heading (deg)
    assignments: list[tuple[int, int]] = field(default_factory=list)   # (observation, landmark id)
    cost: float = 0.0
    used_compass: bool = False
    ambiguous: bool = False           # another place explains the view almost as well
    truncated: bool = False           # more associations than max_hypotheses: not all were tried

    @property
    def sigma_m(self) -> float:
        """The horizontal standard deviation (m): sqrt of the mean of the two position variances."""
        return math.sqrt(max(0.5 * (self.covariance[0, 0] + self.covariance[1, 1]), 0.0))


@dataclass
class GeometricConfig:
    fx: float = 228.5
    fy: float = 228.5
    cx: float = 160.0
    bearing_sigma_deg: float = 0.8
    log_range_sigma: float = 0.15
    compass_sigma_deg: float = 3.0
    huber: float = 2.0                 # normalised residual where the loss turns linear
    max_hypotheses: int = 4096
    missing_cost: float = 1.5          # per mapped landmark that should be in view but was not detected
    missing_range_m: float = 25.0      # ... within this range and 10 % inside the frame's edges
    width: int = 320
    ambiguity_margin: float = 2.0      # cost difference below which a distant rival makes the fix ambiguous

    @classmethod
    def from_intrinsics(cls, path, **kw) -> GeometricConfig:
        d = json.loads(Path(path).read_text())
        return cls(fx=float(d["fx"]), fy=float(d["fy"]), cx=float(d["cx"]), width=int(d["width"]), **kw)


def bearing_offset_deg(u_px: float, fx: float, cx: float) -> float:
    """Bearing of a pixel column relative to the optical axis (deg, clockwise positive)."""
    return math.degrees(math.atan2(u_px - cx, fx))


def _wrap(deg: float) -> float:
    """A scalar angle (deg) in [-180, 180): the solver's inner loop, without numpy's overhead."""
    return (deg + 180.0) % 360.0 - 180.0


def _residuals(x, obs, lms, offsets, ranges, cfg: GeometricConfig, compass_deg, prior=None):
    """Normalised residuals and their Jacobian with respect to (east, north, heading_deg)."""
    e, n, psi = x
    res, jac = [], []
    for o, lm, off, rng in zip(obs, lms, offsets, ranges):
        de, dn = lm.east_m - e, lm.north_m - n
        d2 = de * de + dn * dn
        d = math.sqrt(d2)
        pred = math.degrees(math.atan2(de, dn))
        s = cfg.bearing_sigma_deg
        res.append(_wrap(pred - psi - off) / s)
        k = 180.0 / math.pi / d2
        jac.append([-dn * k / s, de * k / s, -1.0 / s])
        if rng is not None:
            s = cfg.log_range_sigma
            res.append((math.log(d) - math.log(rng)) / s)
            jac.append([-de / d2 / s, -dn / d2 / s, 0.0])
    if compass_deg is not None:
        s = cfg.compass_sigma_deg
        res.append(_wrap(psi - compass_deg) / s)
        jac.append([0.0, 0.0, 1.0 / s])
    if prior is not None:
        pe, pn, ps = prior
        res += [(e - pe) / ps, (n - pn) / ps]
        jac += [[1.0 / ps, 0.0, 0.0], [0.0, 1.0 / ps, 0.0]]
    return np.array(res), np.array(jac)


def expected_in_view(x, landmarks: list[MapLandmark], cfg: GeometricConfig) -> list[MapLandmark]:
    """Mapped landmarks (not ground markings) that a camera at pose ``x`` should see: in
    range, facing it, and well inside the horizontal field of view."""
    e, n, psi = x
    half = math.degrees(math.atan2(0.4 * cfg.width, cfg.fx))
    out = []
    for lm in landmarks:
        if lm.ground or not lm.visible_from(e, n):
            continue
        d = math.hypot(lm.east_m - e, lm.north_m - n)
        if d > cfg.missing_range_m or d < 1.0:
            continue
        if abs(wrap_180(math.degrees(math.atan2(lm.east_m - e, lm.north_m - n)) - psi)) < half:
            out.append(lm)
    return out


def _huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _robust_cost(r: np.ndarray, k: float) -> float:
    a = np.abs(r)
    return float(np.sum(np.where(a <= k, 0.5 * a * a, k * (a - 0.5 * k))))


def _solve(x0, obs, lms, offsets, ranges, cfg, compass_deg, prior=None, iterations=25):
    x = np.array(x0, float)
    for _ in range(iterations):
        r, j = _residuals(x, obs, lms, offsets, ranges, cfg, compass_deg, prior)
        w = _huber_weights(r, cfg.huber)
        h = j.T @ (j * w[:, None]) + 1e-9 * np.eye(3)
        step = np.linalg.solve(h, -(j.T @ (w * r)))
        x = x + step
        x[2] = (x[2] + 360.0) % 360.0
        if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-4:
            break
    r, j = _residuals(x, obs, lms, offsets, ranges, cfg, compass_deg, prior)
    return x, r, j


def locate(observations: list[Observation], landmarks: list[MapLandmark], cfg: GeometricConfig | None = None,
           compass_deg: float | None = None, prior: tuple[float, float, float] | None = None,
           own_covariance: bool = False) -> GeometricFix | None:
    """The pose that best explains the observations, or None when they cannot fix it (no
    observation of a mapped class; one landmark without a compass). ``prior`` (east m, north m,
    sigma m), e.g. the filter's last position, weighs against distant look-alike places.

    ``own_covariance``: the prior and the compass only choose the association; the pose and its
    covariance are then solved again from the landmarks' rows alone (None where those cannot
    fix the pose: fewer than two distinct landmarks or three constraints), so the fix is
    independent of the prior and can be fused with it."""
    cfg = cfg or GeometricConfig()
    by_cls: dict[str, list[MapLandmark]] = {}
    for lm in landmarks:
        by_cls.setdefault(lm.cls, []).append(lm)
    obs = [o for o in observations if o.cls in by_cls and o.height_px > 0]
    if not obs:
        return None
    offsets = [bearing_offset_deg(o.u_px, cfg.fx, cfg.cx) for o in obs]
    solutions = []
    candidates = [by_cls[o.cls] for o in obs]
    truncated = False
    for k, combo in enumerate(itertools.product(*candidates)):
        if k >= cfg.max_hypotheses:
            truncated = True
            break
        if len({lm.id for lm in combo}) < len(combo):
            continue                                   # two detections, one landmark
        ranges = [None if lm.ground else cfg.fy * lm.height_m / o.height_px / math.cos(math.radians(off))
                  for o, lm, off in zip(obs, combo, offsets)]
        distinct = len({lm.id for lm in combo})
        constraints = len(combo) + sum(r is not None for r in ranges) + (compass_deg is not None) + \
            (2 if prior is not None else 0)
        if constraints < 3 or (distinct < 2 and compass_deg is None and prior is None):
            continue                                   # the pose would not be determined
        starts = [compass_deg] if compass_deg is not None else list(np.arange(0.0, 360.0, 45.0))
        for psi0 in starts:
            i0 = next((i for i, r in enumerate(ranges) if r is not None), 0)
            r0 = ranges[i0] if ranges[i0] is not None else 10.0
            b = math.radians(psi0 + offsets[i0])
            x0 = (combo[i0].east_m - r0 * math.sin(b), combo[i0].north_m - r0 * math.cos(b), psi0)
            x, r, j = _solve(x0, obs, combo, offsets, ranges, cfg, compass_deg, prior)
            if not all(lm.visible_from(x[0], x[1]) for lm in combo):
                continue
            used = {lm.id for lm in combo}
            missing = [lm for lm in expected_in_view(x, landmarks, cfg) if lm.id not in used]
            cost = _robust_cost(r, cfg.huber) + cfg.missing_cost * len(missing)
            own_rows = len(combo) + sum(rng is not None for rng in ranges)     # the landmarks' rows come first
            own_cost = _robust_cost(r[:own_rows], cfg.huber) + cfg.missing_cost * len(missing)
            solutions.append((cost, x, r, j, combo, ranges, own_cost))
    if not solutions:
        return None
    solutions.sort(key=lambda t: t[0])
    cost, x, r, j, combo, ranges, own_cost = solutions[0]
    rivals = [t for t in solutions[1:] if math.hypot(t[1][0] - x[0], t[1][1] - x[1]) > 5.0
              and t[0] - cost < cfg.ambiguity_margin]
    if own_covariance and (prior is not None or compass_deg is not None):
        # the landmarks must tell the association apart themselves: another place that the prior
        # allows and that they explain almost as well means the prior chose it
        def allowed(t):
            if prior is None:
                return True
            return (t[1][0] - prior[0]) ** 2 + (t[1][1] - prior[1]) ** 2 <= ASSOCIATION_GATE_CHI2 * prior[2] ** 2

        if any(math.hypot(t[1][0] - x[0], t[1][1] - x[1]) > 5.0 and t[6] - own_cost < cfg.ambiguity_margin
               and allowed(t) for t in solutions[1:]):
            return None
        rows = len(combo) + sum(rng is not None for rng in ranges)
        if len({lm.id for lm in combo}) < 2 or rows < 3:
            return None                                # the landmarks alone do not fix the pose
        x, r, j = _solve(x, obs, combo, offsets, ranges, cfg, None, None)
        if not all(lm.visible_from(x[0], x[1]) for lm in combo):
            return None
        compass_deg = None
        cost = _robust_cost(r, cfg.huber)
    w = _huber_weights(r, cfg.huber)
    try:
        cov = np.linalg.inv(j.T @ (j * w[:, None]))
    except np.linalg.LinAlgError:
        return None
    dof = max(len(r) - 3, 1)
    cov = cov * max(1.0, 2.0 * _robust_cost(r, cfg.huber) / dof)
    for rival in rivals:                     # widen to cover the places that explain the view as well
        d = np.array([rival[1][0] - x[0], rival[1][1] - x[1], wrap_180(rival[1][2] - x[2])])
        cov = cov + np.outer(d, d)
    if not np.all(np.isfinite(cov)) or np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() <= 0:
        return None                                    # not positive definite: the pose is not fixed
    return GeometricFix(float(x[0]), float(x[1]), float(x[2]), cov,
                        [(i, lm.id) for i, lm in enumerate(combo)], cost, compass_deg is not None, bool(rivals),
                        truncated)
