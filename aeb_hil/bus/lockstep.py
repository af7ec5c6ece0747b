"""The lockstep protocol of ``hil.dbc``, both ends, in one place.

The plant is the master of simulated time. After the frames due at a step ``k`` where lockstep
work is due (``Schedule.tick_due``), it sends ``HIL_Tick(Step=k, RunId)`` and waits until every
lockstep node has answered ``HIL_TickDone(Step=k, NodeId, RunId)``; a node answers after its
outputs for ``k`` are on the bus. Frames that arrive while the master waits are handed to it
stamped with step ``k``. Before the run, the master repeats ``HIL_Tick(0)`` (the handshake; no
work is due at step 0) every :data:`HANDSHAKE_REPEAT_S` until every node has answered: they are
up and listening.

The device under test answers as ``NodeId`` Ecu (1) or Dut (3): either fills its place. The
master picks a ``RunId`` per run; an answer with another ``RunId`` is not an answer (and is
reported: some other run, or someone else, is on this bus).

On the node side (:func:`serve`), frames received between two ticks are delivered with the time
of the tick that consumes them, exactly as the inprocess loop delivers them, which is what makes
lockstep compute the same numbers as inprocess. ``HIL_RunControl`` Stop or Shutdown ends it;
Reset ends the run, and a node that serves run after run waits for the next handshake.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from aeb_hil.bus.clock import STEP_NS, ns_to_s
from aeb_hil.bus.schedule import Schedule
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import NodeId, RunCommand

HANDSHAKE_REPEAT_S = 0.02  # a DUT that is up answers within one repeat: start-up is not padded
DEFAULT_TICK_TIMEOUT_S = 5.0
RECV_SLICE_S = (
    0.05  # longest blocking receive while waiting: a deadline or a stop is seen this fast
)
SERVE_POLL_S = 0.02  # a node sees its stop (SIGTERM at the end of a run) this fast
STOP_COMMANDS = frozenset({RunCommand.STOP, RunCommand.SHUTDOWN})
#: the answers that fill the place of the device under test
DUT_NODE_IDS = frozenset({NodeId.ECU, NodeId.DUT})


class LockstepError(RuntimeError):
    """A lockstep node did not answer in time."""


class LockstepStopped(RuntimeError):
    """The master was asked to stop while it waited."""


FrameHandler = Callable[[can.Message, int], Any]


class LockstepMaster:
    """The plant's end: ``HIL_Tick`` out, every ``HIL_TickDone`` back.

    ``on_frame(msg, now_ns)`` receives every other frame that arrives while it waits;
    ``on_foreign(text)`` hears of answers that are not for this run; ``tap(msg, now_ns)`` sees
    every frame sent and received (a trace on simulated time); ``stop`` ends a wait early.
    ``places`` are the nodes waited for, each a set of NodeIds that may fill it.
    """

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        on_frame: FrameHandler,
        *,
        places: Iterable[frozenset[int]] = (DUT_NODE_IDS,),
        tick_timeout_s: float = DEFAULT_TICK_TIMEOUT_S,
        run_id: int = 0,
        stop: threading.Event | None = None,
        on_foreign: Callable[[str], Any] | None = None,
        tap: FrameHandler | None = None,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.on_frame = on_frame
        self.places = tuple(frozenset(int(n) for n in place) for place in places)
        self.tick_timeout_s = tick_timeout_s
        self.run_id = run_id
        self.stop = stop
        self.on_foreign = on_foreign
        self.tap = tap
        self._done_id = codec.frame_id("HIL_TickDone")
        self._answered_steps: set[int] = set()  # steps every place has answered (not 0)
        self._last_tick = 0
        #: wall time (perf_counter) of each exchange, HIL_Tick sent -> every HIL_TickDone in
        self.exchange_wall_s: list[float] = []

    def _send_tick(self, step: int) -> None:
        self._last_tick = max(self._last_tick, step)
        now_ns = step * STEP_NS
        msg = self.codec.encode(
            "HIL_Tick", {"Step": step, "RunId": self.run_id}, timestamp=ns_to_s(now_ns)
        )
        self.bus.send(msg)
        if self.tap is not None:
            self.tap(msg, now_ns)

    def _foreign(self, text: str) -> None:
        if self.on_foreign is not None:
            self.on_foreign(text)

    def _answered(self, msg: can.Message, step: int, waiting: list[frozenset[int]]) -> None:
        frame = self.codec.decode(msg)
        if frame is None or not frame.fresh:
            return
        node = int(frame.signals["NodeId"])
        answered = int(frame.signals["Step"])
        if int(frame.signals["RunId"]) != self.run_id:
            self._foreign(
                f"HIL_TickDone of another run (RunId {frame.signals['RunId']}, this run "
                f"{self.run_id}) from node {node}"
            )
            return
        if answered > self._last_tick or (answered and answered in self._answered_steps):
            # an answer to a tick not sent yet, or a second one: another sender of HIL_TickDone
            self._foreign(f"a HIL_TickDone({answered}) that no node owed: a second sender")
            return
        if answered != step:
            return
        for place in waiting:
            if node in place:
                waiting.remove(place)
                if not waiting and step:
                    self._answered_steps.add(step)
                return
        self._foreign(f"HIL_TickDone({answered}) from node {node}, which is not a lockstep node")

    def _wait_done(self, step: int, timeout_s: float) -> None:
        """Handle frames until every place has answered ``HIL_TickDone(step)``."""
        waiting = list(self.places)
        deadline = time.monotonic() + timeout_s
        now_ns = step * STEP_NS
        while waiting:
            if self.stop is not None and self.stop.is_set():
                raise LockstepStopped(f"stopped while waiting for HIL_TickDone({step})")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                ids = " or ".join("/".join(str(n) for n in sorted(p)) for p in waiting)
                raise LockstepError(
                    f"no HIL_TickDone({step}) from node {ids} within {timeout_s:g} s"
                )
            msg = self.bus.recv(timeout=min(remaining, RECV_SLICE_S))
            if msg is None:
                continue
            if self.tap is not None:
                self.tap(msg, now_ns)
            if msg.arbitration_id == self._done_id and not msg.is_extended_id:
                self._answered(msg, step, waiting)
            else:
                self.on_frame(msg, now_ns)

    def handshake(self, timeout_s: float) -> None:
        """``HIL_Tick(0)`` repeated until every node answers (they are up and listening)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._send_tick(0)
            try:
                self._wait_done(0, HANDSHAKE_REPEAT_S)
                return
            except LockstepError:
                if time.monotonic() > deadline:
                    raise LockstepError(
                        f"no answer to HIL_Tick within {timeout_s:g} s: is the ECU running, on "
                        "this bus, and does it speak HIL_Tick? (if not: --mode realtime)"
                    ) from None

    def exchange(self, step: int) -> None:
        """The tick/done exchange of ``step``: every node has done its work when this returns."""
        start = time.perf_counter()
        self._send_tick(step)
        self._wait_done(step, self.tick_timeout_s)
        self.exchange_wall_s.append(time.perf_counter() - start)


class _Follower:
    """The node's side of one run: the run's RunId (from the handshake) and its last step."""

    def __init__(self, node: Any, bus: can.BusABC, codec: Codec, schedule: Schedule, node_id: int):
        self.node, self.bus, self.codec, self.schedule = node, bus, codec, schedule
        self.node_id = int(node_id)
        self.pending: list[can.Message] = []
        self.last_step = 0
        self.run_id: int | None = None

    def on_tick(self, msg: can.Message) -> None:
        tick = self.codec.decode(msg)
        if tick is None or not tick.fresh:
            return
        step, rid = int(tick.signals["Step"]), int(tick.signals["RunId"])
        if step == 0 and self.last_step == 0:
            self.run_id = rid  # the handshake (repeated until answered) names the run
        elif rid != self.run_id or step not in (
            self.last_step,
            self.last_step + self.schedule.tick_period_steps,
        ):
            return  # not this run's clock: no work, no answer
        if step > self.last_step:
            now_ns = step * STEP_NS
            for frame in self.pending:
                self.node.receive(frame, now_ns)
            self.pending.clear()
            if self.schedule.tick_due(step):
                self.node.tick(now_ns)
            self.last_step = step
        self.bus.send(
            self.codec.encode("HIL_TickDone", {"Step": step, "NodeId": self.node_id, "RunId": rid})
        )

    def _control(self, msg: can.Message) -> int | None:
        """The command of a ``HIL_RunControl`` of this run, else None."""
        ctl = self.codec.decode(msg)
        if ctl is None or not ctl.fresh or int(ctl.signals.get("RunId", -1)) != self.run_id:
            return None
        return int(ctl.signals.get("Command", -1))

    def stop_requested(self, msg: can.Message) -> bool:
        return self._control(msg) in STOP_COMMANDS

    def reset_requested(self, msg: can.Message) -> bool:
        return self._control(msg) == RunCommand.RESET


def serve(
    node: Any,
    bus: can.BusABC,
    codec: Codec,
    schedule: Schedule,
    stop: threading.Event,
    *,
    node_id: int = NodeId.ECU,
    renew: Callable[[], Any] | None = None,
) -> int:
    """A node's end: answer every ``HIL_Tick(k)`` with ``HIL_TickDone(k)`` after the work due at
    ``k``; until ``stop`` is set or ``HIL_RunControl`` says Stop/Shutdown. Returns 0.

    ``node`` has ``receive(msg, now_ns)`` (store) and ``tick(now_ns)`` (compute and send), and
    a ``codec`` when ``renew`` is given.

    Only the run's own time moves it on: the handshake's ``RunId`` is the run's; a tick of
    another ``RunId``, or whose ``Step`` is not the next tick (one tick period on), does no work
    and gets no answer (a forged ``HIL_Tick`` cannot freeze or jump the node's clock; the plant
    reports the foreign sender). Run control is obeyed only with the run's ``RunId``.

    ``renew``: the node serves run after run. ``HIL_RunControl`` Reset with the run's ``RunId``
    ends the run; frames are dropped until the next handshake (``HIL_Tick(0)``), where
    ``renew()`` gives the node of the new run (built then, so that it reads the configuration
    the bench wrote for that run, such as its V2X key). Without ``renew`` Reset is ignored.
    """
    tick_id = codec.frame_id("HIL_Tick")
    control_id = codec.frame_id("HIL_RunControl")
    follower: _Follower | None = _Follower(node, bus, codec, schedule, node_id)
    while not stop.is_set():
        msg = bus.recv(timeout=SERVE_POLL_S)
        if msg is None:
            continue
        if follower is None:  # between runs: wait for the next run's handshake
            if msg.arbitration_id != tick_id or msg.is_extended_id or not _is_handshake(codec, msg):
                continue
            assert renew is not None
            node = renew()
            follower = _Follower(node, bus, node.codec, schedule, node_id)
        if msg.is_extended_id:
            follower.pending.append(msg)
        elif msg.arbitration_id == tick_id:
            follower.on_tick(msg)
        elif msg.arbitration_id == control_id:
            if follower.stop_requested(msg):
                return 0
            if renew is not None and follower.reset_requested(msg):
                follower = None
        else:
            follower.pending.append(msg)
    return 0


def _is_handshake(codec: Codec, msg: can.Message) -> bool:
    tick = codec.decode(msg)
    return tick is not None and tick.fresh and int(tick.signals["Step"]) == 0
