"""``aeb-plant``: the plant as a process on a bus, in lockstep (master of time) or realtime.

``aeb-plant --config JSON [--truth run.npz] [--mode lockstep|realtime] [python-can bus args]``
runs one scenario given as a :class:`~aeb_hil.plant.config.PlantConfig` (JSON, SI units); the
V2X key comes from ``$AEB_HIL_V2X_KEY`` (never from the command line). The ground truth, with
the DUT's faults and the bench's own problems, is written to ``--truth`` for the runner to
judge. A DUT that never answers, hangs or goes silent is not an error of the plant: the run
ends, the fault is in the truth and the exit status is 0.

Run control between the runner and the plant does not ride the DUT's bus: ``--pause-at S``
with ``--control-fds R,W`` (a pipe pair the runner passes) makes the plant write ``pause S``
when the simulated time reaches S seconds and, in lockstep, wait for ``resume`` (the runner's
``--kill NODE@S`` uses it); SIGTERM stops the run at the next step or tick. ``--serve`` makes
the same pipe carry run after run (:func:`serve_runs`: the runner's persistent sweeps).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from aeb_hil.bus.clock import NS_PER_MS, NS_PER_S, STEP_NS, MonotonicClock, ns_to_s
from aeb_hil.bus.config import add_bus_arguments, bus_config_from_args, open_bus
from aeb_hil.bus.engine import Lateness, Pacer, drain, run_stepped
from aeb_hil.bus.errors import USER_ERRORS, ArgumentParser, report_error
from aeb_hil.bus.lockstep import (
    DEFAULT_TICK_TIMEOUT_S,
    LockstepError,
    LockstepMaster,
    LockstepStopped,
)
from aeb_hil.bus.recorder import TraceRecorder
from aeb_hil.bus.rt import add_rt_arguments, protected
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import RunCommand
from aeb_hil.dbc.secoc import FreshnessStore, load_key
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.node import BRAKE_REQUEST, PlantNode

MISS_BOUND_NS = 2 * NS_PER_MS  # a realtime step that starts later than this is a deadline miss
ECU_WAIT_SLICE_S = 0.05
DEFAULT_START_TIMEOUT_S = 3.0
#: realtime validity (docs/dut-contract.md): a step later than one ECU period, or stepping
#: slower than real time by more than this factor, and the run is INVALID
REALTIME_LATE_BOUND_NS = 10 * NS_PER_MS
REALTIME_SLOWDOWN_BOUND = 1.02
SILENT_HINT = "does the DUT speak HIL_Tick? if not, use --mode realtime"


class Control:
    """The plant's end of the runner's control pipe: pause points in simulated time."""

    def __init__(self, fds: str | None, pause_at_s: Sequence[float]) -> None:
        self._in = self._out = None
        if fds:
            read_fd, write_fd = (int(x) for x in fds.split(","))
            self._in = os.fdopen(read_fd, "r", encoding="ascii")
            self._out = os.fdopen(write_fd, "w", encoding="ascii")
        self._pending = sorted(round(s * NS_PER_S) for s in pause_at_s)

    def at(self, now_ns: int, *, wait: bool) -> None:
        """Tell the runner each pause point reached; wait for its ``resume`` if ``wait``."""
        while self._pending and now_ns >= self._pending[0]:
            point = self._pending.pop(0)
            if self._out is None or self._in is None:
                continue
            self._out.write(f"pause {ns_to_s(point):.6f}\n")
            self._out.flush()
            if wait:
                self._in.readline()  # "resume" (or EOF: the runner has gone; go on)

    def request(self) -> dict[str, Any] | None:
        """``--serve``: the runner's next run, one JSON object per line; None at EOF."""
        if self._in is None:
            return None
        line = self._in.readline()
        if not line:
            return None
        try:
            data = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--serve: a run request is not JSON: {exc}") from None
        if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
            raise ValueError('--serve: a run request is {"config": {...}, "truth": PATH}')
        return data

    def reply(self, text: str) -> None:
        if self._out is not None:
            self._out.write(text.replace("\n", " ") + "\n")
            self._out.flush()


def run_lockstep(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    tick_timeout_s: float = DEFAULT_TICK_TIMEOUT_S,
    start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
    stop: threading.Event | None = None,
    control: Control | None = None,
    recorder: TraceRecorder | None = None,
) -> None:
    """The plant as master of simulated time: handshake, then one exchange per ECU period.
    A DUT that does not answer ends the run with its fault recorded, as does ``stop``."""
    tap = None
    if recorder is not None:

        def tap(msg: can.Message, now_ns: int) -> None:
            recorder.on_message_received(_stamped(msg, now_ns))

        plant.tap = tap
    master = LockstepMaster(
        bus,
        plant.codec,
        plant.receive,
        tick_timeout_s=tick_timeout_s,
        run_id=plant.config.run_id,
        stop=stop,
        on_foreign=lambda text: plant.bench.add("foreign-lockstep", text),
        tap=tap,
    )
    started = time.perf_counter()
    try:
        master.handshake(start_timeout_s)
    except LockstepError as exc:
        plant.monitor.add_fault("silent-at-start", plant.now_ns, f"{exc}; {SILENT_HINT}")
        plant.abort("dut-silent")
        plant.send_run_status()
        return
    except LockstepStopped:
        plant.abort("aborted")
        plant.send_run_status()
        return

    def receive(msg: can.Message, now_ns: int) -> None:
        if tap is not None:
            tap(msg, now_ns)
        plant.receive(msg, now_ns)

    drain(bus, receive, plant.now_ns)  # the duplicate answers of the handshake

    def exchange(k: int) -> None:
        if control is not None:
            control.at(k * STEP_NS, wait=True)
        master.exchange(k)

    stepping_from = time.perf_counter()
    try:
        run_stepped(plant.schedule, plant, exchange, stop)
    except LockstepError as exc:
        plant.monitor.add_fault("hung", plant.now_ns, str(exc))
        plant.abort("dut-hung")
    except LockstepStopped:
        plant.abort("aborted")
    if stop is not None and stop.is_set() and plant.end_reason is None:
        plant.abort("aborted")
    plant.lockstep = lockstep_timing(
        stepping_from - started, time.perf_counter() - stepping_from, master.exchange_wall_s,
        plant.now_s,
    )  # fmt: skip
    plant.send_run_status()


def lockstep_timing(
    handshake_s: float, stepping_s: float, exchange_s: list[float], simulated_s: float
) -> dict[str, Any]:
    """How the lockstep run spent its wall time (``lockstep`` in the result JSON): the handshake,
    the stepping, and per tick the exchange (HIL_Tick out -> every HIL_TickDone in: the DUT's
    share and the bus) and the plant's own share (its steps and frames between two ticks)."""
    ticks = len(exchange_s)
    per_tick_s = stepping_s / ticks if ticks else 0.0
    exchange_ms = np.asarray(exchange_s, dtype=float) * 1e3
    return {
        "handshake_s": round(handshake_s, 4),
        "stepping_s": round(stepping_s, 4),
        "ticks": ticks,
        "sim_per_stepping": round(simulated_s / stepping_s, 2) if stepping_s > 0 else None,
        "wall_per_tick_ms": round(per_tick_s * 1e3, 4),
        "exchange_p50_ms": round(float(np.percentile(exchange_ms, 50)), 4) if ticks else None,
        "exchange_p99_ms": round(float(np.percentile(exchange_ms, 99)), 4) if ticks else None,
        "plant_per_tick_ms": (
            round((stepping_s - float(exchange_ms.sum()) / 1e3) / ticks * 1e3, 4) if ticks else None
        ),
    }


@dataclass
class RealtimeStats:
    """Step periods (s), deadline misses and lateness of a realtime run."""

    periods_s: list[float] = field(default_factory=list)
    misses_over_2ms: int = 0
    lateness: Lateness | None = None
    wall_s: float = 0.0
    sim_s: float = 0.0

    @property
    def slowdown(self) -> float:
        return self.wall_s / self.sim_s if self.sim_s > 0 else 1.0


def _wait_for_ecu(
    plant: PlantNode, bus: can.BusABC, clock: MonotonicClock, timeout_s: float
) -> bool:
    """Until the ECU's first AEB_BrakeRequest (it is alive); False after ``timeout_s``."""
    brake_id = plant.codec.frame_id(BRAKE_REQUEST)
    deadline = clock.now_ns() + round(timeout_s * NS_PER_S)
    while clock.now_ns() <= deadline:
        msg = bus.recv(timeout=ECU_WAIT_SLICE_S)
        if msg is not None and msg.arbitration_id == brake_id and not msg.is_extended_id:
            return True
    return False


def run_realtime(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    wait_for_ecu_s: float = DEFAULT_START_TIMEOUT_S,
    stop: threading.Event | None = None,
    control: Control | None = None,
) -> RealtimeStats:
    """Step at 1 kHz on the monotonic clock; frames are handled as they arrive."""
    clock = MonotonicClock()
    stats = RealtimeStats()
    if not _wait_for_ecu(plant, bus, clock, wait_for_ecu_s):
        plant.monitor.add_fault(
            "silent-at-start",
            0,
            f"no AEB_BrakeRequest within {wait_for_ecu_s:g} s of the plant's start",
        )
        plant.abort("dut-silent")
        plant.send_run_status()
        return stats
    plant.codec.reset_rx()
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
        if control is not None:
            control.at(plant.now_ns, wait=False)
    if not plant.finished:
        plant.abort("aborted")
    stats.misses_over_2ms = pacer.lateness.over_bound
    stats.lateness = pacer.lateness
    stats.wall_s = (clock.now_ns() - pacer.origin_ns) / 1e9
    stats.sim_s = plant.now_s
    _judge_realtime(plant, stats)
    plant.send_run_status()
    return stats


def _judge_realtime(plant: PlantNode, stats: RealtimeStats) -> None:
    """The bench could not keep real time: the run is INVALID, and by how much."""
    late = stats.lateness
    if late is None or not late.samples_ns:
        return
    worst = max(late.samples_ns)
    over = sum(1 for x in late.samples_ns if x > REALTIME_LATE_BOUND_NS)
    plant.realtime = {
        "steps": len(late.samples_ns),
        "late_p50_ms": float(np.percentile(late.samples_ns, 50)) / NS_PER_MS,
        "late_p99_ms": float(np.percentile(late.samples_ns, 99)) / NS_PER_MS,
        "late_max_ms": worst / NS_PER_MS,
        "late_over_2ms": late.over_bound,
        "slowdown": round(stats.slowdown, 4),
    }
    if over:
        plant.bench.add(
            "realtime-late",
            f"realtime overrun: {over} of {len(late.samples_ns)} plant steps started more than "
            f"{REALTIME_LATE_BOUND_NS // NS_PER_MS} ms late (worst {worst / NS_PER_MS:.1f} ms)",
        )
    if stats.slowdown > REALTIME_SLOWDOWN_BOUND:
        plant.bench.add(
            "realtime-slow",
            f"the simulation ran {stats.slowdown:.2f}x slower than real time "
            f"({stats.sim_s:.2f} s simulated in {stats.wall_s:.2f} s)",
        )


def _stamped(msg: can.Message, now_ns: int) -> can.Message:
    """``msg`` with the simulated time as its timestamp (lockstep traces)."""
    return can.Message(
        timestamp=ns_to_s(now_ns),
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        dlc=msg.dlc,
        data=msg.data,
        is_rx=msg.is_rx,
    )


def serve_runs(
    bus: can.BusABC,
    control: Control,
    *,
    key_file: str | None,
    tick_timeout_s: float,
    start_timeout_s: float,
    stop: threading.Event,
) -> int:
    """``--serve``: lockstep run after run on one bus, each asked for on the control pipe.

    A request is one line of JSON, ``{"config": {PlantConfig}, "truth": PATH}`` (optional
    ``"start_timeout"``); the plant reads the V2X key file again, runs the scenario as
    :func:`run_lockstep` does, sends ``HIL_RunControl`` Reset with the run's ``RunId`` (a DUT
    that serves run after run waits for the next handshake; docs/dut-contract.md section 7),
    writes the truth and answers ``done`` (``error: TEXT`` for a request it could not run).
    EOF on the pipe, or SIGTERM, ends it after the run in progress.
    """
    while not stop.is_set():
        request = control.request()
        if request is None:
            return 0
        try:
            key = load_key(key_file)
            config = PlantConfig.from_dict(request["config"], key)
            plant = PlantNode(bus, Codec(), config, FreshnessStore(key) if key else None)
        except (ValueError, TypeError) as exc:
            control.reply(f"error: {exc}")
            continue
        drain(bus, lambda msg, now_ns: None, 0)  # nothing of a run before this one
        run_lockstep(
            plant,
            bus,
            tick_timeout_s=tick_timeout_s,
            start_timeout_s=float(request.get("start_timeout", start_timeout_s)),
            stop=stop,
        )
        plant.send_run_control(RunCommand.RESET)
        plant.save_truth(Path(request["truth"]), compress=False)  # read by the runner at once
        control.reply(f"done {plant.end_reason} {plant.now_s:.3f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="aeb-plant", description="aeb-hil plant simulator")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument(
        "--config", default="{}", help="plant configuration as JSON (aeb_hil.plant.PlantConfig)"
    )
    parser.add_argument("--truth", type=Path, default=None, help="write ground truth (.npz)")
    parser.add_argument(
        "--trace", type=Path, default=None, help="lockstep: write the bus on simulated time"
    )
    parser.add_argument("--tick-timeout", type=float, default=5.0, help="s per HIL_Tick answer")
    parser.add_argument(
        "--start-timeout",
        type=_positive_seconds,
        default=DEFAULT_START_TIMEOUT_S,
        help="s to wait for the ECU to answer (default %(default)g)",
    )
    parser.add_argument(
        "--pause-at", default="", help="comma-separated simulated seconds to pause at (runner)"
    )
    parser.add_argument("--control-fds", default=None, help="R,W: the runner's control pipe")
    parser.add_argument(
        "--serve",
        action="store_true",
        help="lockstep: run after run, each asked for on --control-fds (the runner's sweeps)",
    )
    parser.add_argument(
        "--v2x-key-file",
        default=None,
        help="0600 file with the gateway's hex V2X key (default: $AEB_HIL_V2X_KEY_FILE)",
    )
    add_rt_arguments(parser)
    parser.add_argument("--debug", action="store_true")
    add_bus_arguments(parser)
    return parser


def _positive_seconds(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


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
        if args.serve:
            if args.mode != "lockstep" or not args.control_fds or args.trace or args.pause_at:
                raise ValueError(
                    "--serve needs --mode lockstep and --control-fds, no --trace or --pause-at"
                )
            with open_bus(bus_config_from_args(args)) as bus:
                return serve_runs(
                    bus,
                    Control(args.control_fds, ()),
                    key_file=args.v2x_key_file,
                    tick_timeout_s=args.tick_timeout,
                    start_timeout_s=args.start_timeout,
                    stop=stop,
                )
        key = load_key(args.v2x_key_file)
        config = PlantConfig.from_json(args.config, key)
        pause_at = [float(x) for x in args.pause_at.split(",") if x.strip()]
        control = Control(args.control_fds, pause_at) if pause_at or args.control_fds else None
        plant = PlantNode(None, Codec(), config, FreshnessStore(key) if key else None)
        with open_bus(bus_config_from_args(args)) as bus:
            plant.bus = bus
            if args.mode == "lockstep":
                recorder = TraceRecorder(None, args.trace) if args.trace else None
                try:
                    run_lockstep(
                        plant,
                        bus,
                        tick_timeout_s=args.tick_timeout,
                        start_timeout_s=args.start_timeout,
                        stop=stop,
                        control=control,
                        recorder=recorder,
                    )
                finally:
                    if recorder is not None:
                        recorder.close()
                        plant.trace_frames = recorder.count
            else:
                with protected(args.rt, cpu=args.cpu) as protections:
                    print(protections.text(), flush=True)
                    stats = run_realtime(
                        plant, bus, wait_for_ecu_s=args.start_timeout, stop=stop, control=control
                    )
                if plant.realtime is not None:
                    plant.realtime["protections"] = protections.as_dict()
                line = _period_line(stats)
                if line:
                    print(line, flush=True)
        if args.truth is not None:
            plant.save_truth(args.truth)
        print(f"plant: {plant.end_reason} after {plant.now_s:.3f} s simulated")
        return 0
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    sys.exit(main())
