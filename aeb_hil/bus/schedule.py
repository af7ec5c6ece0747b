"""The scheduler: the one place that decides what is due at integer plant step ``k``.

A :class:`Schedule` holds the periodic frames a node sends (name, period in steps, from the
DBC's ``GenMsgCycleTime``) and the tick period of the lockstep exchange and of the ECU (the
period of ``AEB_BrakeRequest``). Every mode asks it:

- the inprocess loop and the lockstep plant (:mod:`aeb_hil.bus.engine`): frames due at ``k``,
  whether an ECU tick (and in lockstep the ``HIL_Tick``/``HIL_TickDone`` exchange) is due;
- realtime: the same steps mapped onto the monotonic clock (:class:`aeb_hil.bus.engine.Pacer`).

``frames_due(k)`` is a table lookup over the hyperperiod (the least common multiple of the
periods), in DBC order: the order the frames go on the bus.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from aeb_hil.bus.clock import ms_to_steps
from aeb_hil.dbc.codec import Codec

#: the message whose period is the ECU's tick (and the lockstep tick): the ECU's output
TICK_MESSAGE = "AEB_BrakeRequest"


def period_steps(codec: Codec, name: str) -> int:
    """``GenMsgCycleTime`` of ``name`` in plant steps (a ValueError for an event message)."""
    cycle_ms = codec.message(name).cycle_time
    if not cycle_ms:
        raise ValueError(f"{name} has no GenMsgCycleTime: it is not periodic")
    return ms_to_steps(cycle_ms)


@dataclass(frozen=True, slots=True)
class Schedule:
    """Periodic frames (name, period in steps) and the tick period, in plant steps."""

    frames: tuple[tuple[str, int], ...]
    tick_period_steps: int
    _hyperperiod: int = field(init=False, repr=False, compare=False)
    _table: tuple[tuple[str, ...], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.tick_period_steps < 1:
            raise ValueError(f"tick period must be >= 1 step, got {self.tick_period_steps}")
        periods = [period for _, period in self.frames]
        if any(p < 1 for p in periods):
            raise ValueError(f"frame periods must be >= 1 step: {self.frames}")
        hyper = math.lcm(*periods) if periods else 1
        table = tuple(
            tuple(name for name, period in self.frames if k % period == 0) for k in range(hyper)
        )
        object.__setattr__(self, "_hyperperiod", hyper)
        object.__setattr__(self, "_table", table)

    @classmethod
    def from_codec(
        cls,
        codec: Codec,
        include: Callable[[str], bool],
        *,
        tick_message: str = TICK_MESSAGE,
        names: Iterable[str] | None = None,
    ) -> Schedule:
        """The periodic messages of ``codec`` (or of ``names``) that ``include`` selects."""
        chosen = tuple(
            (name, period_steps(codec, name))
            for name in (names if names is not None else (m.name for m in codec.messages))
            if codec.message(name).cycle_time and include(name)
        )
        return cls(chosen, period_steps(codec, tick_message))

    def frames_due(self, k: int) -> tuple[str, ...]:
        """Names of the periodic frames due at step ``k``, in DBC order."""
        return self._table[k % self._hyperperiod]

    def tick_due(self, k: int) -> bool:
        """An ECU tick (and the lockstep exchange) is due at step ``k``. Step 0 is only the
        lockstep handshake: the first tick is one period in."""
        return k > 0 and k % self.tick_period_steps == 0

    def __iter__(self) -> Iterator[tuple[str, int]]:
        """The periodic frames: (name, period in steps)."""
        return iter(self.frames)
