"""``aeb-plant``: the plant as a process on a bus, in lockstep (master of time) or realtime.

``aeb-plant --config JSON [--truth run.npz] [--mode lockstep|realtime] [python-can bus args]``
runs one scenario given as a :class:`~aeb_hil.plant.config.PlantConfig` (JSON, SI units); the
V2X key comes from ``$AEB_HIL_V2X_KEY`` (never from the command line). The ground truth is
written to ``--truth`` for the runner to judge.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from aeb_hil.bus.clock import NS_PER_MS, STEP_NS, MonotonicClock
from aeb_hil.bus.config import add_bus_arguments, bus_config_from_args, open_bus
from aeb_hil.bus.engine import Pacer, drain, run_stepped
from aeb_hil.bus.errors import USER_ERRORS, report_error
from aeb_hil.bus.lockstep import DEFAULT_TICK_TIMEOUT_S, LockstepError, LockstepMaster
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import load_key
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.node import BRAKE_REQUEST, PlantNode

MISS_BOUND_NS = 2 * NS_PER_MS  # a realtime step that starts later than this is a deadline miss
ECU_WAIT_SLICE_S = 0.5


def run_lockstep(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    tick_timeout_s: float = DEFAULT_TICK_TIMEOUT_S,
    start_timeout_s: float = 60.0,
    stop: threading.Event | None = None,
) -> None:
    """The plant as master of simulated time: handshake, then one exchange per ECU period."""
    master = LockstepMaster(bus, plant.codec, plant.receive, tick_timeout_s=tick_timeout_s)
    master.handshake(start_timeout_s)
    drain(bus, plant.receive, plant.now_ns)  # the duplicate answers of the handshake
    run_stepped(plant.schedule, plant, master.exchange, stop)


@dataclass
class RealtimeStats:
    """Step periods (s) and deadline misses of a realtime run."""

    periods_s: list[float] = field(default_factory=list)
    misses_over_2ms: int = 0


def run_realtime(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    wait_for_ecu_s: float = 60.0,
    stop: threading.Event | None = None,
) -> RealtimeStats:
    """Step at 1 kHz on the monotonic clock; frames are handled as they arrive."""
    clock = MonotonicClock()
    brake_id = plant.codec.frame_id(BRAKE_REQUEST)
    # the ECU is alive once it sends its periodic brake request
    deadline = clock.now_ns() + round(wait_for_ecu_s * 1e9)
    while True:
        msg = bus.recv(timeout=ECU_WAIT_SLICE_S)
        if msg is not None and msg.arbitration_id == brake_id:
            break
        if clock.now_ns() > deadline:
            raise LockstepError(f"no AEB_BrakeRequest from any ECU within {wait_for_ecu_s:g} s")
    plant.codec.reset_rx()
    stats = RealtimeStats()
    pacer = Pacer(clock, STEP_NS, late_bound_ns=MISS_BOUND_NS)
    schedule = plant.schedule
    plant.publish(plant.k, schedule.frames_due(plant.k))
    last = pacer.origin_ns
    while not plant.finished and not (stop is not None and stop.is_set()):
        drain(bus, plant.receive, plant.now_ns)
        pacer.wait(plant.k + 1)
        now = clock.now_ns()
        stats.periods_s.append((now - last) / 1e9)
        last = now
        plant.advance()
        plant.publish(plant.k, schedule.frames_due(plant.k))
    stats.misses_over_2ms = pacer.lateness.over_bound
    return stats


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="aeb-plant", description="aeb-hil plant simulator")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument(
        "--config", default="{}", help="plant configuration as JSON (aeb_hil.plant.PlantConfig)"
    )
    parser.add_argument("--truth", type=Path, default=None, help="write ground truth (.npz)")
    parser.add_argument("--tick-timeout", type=float, default=5.0, help="s per HIL_Tick answer")
    parser.add_argument(
        "--start-timeout", type=float, default=30.0, help="s to wait for the ECU to answer"
    )
    parser.add_argument("--debug", action="store_true")
    add_bus_arguments(parser)
    return parser


def _period_line(stats: RealtimeStats) -> str | None:
    periods = np.asarray(stats.periods_s[1:]) * 1000.0
    if not periods.size:
        return None
    return (
        f"plant step period ms: p50 {np.percentile(periods, 50):.3f} "
        f"p99 {np.percentile(periods, 99):.3f} max {periods.max():.3f}, "
        f"{stats.misses_over_2ms} deadline misses > 2 ms"
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        config = PlantConfig.from_json(args.config, load_key())
        plant = PlantNode(None, Codec(), config)
        with open_bus(bus_config_from_args(args)) as bus:
            plant.bus = bus
            if args.mode == "lockstep":
                run_lockstep(
                    plant,
                    bus,
                    tick_timeout_s=args.tick_timeout,
                    start_timeout_s=args.start_timeout,
                    stop=stop,
                )
            else:
                line = _period_line(
                    run_realtime(plant, bus, wait_for_ecu_s=args.start_timeout, stop=stop)
                )
                if line:
                    print(line, flush=True)
        if args.truth is not None:
            plant.save_truth(args.truth)
        print(f"plant: {plant.end_reason} after {plant.now_s:.3f} s simulated")
        return 0
    except LockstepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    sys.exit(main())
