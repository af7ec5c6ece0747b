"""Who owns the cycle: one stepped loop for inprocess and lockstep, and realtime pacing.

:func:`run_stepped` is the only loop that advances simulated time. Per plant step ``k``:

1. the master (the plant) has put the frames due at ``k`` on the bus (``publish``);
2. if lockstep work is due at ``k`` (``Schedule.tick_due``), the exchange runs: in the
   inprocess mode :class:`InProcessExchange` hands the ECU what it received and ticks it, then
   lets the plant read the ECU's answer; in lockstep
   :meth:`aeb_hil.bus.lockstep.LockstepMaster.exchange` does the same over the bus with
   ``HIL_Tick``/``HIL_TickDone``;
3. unless the run has finished, the master advances to ``k + 1`` and publishes what is due.

Realtime (:class:`Pacer`) maps the same steps onto the monotonic clock: step ``k`` is due at
``origin + k * period``; the pacer sleeps until then, measures how late each step started and
never bursts to catch up.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from aeb_hil.bus.clock import STEP_NS, MonotonicClock
from aeb_hil.bus.schedule import Schedule


class SteppedMaster(Protocol):
    """The time master of a stepped run (the plant node)."""

    @property
    def k(self) -> int: ...

    @property
    def finished(self) -> bool: ...

    def publish(self, k: int, due: tuple[str, ...]) -> None: ...

    def advance(self) -> None: ...


class TickedNode(Protocol):
    """A node that stores what it receives and computes only when ticked (the ECU)."""

    def receive(self, msg: can.Message, now_ns: int) -> Any: ...

    def tick(self, now_ns: int) -> Any: ...


def run_stepped(
    schedule: Schedule,
    master: SteppedMaster,
    exchange: Callable[[int], None],
    stop: threading.Event | None = None,
) -> None:
    """Step ``master`` until it has finished (or ``stop`` is set), running ``exchange(k)`` at
    every step where lockstep work is due."""
    master.publish(master.k, schedule.frames_due(master.k))
    while True:
        k = master.k
        if schedule.tick_due(k):
            exchange(k)
        if master.finished or (stop is not None and stop.is_set()):
            return
        master.advance()
        master.publish(master.k, schedule.frames_due(master.k))


def drain(bus: can.BusABC, handler: Callable[[can.Message, int], Any], now_ns: int) -> int:
    """Hand every frame already waiting on ``bus`` to ``handler`` stamped ``now_ns``."""
    count = 0
    while (msg := bus.recv(timeout=0)) is not None:
        handler(msg, now_ns)
        count += 1
    return count


@dataclass
class InProcessExchange:
    """The tick exchange of the inprocess mode: the ECU reads, ticks; the plant reads back."""

    ecu: TickedNode
    ecu_bus: can.BusABC
    master_bus: can.BusABC
    master_receive: Callable[[can.Message, int], Any]

    def __call__(self, k: int) -> None:
        now_ns = k * STEP_NS
        drain(self.ecu_bus, self.ecu.receive, now_ns)
        self.ecu.tick(now_ns)
        drain(self.master_bus, self.master_receive, now_ns)


@dataclass
class Lateness:
    """How late the steps of a realtime loop started (ns), and how many were over a bound."""

    bound_ns: int
    samples_ns: list[int] = field(default_factory=list)
    over_bound: int = 0
    skipped: int = 0

    def add(self, late_ns: int) -> None:
        self.samples_ns.append(late_ns)
        if late_ns > self.bound_ns:
            self.over_bound += 1


class Pacer:
    """Steps on the monotonic clock: step ``n`` of period ``period_ns`` is due at
    ``origin + n * period_ns`` (absolute deadlines: the work of a step does not delay the next).

    ``wait(n)`` sleeps until step ``n`` is due and records how late it actually started. A step
    missed by more than a whole period is skipped (``skip_late``), never run in a burst.
    """

    def __init__(
        self,
        clock: MonotonicClock,
        period_ns: int,
        *,
        late_bound_ns: int,
        skip_late: bool = False,
    ) -> None:
        self.clock = clock
        self.period_ns = period_ns
        self.origin_ns = clock.now_ns()
        self.lateness = Lateness(late_bound_ns)
        self.skip_late = skip_late

    def deadline_ns(self, n: int) -> int:
        return self.origin_ns + n * self.period_ns

    def wait(self, n: int) -> int:
        """Sleep until step ``n``; return the step actually run (later than ``n`` if skipped)."""
        self.clock.sleep_until_ns(self.deadline_ns(n))
        late = self.clock.now_ns() - self.deadline_ns(n)
        if self.skip_late and late > self.period_ns:
            missed = late // self.period_ns
            self.lateness.skipped += missed
            n += missed
            late -= missed * self.period_ns
        self.lateness.add(late)
        return n
