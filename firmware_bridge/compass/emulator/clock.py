"""A virtual clock shared by an emulated chip and the driver reading it.

``sleep`` advances time instantly, so a replay of minutes of recorded data through the
chip's real timing (output period, ready polling, retry delays) runs in moments.
"""

from __future__ import annotations


class VirtualClock:
    def __init__(self, start_s: float = 0.0):
        self._now = float(start_s)

    def now(self) -> float:
        return self._now

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._now += seconds

    __call__ = now
