"""A hidden GPS jump as vision measured it: the disputed receiver's offsets from the filter (ENU m)
while vision fixes confirmed the filter, within one dispute. The loop asks whether a later fix
is still that jump (``Loop._still_the_jump``) before it re-anchors on the receiver."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

KEPT = 50          # the newest offsets kept (at 5 Hz, 10 s of vision)


@dataclass
class MeasuredJump:
    """Offsets (east, north m) of a receiver from the filter, each with its stated one-sigma (m),
    measured in the dispute begun at ``since`` (s, the loop's clock); ``newest_t`` the time of
    the newest (s); ``said``: the loop has said it withholds a re-anchor for it."""

    since: float
    newest_t: float = -math.inf
    said: bool = False
    offsets: deque = field(default_factory=lambda: deque(maxlen=KEPT))   # (dE, dN, sigma)

    def add(self, t: float, d_east_m: float, d_north_m: float, sigma_m: float) -> None:
        self.offsets.append((float(d_east_m), float(d_north_m), float(sigma_m)))
        self.newest_t = max(self.newest_t, float(t))

    @property
    def mean_m(self) -> tuple[float, float]:
        n = len(self.offsets)
        return (sum(o[0] for o in self.offsets) / n, sum(o[1] for o in self.offsets) / n)

    @property
    def magnitude_m(self) -> float:
        return math.hypot(*self.mean_m)

    @property
    def sigma_m(self) -> float:
        """One sigma (m, per axis) of where the jump lies: the stated sigma of its offsets and the
        scatter of the offsets about their mean (a multipath jump wanders by more than the
        receiver states), whichever is larger."""
        n = len(self.offsets)
        me, mn = self.mean_m
        stated = math.sqrt(sum(o[2] ** 2 for o in self.offsets) / n)
        scatter = math.sqrt(sum((o[0] - me) ** 2 + (o[1] - mn) ** 2 for o in self.offsets) / (2 * n)) if n > 1 else 0.0
        return max(stated, scatter)

    def explains(self, d_east_m: float, d_north_m: float, sigma_m: float, sigmas: float) -> bool:
        """Whether an offset (m, with its own one-sigma ``sigma_m``: the fix's and the filter's
        now) lies within ``sigmas`` combined sigmas of the jump: the receiver still that far
        from the filter, the same way."""
        me, mn = self.mean_m
        return math.hypot(d_east_m - me, d_north_m - mn) <= sigmas * math.hypot(self.sigma_m, sigma_m)
