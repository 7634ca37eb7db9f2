"""Chip faults at the register level, for the emulators (bus faults are ``bus.fail_*``).

Each fault holds between ``t0`` and ``t1`` (seconds, the emulator's clock) and acts on the
chip's own measurements, so the driver meets it through the same registers as on a robot:

* ``freeze``: measurements go on (HMC5883L RDY, QMC5883L DRDY behave as usual) but the
  output registers keep their last value: the driver reads the same triple again and again;
* ``stop``: the chip stops measuring (HMC5883L: RDY stays set in continuous mode, so the
  driver keeps reading the old data; QMC5883L: DRDY never comes, reads time out);
* ``counts``: the output registers read the given raw values on the axes named (None: as
  measured), e.g. ``(32767, None, None)``: a corrupted register the chip could never give,
  or ``(-4096, None, None)``: an HMC5883L overflow code;
* ``nack``: the chip stops answering on the bus (every transaction to it fails with
  ``EREMOTEIO``, as a chip that lost power or its wiring).

``parse_fault`` reads the one-line form used by configuration and tools:
``KIND@T0[-T1][:x=V,y=V,z=V]``, e.g. ``freeze@15``, ``nack@15-20``, ``counts@5:x=32767``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

FREEZE, STOP, COUNTS, NACK = "freeze", "stop", "counts", "nack"
KINDS = (FREEZE, STOP, COUNTS, NACK)


@dataclass(frozen=True)
class RegisterFault:
    kind: str
    t0: float = 0.0
    t1: float = math.inf
    counts: tuple[int | None, int | None, int | None] = (None, None, None)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown chip fault {self.kind!r}; choose one of {', '.join(KINDS)}")
        if not self.t0 <= self.t1:
            raise ValueError(f"chip fault {self.kind}: it ends ({self.t1}) before it begins ({self.t0})")

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t1

    def apply(self, counts) -> list[int]:
        """The counts as the registers will hold them (``counts`` faults)."""
        return [int(c) if forced is None else int(forced) for c, forced in zip(counts, self.counts)]


def freeze(t0: float = 0.0, t1: float = math.inf) -> RegisterFault:
    return RegisterFault(FREEZE, t0, t1)


def stop(t0: float = 0.0, t1: float = math.inf) -> RegisterFault:
    return RegisterFault(STOP, t0, t1)


def force_counts(x: int | None = None, y: int | None = None, z: int | None = None, t0: float = 0.0,
                 t1: float = math.inf) -> RegisterFault:
    return RegisterFault(COUNTS, t0, t1, (x, y, z))


def nack(t0: float = 0.0, t1: float = math.inf) -> RegisterFault:
    return RegisterFault(NACK, t0, t1)


def parse_fault(spec: str, t_offset: float = 0.0) -> RegisterFault:
    """``KIND@T0[-T1][:x=V,y=V,z=V]`` (seconds after ``t_offset``, the emulator's clock at the
    start) as a fault; ValueError naming the problem."""
    head, _, values = spec.strip().partition(":")
    kind, at, window = head.partition("@")
    if kind not in KINDS or not at:
        raise ValueError(f"chip fault {spec!r}: expected KIND@T0[-T1][:x=V,...] with KIND one of {', '.join(KINDS)}")
    t0_text, _, t1_text = window.partition("-")
    try:
        t0 = float(t0_text)
        t1 = float(t1_text) if t1_text else math.inf
    except ValueError:
        raise ValueError(f"chip fault {spec!r}: the times are seconds, e.g. freeze@15 or freeze@15-20") from None
    if not (math.isfinite(t0) and t0 >= 0 and t1 >= t0):
        raise ValueError(f"chip fault {spec!r}: expected 0 <= T0 <= T1")
    counts: dict[str, int] = {}
    for item in filter(None, values.split(",")):
        axis, _, value = item.partition("=")
        if axis not in ("x", "y", "z") or not re.fullmatch(r"-?[0-9]{1,6}", value):
            raise ValueError(f"chip fault {spec!r}: forced counts are x=V, y=V or z=V (whole numbers)")
        counts[axis] = int(value)
    if (kind == COUNTS) != bool(counts):
        raise ValueError(f"chip fault {spec!r}: forced counts go with {COUNTS} (and only with it)")
    return RegisterFault(kind, t_offset + t0, t_offset + t1, tuple(counts.get(a) for a in "xyz"))
