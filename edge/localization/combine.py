"""How the suite combines its members' fixes with the mapped landmarks: the fusion policy,
apart from the members and their stages (:mod:`.suite`). Pure functions of the observations,
the map, the solver's settings and the fixes at hand.

Frames: ENU metres of the suite's datum; headings true, degrees clockwise from north; sigmas
one per horizontal axis.

- :func:`with_prior` (methods ``edge`` and ``edge_compass``): the geometric solve with a prior
  (the place fix, else the edge CNN's) and a heading measurement (the compass, else the
  prior's); the prior where the geometry fails or disagrees. A single-image method: the prior
  enters the solve, and the result is a fused estimate, not a measurement to fuse again.
- :func:`landmarks_alone` (method ``landmarks``, what the loop fuses): the prior chooses the
  association; the pose and its covariance come from the landmarks' rows alone, vetoed where
  they put the pose outside the prior's gate; nothing where the landmarks cannot fix the pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..angles import wrap_180
from .geometric import GeometricConfig, MapLandmark, Observation, locate


@dataclass(frozen=True)
class Pose:
    """A fix in the suite's frame: position (m), true heading (deg), their sigmas; ``support``:
    the place recognizer's inliers (0 for other sources)."""

    east_m: float
    north_m: float
    heading_deg: float
    sigma_m: float
    sigma_heading_deg: float
    support: int = 0


@dataclass(frozen=True)
class CombineSettings:
    """The suite file's ``fusion`` and ``geometric`` factors."""

    gate_chi2: float = 13.8                 # a fix this far (chi-square, 2 dof) from its prior is refused
    prior_floor_m: float = 3.0
    prior_inflation: float = 1.5
    heading_floor_deg: float = 2.0
    compass_sigma_deg: float = 2.0
    strong_support: int = 20                # place inliers above which its fix is a strong prior
    free_cost_per_obs: float = 2.0
    fused_factors: tuple = (("edge", (1.0, 1.0)), ("edge_compass", (1.0, 1.0)))   # (position, heading)
    geometric_factors: tuple[float, float] = (1.0, 1.0)

    @classmethod
    def from_suite(cls, suite: dict) -> CombineSettings:
        f, geo = suite["fusion"], suite["geometric"]
        return cls(float(f.get("gate_chi2", 13.8)), float(f.get("prior_floor_m", 3.0)),
                   float(f.get("prior_inflation", 1.5)), float(f.get("heading_floor_deg", 2.0)),
                   float(f.get("compass_sigma_deg", 2.0)), int(f.get("strong_support", 20)),
                   float(f.get("free_cost_per_obs", 2.0)),
                   tuple((m, (float(f.get(m, {}).get("position_factor", 1.0)),
                              float(f.get(m, {}).get("heading_factor", 1.0)))) for m in ("edge", "edge_compass")),
                   (float(geo.get("position_factor", 1.0)), float(geo.get("heading_factor", 1.0))))

    def factors(self, method: str) -> tuple[float, float]:
        return dict(self.fused_factors)[method]


def fuse_headings(headings_deg, sigmas_deg) -> tuple[float, float]:
    """Inverse-variance fusion of headings (degrees): (heading, sigma)."""
    s = np.asarray(sigmas_deg, np.float64)
    w = 1.0 / np.maximum(s, 1e-6) ** 2
    a = np.radians(np.asarray(headings_deg, np.float64))
    mean = float(np.degrees(np.arctan2((w * np.sin(a)).sum(), (w * np.cos(a)).sum())) % 360.0)
    return mean, float(1.0 / math.sqrt(w.sum()))


def _heading_sigma(fix) -> float:
    return math.sqrt(fix.covariance[2, 2])


def with_prior(method: str, obs: list[Observation], landmarks: list[MapLandmark], geo: GeometricConfig,
               s: CombineSettings, prior: Pose, source: str, compass_true_deg: float | None
               ) -> tuple[Pose, str] | None:
    """The ``edge``/``edge_compass`` fix and its source (``geometric+<source>``, ``geometric``
    or the prior's own source)."""
    k_pos, k_head = s.factors(method)
    if compass_true_deg is not None:
        hint, hint_sigma = compass_true_deg, s.compass_sigma_deg
    else:
        hint, hint_sigma = prior.heading_deg, max(prior.sigma_heading_deg, s.heading_floor_deg)
    prior_sigma = max(prior.sigma_m * s.prior_inflation, s.prior_floor_m)
    cfg = replace(geo, compass_sigma_deg=hint_sigma)
    g = locate(obs, landmarks, cfg, compass_deg=hint, prior=(prior.east_m, prior.north_m, prior_sigma)) \
        if obs else None
    if g is not None:
        # the geometric fix must lie where the prior allows (its own sigma only: a wide,
        # ambiguous geometric covariance must not open the gate)
        d2 = ((g.east_m - prior.east_m) ** 2 + (g.north_m - prior.north_m) ** 2) / prior_sigma ** 2
        if d2 <= s.gate_chi2 and not g.ambiguous:
            h, sh = g.heading_deg, _heading_sigma(g)
            if compass_true_deg is not None and abs(wrap_180(h - hint)) > 3.0 * hint_sigma:
                h, sh = hint, hint_sigma     # the compass disagrees with the geometry: trust the compass
            return Pose(g.east_m, g.north_m, h, g.sigma_m * k_pos, sh * k_head), "geometric+" + source
    # a weak prior (the edge CNN, or a place few matches support) that the landmarks
    # contradict: the landmarks alone, where they fix the pose unambiguously
    weak = source != "place" or prior.support < s.strong_support
    if weak and obs and len({o.cls for o in obs}) >= 2:
        free = locate(obs, landmarks, cfg, compass_deg=hint if compass_true_deg is not None else None)
        if free is not None and not free.ambiguous and free.cost <= s.free_cost_per_obs * len(obs):
            return Pose(free.east_m, free.north_m, free.heading_deg, free.sigma_m * k_pos,
                        _heading_sigma(free) * k_head), "geometric"
    if compass_true_deg is not None:
        h, sh = fuse_headings([prior.heading_deg, hint], [prior.sigma_heading_deg, hint_sigma])
    else:
        h, sh = prior.heading_deg, prior.sigma_heading_deg
    return Pose(prior.east_m, prior.north_m, h, prior.sigma_m, sh), source


def landmarks_alone(obs: list[Observation], landmarks: list[MapLandmark], geo: GeometricConfig,
                    s: CombineSettings, hint: Pose) -> Pose | None:
    """The pose the landmarks alone fix, associated with ``hint``; None where they cannot fix
    it, the association is ambiguous, or they put it outside the hint's gate (a veto, never a
    pull: the pose and its covariance hold no row of the hint)."""
    sigma = max(hint.sigma_m * s.prior_inflation, s.prior_floor_m)
    sigma_h = max(hint.sigma_heading_deg, s.heading_floor_deg)
    cfg = replace(geo, compass_sigma_deg=sigma_h)
    g = locate(obs, landmarks, cfg, compass_deg=hint.heading_deg, prior=(hint.east_m, hint.north_m, sigma),
               own_covariance=True)
    if g is None or g.ambiguous:
        return None
    # a pose the landmarks fix elsewhere (a poorly conditioned pair, a mirror solution) is no fix;
    # the hint's sigma only: a wide covariance of the fix must not open the gate
    d2 = ((g.east_m - hint.east_m) ** 2 + (g.north_m - hint.north_m) ** 2) / sigma ** 2
    dh = abs(wrap_180(g.heading_deg - hint.heading_deg)) / math.hypot(sigma_h, _heading_sigma(g))
    if d2 > s.gate_chi2 or dh > 3.3:
        return None
    k_pos, k_head = s.geometric_factors
    return Pose(g.east_m, g.north_m, g.heading_deg, g.sigma_m * k_pos, _heading_sigma(g) * k_head)
