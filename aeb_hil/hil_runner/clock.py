"""The three clocks of a run: simulated (inprocess, lockstep) and monotonic (realtime).

Nodes never read the wall clock inside their logic; they are handed one of these. In the
simulated modes time advances only when the plant (the time master) steps it, in whole
milliseconds (``step``), so every mode that shares those steps computes the same numbers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

PLANT_STEP_S = 0.001  # plant integration step (1 kHz), the unit of HIL_Tick.Step


class Clock(Protocol):
    def now_s(self) -> float: ...


@dataclass
class SimClock:
    """Simulated time in integer plant steps; advanced by its owner only."""

    step: int = 0
    step_s: float = PLANT_STEP_S

    def now_s(self) -> float:
        return self.step * self.step_s

    def set_step(self, step: int) -> None:
        self.step = step


@dataclass
class MonotonicClock:
    """Seconds since construction on the OS monotonic clock (realtime mode)."""

    _origin: float = field(default_factory=time.monotonic)

    def now_s(self) -> float:
        return time.monotonic() - self._origin

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``t_s``; the last half millisecond is spent spinning for precision."""
        while True:
            remaining = t_s - self.now_s()
            if remaining <= 0:
                return
            if remaining > 0.0015:
                time.sleep(remaining - 0.001)
            elif remaining > 0.0002:
                time.sleep(0)
