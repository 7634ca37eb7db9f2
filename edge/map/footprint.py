"""A map's footprint: where its survey saw. The keyframe positions (ENU metres of the map's
datum) each cover a disc of ``radius_m``; a position is on the map when it lies within that
radius (plus a margin) of some keyframe. Vision may only fix a position the footprint covers:
off it, the map has nothing to say, and a match there is a look-alike."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_RADIUS_M = 15.0


@dataclass(frozen=True)
class Footprint:
    points_en: np.ndarray        # (k, 2) keyframe east, north (m)
    radius_m: float = DEFAULT_RADIUS_M

    def __post_init__(self):
        pts = np.asarray(self.points_en, float).reshape(-1, 2)
        if not len(pts) or not np.all(np.isfinite(pts)):
            raise ValueError("a footprint needs at least one finite keyframe position")
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"footprint radius {self.radius_m} m must be positive")
        object.__setattr__(self, "points_en", pts)

    def distance_m(self, east_m: float, north_m: float) -> float:
        """Metres from the footprint's edge (0 or less: inside); inf for a non-finite position."""
        if not (math.isfinite(east_m) and math.isfinite(north_m)):
            return math.inf
        d2 = (self.points_en[:, 0] - east_m) ** 2 + (self.points_en[:, 1] - north_m) ** 2
        return float(math.sqrt(float(d2.min())) - self.radius_m)

    def contains(self, east_m: float, north_m: float, margin_m: float = 0.0) -> bool:
        return self.distance_m(east_m, north_m) <= margin_m

    @property
    def bounds_en(self) -> tuple[float, float, float, float]:
        """(east min, north min, east max, north max) of the covered area (m)."""
        lo, hi = self.points_en.min(axis=0) - self.radius_m, self.points_en.max(axis=0) + self.radius_m
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def area_m2(self, cell_m: float = 1.0) -> float:
        """The covered area, counted on a grid of ``cell_m`` cells (m^2)."""
        e0, n0, e1, n1 = self.bounds_en
        ge, gn = np.meshgrid(np.arange(e0, e1, cell_m) + cell_m / 2, np.arange(n0, n1, cell_m) + cell_m / 2)
        cells = np.stack([ge.ravel(), gn.ravel()], axis=1)
        inside = np.zeros(len(cells), bool)
        for chunk in np.array_split(self.points_en, max(1, len(self.points_en) // 256)):
            d2 = ((cells[:, None, :] - chunk[None, :, :]) ** 2).sum(axis=2)
            inside |= (d2 <= self.radius_m ** 2).any(axis=1)
        return float(inside.sum() * cell_m ** 2)

    def to_json(self) -> dict:
        return {"radius_m": self.radius_m, "frame": "ENU metres of the map's datum",
                "keyframes_en": [[round(float(e), 3), round(float(n), 3)] for e, n in self.points_en]}

    @classmethod
    def from_json(cls, d: dict) -> Footprint:
        return cls(np.asarray(d["keyframes_en"], float), float(d.get("radius_m", DEFAULT_RADIUS_M)))
