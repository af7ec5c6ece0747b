"""``aeb-ecu``: the AEB ECU emulator as a process on a bus, in lockstep or realtime.

- ``--mode lockstep``: answers the plant's ``HIL_Tick(k)`` with ``HIL_TickDone(k)`` after its
  outputs for step k are on the bus (:func:`aeb_hil.bus.lockstep.serve`);
- ``--mode realtime``: receives on a python-can Notifier thread (store only) and ticks every
  ``AEB_BrakeRequest`` period on the monotonic clock, against absolute deadlines.

The V2X key comes from ``--v2x-key-file`` or ``$AEB_HIL_V2X_KEY``; without one the ECU never
uses V2X data. In lockstep, ``HIL_RunControl`` Reset with the run's ``RunId`` ends the run and
the ECU waits for the next run's handshake, where it starts again as at power-on (the key file
read again): the bench's persistent sweeps (:mod:`aeb_hil.hil_runner.persistent`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import can

from aeb_hil.bus.clock import NS_PER_MS, MonotonicClock
from aeb_hil.bus.config import add_bus_arguments, bus_config_from_args, open_bus
from aeb_hil.bus.engine import Pacer
from aeb_hil.bus.errors import USER_ERRORS, ArgumentParser, report_error
from aeb_hil.bus.lockstep import serve
from aeb_hil.bus.rt import add_rt_arguments, protected
from aeb_hil.bus.schedule import Schedule
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import FreshnessStore, load_key
from aeb_hil.ecu_emulator.node import SYSTEM_NAMES, EcuNode, make_params

NOTIFIER_POLL_S = 0.05
LATE_BOUND_NS = 2 * NS_PER_MS


def run_lockstep(
    node: EcuNode,
    bus: can.BusABC,
    stop: threading.Event,
    renew: Callable[[], EcuNode] | None = None,
) -> int:
    """Serve ``HIL_Tick`` until ``stop`` is set or run control says stop; with ``renew``, run
    after run (``HIL_RunControl`` Reset: the next handshake gets ``renew()``'s fresh node)."""
    schedule = Schedule((), node.tick_period_steps)
    return serve(node, bus, node.codec, schedule, stop, renew=renew)


class _CallbackListener(can.Listener):
    def __init__(self, callback: Callable[[can.Message], Any]) -> None:
        self._callback = callback

    def on_message_received(self, msg: can.Message) -> None:
        self._callback(msg)


def _percentiles_ms(samples_ns: Sequence[int]) -> tuple[float, float, float]:
    """p50, p99 and max of ``samples_ns`` in ms (nearest rank)."""
    ordered = sorted(samples_ns)

    def pct(q: float) -> float:
        return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))] / NS_PER_MS

    return pct(0.5), pct(0.99), ordered[-1] / NS_PER_MS


def send_latency_line(latencies_ns: Sequence[int], wake_late_ns: Sequence[int] = ()) -> str:
    """``aeb-ecu: tick deadline -> AEB_BrakeRequest sent ms: p50 .. p99 .. max .., N ticks``:
    how long after each tick's deadline its brake request was on the bus (the wake-up's
    lateness, the logic and the send), printed at the end of a realtime run; with
    ``wake_late_ns``, the wake-up's share."""
    if not latencies_ns:
        return "aeb-ecu: no ticks"
    p50, p99, worst = _percentiles_ms(latencies_ns)
    line = (
        f"aeb-ecu: tick deadline -> AEB_BrakeRequest sent ms: p50 {p50:.3f} p99 {p99:.3f} "
        f"max {worst:.3f}, {len(latencies_ns)} ticks"
    )
    if wake_late_ns:
        w50, w99, _ = _percentiles_ms(wake_late_ns)
        line += f" (of it the wake-up: p50 {w50:.3f} p99 {w99:.3f})"
    return line


def run_realtime(
    node: EcuNode,
    bus: can.BusABC,
    stop: threading.Event,
    latencies_ns: list[int] | None = None,
    wake_late_ns: list[int] | None = None,
) -> int:
    """Receive on a Notifier thread (store only) and tick on the monotonic clock; each tick's
    deadline -> sent time goes to ``latencies_ns``."""
    clock = MonotonicClock()
    lock = threading.Lock()
    sent = latencies_ns if latencies_ns is not None else []

    def on_message(msg: can.Message) -> None:
        with lock:
            node.receive(msg, clock.now_ns())

    notifier = can.Notifier(bus, [_CallbackListener(on_message)], timeout=NOTIFIER_POLL_S)
    pacer = Pacer(clock, node.tick_period_ns, late_bound_ns=LATE_BOUND_NS, skip_late=True)
    brake_id = node.codec.frame_id("AEB_BrakeRequest")
    request_sent_ns = [0]

    def on_sent(msg: can.Message) -> None:
        if msg.arbitration_id == brake_id:
            request_sent_ns[0] = clock.now_ns()

    node.on_sent = on_sent
    try:
        n = 0
        while not stop.is_set():
            n = pacer.wait(n)
            with lock:
                node.tick(clock.now_ns())
            sent.append(request_sent_ns[0] - pacer.deadline_ns(n))
            if notifier.exception is not None:
                raise notifier.exception
            n += 1
    finally:
        notifier.stop()
        if wake_late_ns is not None:
            wake_late_ns.extend(pacer.lateness.samples_ns)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="aeb-ecu", description="aeb-hil AEB ECU emulator (sees only vehicle.dbc)"
    )
    parser.add_argument("--system", choices=sorted(SYSTEM_NAMES), default="radar")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="realtime")
    parser.add_argument(
        "--actuation",
        choices=("pedal", "decel"),
        default="pedal",
        help="brake with the PI controller's pedal command (the paper) or a deceleration request "
        "the ESC tracks (default %(default)s)",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument(
        "--v2x-key-file",
        default=None,
        help="0600 file with the hex key that authenticates V2X frames (default: "
        "$AEB_HIL_V2X_KEY_FILE, else $AEB_HIL_V2X_KEY; none: V2X is never used)",
    )
    add_rt_arguments(parser)
    add_bus_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        params = make_params(args.system)

        def power_on(bus: can.BusABC | None) -> EcuNode:
            """The ECU as it starts: its V2X key read now (the bench writes one per run)."""
            key = load_key(args.v2x_key_file)
            return EcuNode(
                bus,
                Codec(),
                params,
                v2x_key=key,
                actuation=args.actuation,
                freshness=FreshnessStore(key) if key else None,
            )

        node = power_on(None)
        with open_bus(bus_config_from_args(args)) as bus:
            node.bus = bus
            if args.mode == "lockstep":
                return run_lockstep(node, bus, stop, renew=lambda: power_on(bus))
            latencies: list[int] = []
            wake: list[int] = []
            try:
                with protected(args.rt, cpu=args.cpu) as protections:
                    print(f"aeb-ecu: {protections.text()}", file=sys.stderr, flush=True)
                    return run_realtime(node, bus, stop, latencies, wake)
            finally:
                print(send_latency_line(latencies, wake), file=sys.stderr, flush=True)
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    sys.exit(main())
