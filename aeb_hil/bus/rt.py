"""Protections of a realtime loop, the way real-time Linux tools take them when permitted.

:func:`protected` (a context manager) around a node's realtime loop, by ``--rt`` mode:

- **garbage collector** (``auto``, the default, and ``fifo``): a full collection, then
  :func:`gc.freeze` (everything alive now is never scanned again) and no automatic collection
  inside the loop; re-enabled after it. A collection of the old generation is what made a
  Python loop miss its deadlines: realtime runs of the plant on this project's 2-core machine
  had 13-16 ms late steps (INVALID) without it, at most 2-8 ms with it (3 of 3 runs each way).
- **scheduling** (``fifo`` only): ``SCHED_FIFO`` at :data:`DEFAULT_FIFO_PRIORITY` (what
  ``chrt -f`` and cyclictest use), which a root process or one with ``CAP_SYS_NICE``/
  ``RLIMIT_RTPRIO`` may take; else a nice level of -5, else the default. Linux throttles
  realtime tasks to ``sched_rt_runtime_us`` (95 %), so a spinning loop cannot lock a machine
  up. Not the default: measured on the 2-core machine, the plant and the ECU under SCHED_FIFO
  were late by 37 ms at p99 (0.5 ms without), because their own receive threads and the
  broker (normal tasks) then wait behind them. On a machine with a core to spare per node
  (``--cpu``) it is what real-time tools do.
- **CPU affinity** (any mode, only when asked: ``--cpu N``).

What was in force is returned as :class:`Protections` and goes into the result JSON
(``realtime.protections``), so that a late run says whether it was protected at all.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
from collections.abc import Iterator
from dataclasses import dataclass

DEFAULT_FIFO_PRIORITY = 10  # low among realtime priorities: above every normal task only
NICE_FALLBACK = -5
MODES = ("auto", "fifo", "off")


@dataclass(frozen=True, slots=True)
class Protections:
    """What protected a realtime loop."""

    scheduler: str  # "SCHED_FIFO 10", "nice -5" or "default"
    cpu: int | None  # the CPU the process was pinned to, or None
    gc: str  # "frozen, off in the loop" or "on"

    def as_dict(self) -> dict[str, object]:
        return {"scheduler": self.scheduler, "cpu": self.cpu, "gc": self.gc}

    def text(self) -> str:
        cpu = f", cpu {self.cpu}" if self.cpu is not None else ""
        return f"realtime protections: {self.scheduler}{cpu}, gc {self.gc}"


def _scheduler(priority: int) -> str:
    """The strongest policy this process may take (see the module docstring)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            return f"SCHED_FIFO {priority}"
    with contextlib.suppress(OSError):
        current = os.nice(0)
        if current > NICE_FALLBACK:
            os.nice(NICE_FALLBACK - current)
        return f"nice {os.nice(0)}"
    return "default"


def _pin(cpu: int | None) -> int | None:
    if cpu is None:
        return None
    if not hasattr(os, "sched_setaffinity"):
        raise ValueError("--cpu: CPU affinity is not available on this system")
    allowed = os.sched_getaffinity(0)
    if cpu not in allowed:
        raise ValueError(f"--cpu {cpu}: not one of this process's CPUs {sorted(allowed)}")
    os.sched_setaffinity(0, {cpu})
    return cpu


@contextlib.contextmanager
def protected(
    mode: str = "auto", *, cpu: int | None = None, priority: int = DEFAULT_FIFO_PRIORITY
) -> Iterator[Protections]:
    """Take the protections of ``mode`` (see the module docstring) for the loop inside; the
    collector is back on afterwards."""
    if mode not in MODES:
        raise ValueError(f"--rt: {mode!r} is not one of {', '.join(MODES)}")
    if mode == "off":
        yield Protections("default", _pin(cpu), "on")
        return
    pinned = _pin(cpu)
    scheduler = _scheduler(priority) if mode == "fifo" else "default"
    gc.collect()
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield Protections(scheduler, pinned, "frozen, off in the loop")
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()


def add_rt_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rt {auto,off}`` and ``--cpu N`` of a node's realtime mode."""
    parser.add_argument(
        "--rt",
        choices=MODES,
        default="auto",
        help="realtime: keep the garbage collector out of the loop (auto), also take SCHED_FIFO "
        "when permitted (fifo), or neither (off) (default %(default)s)",
    )
    parser.add_argument(
        "--cpu", type=int, default=None, metavar="N", help="realtime: pin the process to CPU N"
    )
