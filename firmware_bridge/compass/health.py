"""Health of a bus device: bus errors are retried, counted and reported, never raised.

States:
  ``ok``        the last read succeeded at the first attempt
  ``degraded``  the last read succeeded, but only after retries
  ``failed``    the last read failed after every retry
  ``offline``   ``offline_after`` reads in a row have failed; each later read first
                re-identifies and re-configures the chip
  ``absent``    the chip never answered its identification
  ``invalid``   the last sample was refused: counts the chip cannot give (HMC5883L overflow
                code -4096 or outside -2048..2047, QMC5883L OVL flag or saturated at the
                int16 limits); counted in ``refused_samples``
  ``frozen``    the last ``frozen_after`` samples were identical raw triples: the output
                registers stopped updating; counted in ``frozen_samples``
"""

from __future__ import annotations

from dataclasses import dataclass

OK = "ok"
DEGRADED = "degraded"
FAILED = "failed"
OFFLINE = "offline"
ABSENT = "absent"
INVALID = "invalid"
FROZEN = "frozen"


class BusError(Exception):
    """A bus transaction failed after every retry."""


@dataclass
class Health:
    state: str = ABSENT
    consecutive_failures: int = 0
    total_retries: int = 0
    total_failures: int = 0
    recoveries: int = 0
    refused_samples: int = 0          # samples with impossible counts (returned marked ``overflow``)
    frozen_samples: int = 0           # samples read while the registers were frozen
    last_error: str | None = None
    since_t: float | None = None  # driver clock when the state last changed

    @property
    def healthy(self) -> bool:
        return self.state in (OK, DEGRADED)

    def set(self, state: str, t: float) -> None:
        if state != self.state:
            self.state = state
            self.since_t = t

    def to_json(self) -> dict:
        return dict(self.__dict__)
