"""Time of the bench: integer nanoseconds, integer plant steps, and the three clocks.

Nodes keep time as integer nanoseconds (as opendbc does): an input is stale after an integer
timeout, a step is an integer, and no comparison needs a float slack. The plant integrates in
steps of :data:`STEP_NS` (1 ms, the unit of ``HIL_Tick.Step`` in ``hil.dbc``). The float
seconds that the pure logic and the physics see come from :func:`ns_to_s`, which gives exactly
``k * STEP_S`` at step ``k``: the value every mode has always used.

Clocks: in the simulated modes time is the plant's step ``k`` (``k * STEP_NS``), handed to the
nodes by the stepped loop (:mod:`aeb_hil.bus.engine`) and the lockstep protocol; in realtime it
is a :class:`MonotonicClock`. Nodes never read the wall clock inside their logic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

STEP_NS = 1_000_000  # plant integration step (1 kHz), the unit of HIL_Tick.Step (ms)
STEP_S = STEP_NS / 1e9
NS_PER_S = 1_000_000_000
NS_PER_MS = 1_000_000
SPIN_NS = 1_000_000  # sleep_until: the last millisecond is spent yielding, not sleeping


def ns_to_s(t_ns: int) -> float:
    """Float seconds of an integer time: ``k * STEP_S`` for a whole step ``k`` (bit for bit)."""
    steps, rest = divmod(t_ns, STEP_NS)
    return steps * STEP_S + rest * 1e-9 if rest else steps * STEP_S


def ms_to_steps(period_ms: float) -> int:
    """A DBC period (``GenMsgCycleTime``, ms) in plant steps; it must be a whole number of them."""
    steps = round(period_ms * NS_PER_MS / STEP_NS)
    if steps < 1 or steps * STEP_NS != round(period_ms * NS_PER_MS):
        raise ValueError(f"period {period_ms:g} ms is not a whole number of {STEP_NS} ns steps")
    return steps


class Clock(Protocol):
    def now_ns(self) -> int: ...


@dataclass
class MonotonicClock:
    """Nanoseconds since construction on the OS monotonic clock (realtime mode)."""

    _origin_ns: int = field(default_factory=time.monotonic_ns)

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._origin_ns

    def sleep_until_ns(self, t_ns: int) -> None:
        """Sleep until ``t_ns``: coarse sleep first, the last millisecond yielding the CPU."""
        while True:
            remaining = t_ns - self.now_ns()
            if remaining <= 0:
                return
            if remaining > SPIN_NS + SPIN_NS // 2:
                time.sleep((remaining - SPIN_NS) / NS_PER_S)
            elif remaining > SPIN_NS // 5:
                time.sleep(0)
