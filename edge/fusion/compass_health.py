"""Compass health near metal: ok or disturbed.

Two signs of a disturbed field, both cheap: the field's magnitude leaves its normal value
(the earth's field does not change over a drive; steel nearby adds to it), and the compass's
headings keep failing the filter's gate while the filter's own heading is well known (GPS
course, vision). Disturbed is entered at once and left only after ``recover_s`` of normal
magnitude and consistent headings, the GPS monitor's hysteresis, simpler.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .gps_health import Transition

OK, DISTURBED = "ok", "disturbed"


@dataclass
class CompassHealthConfig:
    field_tolerance: float = 0.12     # |B| / normal - 1 beyond this: disturbed
    gate_window: int = 10             # heading updates looked at
    gate_fail_disturbed: int = 4      # failed gates among them that make it disturbed
    recover_s: float = 2.0
    reference_samples: int = 50       # samples whose median magnitude is the normal field


@dataclass
class CompassHealth:
    config: CompassHealthConfig = field(default_factory=CompassHealthConfig)

    def __post_init__(self):
        self.state = OK
        self.transitions: list[Transition] = []
        self.reference_ut: float | None = None
        self._first: list[float] = []
        self._gates: deque = deque(maxlen=self.config.gate_window)
        self._good_since: float | None = None

    def field(self, t: float, magnitude_ut: float) -> str:
        """One sample's field magnitude (uT, calibrated or raw: only its ratio to normal counts)."""
        c = self.config
        if self.reference_ut is None:
            self._first.append(magnitude_ut)
            if len(self._first) >= c.reference_samples:
                self.reference_ut = float(np.median(self._first))
            return self.state
        deviation = abs(magnitude_ut / self.reference_ut - 1.0)
        if deviation > c.field_tolerance:
            return self._move(t, DISTURBED, f"field {100 * deviation:.0f} % from normal")
        return self._move(t, OK, "normal field")

    def gate(self, t: float, failed: bool) -> str:
        """Whether the filter's gate refused a heading update (taken only while the filter's
        heading is well known)."""
        self._gates.append(bool(failed))
        if failed and self.state == DISTURBED:
            self._good_since = None
        fails = sum(self._gates)
        if fails >= self.config.gate_fail_disturbed:
            self._gates.clear()
            return self._move(t, DISTURBED, f"{fails} headings failed the filter's gate")
        return self.state

    def _move(self, t: float, verdict: str, reason: str) -> str:
        if verdict == DISTURBED:
            self._good_since = None
            if self.state != DISTURBED:
                self.transitions.append(Transition(t, self.state, DISTURBED, reason))
                self.state = DISTURBED
            return self.state
        if self.state == OK:
            return self.state
        if self._good_since is None:
            self._good_since = t
        if t - self._good_since >= self.config.recover_s:
            self.transitions.append(Transition(t, self.state, OK, f"{reason} for {t - self._good_since:.1f} s"))
            self.state = OK
            self._good_since = None
        return self.state

    @property
    def trusted(self) -> bool:
        return self.state == OK
