"""Compass health: ok, disturbed, frozen, stale or absent.

The data first (times in seconds on the loop's clock):
- ``absent``: no reading at all within ``stale_s`` of the monitor's start (the loop's first
  event): a chip that never answered is never "ok";
- ``stale``: no reading for ``stale_s`` (at least three of the chip's output periods);
- ``frozen``: ``frozen_samples`` readings in a row identical to the last bit (heading and
  field): the chip's output registers stopped updating. A real HMC5883L repeats its raw triple
  in about 3 % of consecutive samples and at most 3 times running (26 recordings, 139,406
  samples), so 20 never flags a live chip and catches a freeze within 0.3 s at 75 Hz.
Each of these is entered at once (at the loop's next tick for stale and absent: within one
output period after ``stale_s``) and left after ``recover_s`` of fresh, changing readings
without a gap.

Then the field, near metal: two signs of a disturbed field, both cheap: the field's magnitude
leaves its normal value (the earth's field does not change over a drive; steel nearby adds to
it), and the compass's headings keep failing the filter's gate while the filter's own heading
is well known (GPS course, vision). Disturbed is entered at once and left only after
``recover_s`` of normal magnitude and consistent headings, the GPS monitor's hysteresis,
simpler. A data fault outranks the field's verdict in the published state; only ``ok`` is
trusted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .gps_health import Transition

OK, DISTURBED, FROZEN, STALE, ABSENT = "ok", "disturbed", "frozen", "stale", "absent"
DATA_FAULTS = (FROZEN, STALE, ABSENT)


@dataclass
class CompassHealthConfig:
    field_tolerance: float = 0.12     # |B| / normal - 1 beyond this: disturbed
    gate_window: int = 10             # heading updates looked at
    gate_fail_disturbed: int = 4      # failed gates among them that make it disturbed
    recover_s: float = 2.0
    reference_samples: int = 50       # samples whose median magnitude is the normal field
    stale_s: float = 1.0              # no reading for this long (at least 3 output periods): stale;
                                      # none since the start: absent
    frozen_samples: int = 20          # this many identical readings in a row: frozen


@dataclass
class CompassHealth:
    config: CompassHealthConfig = field(default_factory=CompassHealthConfig)
    period_s: float = 0.0             # the chip's output period (s): stale never before 3 of them

    def __post_init__(self):
        self.state = OK                    # published: a data fault, else the field's verdict
        self.verdict = OK                  # the field's and the gate's: ok or disturbed
        self.fault: str | None = None      # frozen, stale or absent
        self.transitions: list[Transition] = []
        self.reference_ut: float | None = None
        self.readings = 0
        self._first: list[float] = []
        self._gates: deque = deque(maxlen=self.config.gate_window)
        self._good_since: float | None = None
        self._t0: float | None = None
        self._last_t: float | None = None
        self._last_key: tuple | None = None
        self._same = 0
        self._fresh_since: float | None = None

    @property
    def stale_after_s(self) -> float:
        return max(self.config.stale_s, 3.0 * self.period_s)

    # -- the data ------------------------------------------------------------------------
    def start(self, t: float) -> None:
        """The loop's first event: ``absent`` counts from here."""
        if self._t0 is None:
            self._t0 = t

    def reading(self, t: float, magnetic_deg: float, field_ut: float | None) -> str:
        """Every reading, before anything else looks at it: freshness and frozen registers."""
        self.start(t)
        c = self.config
        key = (magnetic_deg, field_ut)
        self._same = self._same + 1 if key == self._last_key else 1
        self._last_key = key
        gap = None if self._last_t is None else t - self._last_t
        self._last_t = t
        self.readings += 1
        if self._same >= c.frozen_samples:
            self._fresh_since = None
            if self.fault != FROZEN:
                self.fault = FROZEN
                self._publish(t, f"{self._same} identical readings in a row: the chip's registers are frozen")
            return self.state
        if self.fault is None:
            return self.state
        if self._fresh_since is None or (gap is not None and gap > self.stale_after_s):
            self._fresh_since = t
        if t - self._fresh_since >= c.recover_s:
            self.fault = None
            self._publish(t, f"fresh readings for {t - self._fresh_since:.1f} s")
            self._fresh_since = None
        return self.state

    def tick(self, t: float) -> str:
        """Called without a reading (each output epoch): stale or absent after ``stale_s``."""
        self.start(t)
        limit = self.stale_after_s
        if self._last_t is None:
            if t - self._t0 > limit and self.fault != ABSENT:
                self.fault = ABSENT
                self._publish(t, f"no compass reading in the {t - self._t0:.1f} s since the start")
        elif t - self._last_t > limit and self.fault not in (STALE, ABSENT):
            self.fault = STALE
            self._fresh_since = None
            self._publish(t, f"no compass reading for {t - self._last_t:.1f} s")
        return self.state

    # -- the field -----------------------------------------------------------------------
    def field(self, t: float, magnetic_ut: float) -> str:
        """One sample's field magnitude (uT, calibrated or raw: only its ratio to normal counts)."""
        c = self.config
        if self.fault == FROZEN:
            return self.state                 # a frozen register says nothing of the field
        if self.reference_ut is None:
            self._first.append(magnetic_ut)
            if len(self._first) >= c.reference_samples:
                self.reference_ut = float(np.median(self._first))
            return self.state
        deviation = abs(magnetic_ut / self.reference_ut - 1.0)
        if deviation > c.field_tolerance:
            return self._move(t, DISTURBED, f"field {100 * deviation:.0f} % from normal")
        return self._move(t, OK, "normal field")

    def gate(self, t: float, failed: bool) -> str:
        """Whether the filter's gate refused a heading update (taken only while the filter's
        heading is well known)."""
        self._gates.append(bool(failed))
        if failed and self.verdict == DISTURBED:
            self._good_since = None
        fails = sum(self._gates)
        if fails >= self.config.gate_fail_disturbed:
            self._gates.clear()
            return self._move(t, DISTURBED, f"{fails} headings failed the filter's gate")
        return self.state

    def _move(self, t: float, verdict: str, reason: str) -> str:
        if verdict == DISTURBED:
            self._good_since = None
            if self.verdict != DISTURBED:
                self.verdict = DISTURBED
                self._publish(t, reason)
            return self.state
        if self.verdict == OK:
            return self.state
        if self._good_since is None:
            self._good_since = t
        if t - self._good_since >= self.config.recover_s:
            self.verdict = OK
            self._publish(t, f"{reason} for {t - self._good_since:.1f} s")
            self._good_since = None
        return self.state

    def _publish(self, t: float, reason: str) -> None:
        new = self.fault or self.verdict
        if new != self.state:
            self.transitions.append(Transition(t, self.state, new, reason))
            self.state = new

    @property
    def trusted(self) -> bool:
        return self.state == OK
