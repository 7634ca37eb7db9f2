"""Models tied to each other, so a short one stops carrying the survey receiver's bias of its
few seconds.

COLMAP leaves a street in several models. Each is placed on its own keyframes' geotags
(:func:`.sfm.align_to_geotags`), so each keeps the receiver's slow bias averaged over the passes
and seconds it holds: a model of one 20 s pass is that pass's bias off (3 to 9 m in the
simulated three-survey map), one that holds three surveys of an area about 1 m. A keyframe of
one model localized against another model's points (PnP with RANSAC, the robot's own
:class:`edge.localization.structure.StructureLocalizer`) measures the offset between the two
placements. The horizontal shifts that agree best with those offsets and with each model's own
placement sigma are a linear least-squares problem (:func:`solve_shifts`); a short model then
moves onto the frame of the long ones it overlaps, and a model nothing overlaps keeps its place.

Frames: ENU metres of the map's datum; shifts are east and north only (the height comes from the
camera's mounting, the rotation from the compass and gravity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edge.angles import wrap_180
from edge.localization.structure import (SiftFeatures, StructureConfig, StructureLocalizer, StructureMap,
                                         distortion_terms)

MIN_SAMPLES = 3            # keyframe fixes a link between two models needs
MAX_SPREAD_M = 1.5         # their robust spread (1.4826 MAD per axis) may be at most this
MAX_OFFSET_M = 15.0        # a fix further than this from the keyframe's own placement is a wrong place
MAX_HEADING_DEG = 15.0     # both placements take the heading from the compass: they agree
LINK_SIGMA_FLOOR_M = 0.3   # a link's sigma per axis is at least this (a fix's own precision)


@dataclass
class PlacedModel:
    """One model on the map's frame: its keyframes (indices into the map's keyframe list), their
    placed centres and headings, its 3D points and which of them each keyframe sees."""

    rows: np.ndarray             # (n,) keyframe indices
    centres: np.ndarray          # (n, 3) ENU metres
    headings_deg: np.ndarray     # (n,) true, clockwise from north
    xyz: np.ndarray              # (p, 3) ENU metres
    descriptors: np.ndarray      # (p, 128) uint8
    track: np.ndarray            # (p,) observations per point
    seen: list[np.ndarray]       # per keyframe row: indices into this model's points
    sigma_m: float               # the placement's one-sigma per axis (the bias it keeps)

    def shifted(self, de: float, dn: float) -> PlacedModel:
        d = np.array([de, dn, 0.0])
        return PlacedModel(self.rows, self.centres + d, self.headings_deg, self.xyz + d, self.descriptors,
                           self.track, self.seen, self.sigma_m)


@dataclass(frozen=True)
class Link:
    """Model ``a``'s keyframes localized against model ``b``'s points: ``offset`` is the fix in
    b's placement minus the keyframe's own placement in a (median over ``n`` keyframes, east and
    north, m), so shifts c satisfy c_a - c_b = offset."""

    a: int
    b: int
    offset: tuple[float, float]
    sigma_m: float
    n: int


def averaged_bias_variance(sigma_m: float, tau_s: float, span_s: float) -> float:
    """Variance (m^2) of a first-order Gauss-Markov bias (``sigma_m``, time constant ``tau_s``)
    averaged over ``span_s`` seconds: sigma^2 * 2 (tau/T)^2 (T/tau - 1 + exp(-T/tau)); sigma^2
    at T = 0, about sigma^2 * 2 tau / T for T >> tau."""
    if span_s <= 1e-9 * tau_s:
        return sigma_m ** 2
    x = span_s / tau_s
    return sigma_m ** 2 * 2.0 * (x - 1.0 + math.exp(-x)) / (x * x)


def placement_sigma_m(sessions: np.ndarray, times_s: np.ndarray, bias_sigma_m: float, bias_tau_s: float) -> float:
    """One-sigma per axis of a model placed on geotags from the given sessions and times: each
    session's bias averaged over the span the model holds of it, sessions independent."""
    info = 0.0
    for s in np.unique(sessions):
        t = times_s[sessions == s]
        info += 1.0 / averaged_bias_variance(bias_sigma_m, bias_tau_s, float(t.max() - t.min()))
    return math.sqrt(1.0 / info) if info > 0 else bias_sigma_m


def solve_shifts(sigmas_m: np.ndarray, links: list[Link]) -> tuple[np.ndarray, np.ndarray]:
    """The horizontal shift of each model (east, north, m) and its posterior one-sigma per axis:
    least squares of each shift against zero (its placement sigma) and of c_a - c_b against each
    link's offset (its sigma). The two axes share the normal matrix."""
    m = len(sigmas_m)
    info = np.diag(1.0 / np.asarray(sigmas_m, float) ** 2)
    rhs = np.zeros((m, 2))
    for ln in links:
        w = 1.0 / ln.sigma_m ** 2
        info[ln.a, ln.a] += w
        info[ln.b, ln.b] += w
        info[ln.a, ln.b] -= w
        info[ln.b, ln.a] -= w
        d = np.asarray(ln.offset, float)
        rhs[ln.a] += w * d
        rhs[ln.b] -= w * d
    cov = np.linalg.inv(info)
    return cov @ rhs, np.sqrt(np.diag(cov))


def find_links(models: list[PlacedModel], images: list[np.ndarray], camera: dict, *, per_model: int = 30,
               radius_m: float = 15.0, nearest: int = 20, progress=print) -> list[Link]:
    """Links between models whose keyframes localize against each other's points; ``images``:
    the map's keyframes (grey, indexed like the models' rows)."""
    k = len(images)
    seen_by = [np.zeros(0, np.int64) for _ in range(k)]
    owner = np.full(k, -1)
    base, xyz, desc = 0, [], []
    for mi, md in enumerate(models):
        for r, s in zip(md.rows, md.seen, strict=True):
            seen_by[r] = np.asarray(s, np.int64) + base
            owner[r] = mi
        base += len(md.xyz)
        xyz.append(md.xyz)
        desc.append(md.descriptors)
    if len(models) < 2 or base == 0:
        return []
    centre = np.full((k, 3), np.nan)
    heading = np.full(k, np.nan)
    for md in models:
        centre[md.rows] = md.centres
        heading[md.rows] = md.headings_deg
    smap = StructureMap.from_lists(np.concatenate(xyz), np.concatenate(desc), seen_by, centre[:, 2],
                                   camera=camera if any(distortion_terms(camera)) else None)
    cfg = StructureConfig()
    loc = StructureLocalizer(smap, camera, cfg)
    sift = SiftFeatures(cfg.features)
    samples: dict[tuple[int, int], list[np.ndarray]] = {}
    for mi, md in enumerate(models):
        theirs = (owner >= 0) & (owner != mi)          # keyframes of the other models
        others = np.flatnonzero(theirs)
        if not len(others):
            continue
        # the keyframes nearest another model's first: where the two overlap
        gap = np.array([np.hypot(centre[others, 0] - centre[r, 0], centre[others, 1] - centre[r, 1]).min()
                        for r in md.rows])
        queries = md.rows[np.argsort(gap, kind="stable")[:per_model]]
        for q in queries:
            near = np.flatnonzero(theirs & (np.hypot(centre[:, 0] - centre[q, 0], centre[:, 1] - centre[q, 1]) <= radius_m)
                                  & (np.abs(wrap_180(heading - heading[q])) <= 60.0))
            if not len(near):
                continue
            pts, d, _, _ = sift.detect(images[q])
            for other in np.unique(owner[near]):
                cand = near[owner[near] == other]
                cand = cand[np.argsort(np.hypot(centre[cand, 0] - centre[q, 0], centre[cand, 1] - centre[q, 1]))][:nearest]
                fix = loc.solve(pts, d, cand)
                if fix is None:
                    continue
                off = np.array([fix.east_m - centre[q, 0], fix.north_m - centre[q, 1]])
                if np.hypot(*off) > MAX_OFFSET_M or abs(wrap_180(fix.heading_deg - heading[q])) > MAX_HEADING_DEG:
                    continue
                samples.setdefault((mi, int(other)), []).append(off)
        if progress and ((mi + 1) % 10 == 0 or mi + 1 == len(models)):
            progress(f"  tying models: {mi + 1}/{len(models)} localized against their neighbours")
    links = []
    for (a, b), offs in sorted(samples.items()):
        if len(offs) < MIN_SAMPLES:
            continue
        o = np.array(offs)
        med = np.median(o, axis=0)
        spread = 1.4826 * np.median(np.abs(o - med), axis=0)
        if float(spread.max()) > MAX_SPREAD_M:
            continue
        sigma = max(float(spread.max()) / math.sqrt(len(o)), LINK_SIGMA_FLOOR_M)
        links.append(Link(a, b, (float(med[0]), float(med[1])), sigma, len(o)))
    return links
