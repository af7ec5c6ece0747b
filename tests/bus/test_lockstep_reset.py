"""A lockstep node that serves run after run (issue 14's persistent nodes), on python-can's
virtual bus: ``HIL_RunControl`` Reset with the run's RunId ends the run, the next handshake
brings a fresh node (``renew``), and nothing else does."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from typing import Any

import can
import pytest

from aeb_hil.bus.lockstep import serve
from aeb_hil.bus.schedule import Schedule
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import RunCommand

_channels = itertools.count()


class Probe:
    """A node that counts what it received and how often it ticked."""

    def __init__(self, name: int) -> None:
        self.name = name
        self.codec = Codec()
        self.ticks: list[int] = []
        self.received = 0

    def receive(self, msg: can.Message, now_ns: int) -> None:
        self.received += 1

    def tick(self, now_ns: int) -> None:
        self.ticks.append(now_ns)


class Plant:
    """The master's side, by hand."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.codec = Codec()

    def tick(self, step: int, run_id: int) -> can.Message | None:
        self.bus.send(self.codec.encode("HIL_Tick", {"Step": step, "RunId": run_id}))
        return self.answer()

    def control(self, command: int, run_id: int) -> None:
        self.bus.send(
            self.codec.encode(
                "HIL_RunControl", {"Command": command, "ScenarioId": 0, "RunId": run_id}
            )
        )

    def answer(self, timeout: float = 2.0) -> can.Message | None:
        done = self.codec.frame_id("HIL_TickDone")
        while (msg := self.bus.recv(timeout=timeout)) is not None:
            if msg.arbitration_id == done:
                return msg
        return None

    def answered(self, step: int, run_id: int) -> bool:
        msg = self.tick(step, run_id)
        if msg is None:
            return False
        frame = self.codec.decode(msg)
        assert frame is not None
        return (int(frame.signals["Step"]), int(frame.signals["RunId"])) == (step, run_id)


@pytest.fixture
def bench() -> Iterator[tuple[Plant, list[Probe], threading.Event, threading.Thread]]:
    channel = f"reset-{next(_channels)}"
    with (
        can.Bus(interface="virtual", channel=channel) as plant_bus,
        can.Bus(interface="virtual", channel=channel) as node_bus,
    ):
        nodes = [Probe(0)]

        def renew() -> Any:
            nodes.append(Probe(len(nodes)))
            return nodes[-1]

        stop = threading.Event()
        schedule = Schedule((), 10)
        thread = threading.Thread(
            target=serve,
            args=(nodes[0], node_bus, Codec(), schedule, stop),
            kwargs={"renew": renew},
            daemon=True,
        )
        thread.start()
        yield Plant(plant_bus), nodes, stop, thread
        stop.set()
        thread.join(timeout=5)


def test_reset_of_the_run_brings_a_fresh_node_at_the_next_handshake(bench) -> None:
    plant, nodes, _, thread = bench
    assert plant.answered(0, 7) and plant.answered(10, 7) and plant.answered(20, 7)
    assert len(nodes[0].ticks) == 2
    plant.control(RunCommand.RESET, 7)
    # between runs: the old run's clock moves nothing, nobody answers
    plant.bus.send(plant.codec.encode("HIL_Tick", {"Step": 30, "RunId": 7}))
    assert plant.answer(timeout=0.3) is None
    assert len(nodes) == 1
    # the next run's handshake: a new node, from step 0, answering the new RunId
    assert plant.answered(0, 9) and plant.answered(10, 9)
    assert len(nodes) == 2 and len(nodes[1].ticks) == 1 and len(nodes[0].ticks) == 2
    assert thread.is_alive()


def test_reset_of_another_run_is_ignored(bench) -> None:
    plant, nodes, _, _ = bench
    assert plant.answered(0, 7) and plant.answered(10, 7)
    plant.control(RunCommand.RESET, 8)  # not this run's
    assert plant.answered(20, 7)
    assert plant.tick(0, 9) is None  # a handshake of another run does not take the node over
    assert len(nodes) == 1 and len(nodes[0].ticks) == 2


def test_stop_still_ends_a_node_that_could_serve_more_runs(bench) -> None:
    plant, _, _, thread = bench
    assert plant.answered(0, 7)
    plant.control(RunCommand.STOP, 7)
    thread.join(timeout=5)
    assert not thread.is_alive()


def test_without_renew_reset_is_ignored() -> None:
    """A node started for one run (the old contract) goes on with its run after a Reset."""
    channel = f"reset-{next(_channels)}"
    with (
        can.Bus(interface="virtual", channel=channel) as plant_bus,
        can.Bus(interface="virtual", channel=channel) as node_bus,
    ):
        node = Probe(0)
        stop = threading.Event()
        thread = threading.Thread(
            target=serve, args=(node, node_bus, Codec(), Schedule((), 10), stop), daemon=True
        )
        thread.start()
        plant = Plant(plant_bus)
        try:
            assert plant.answered(0, 7)
            plant.control(RunCommand.RESET, 7)
            assert plant.answered(10, 7)
            assert len(node.ticks) == 1
        finally:
            stop.set()
            thread.join(timeout=5)
