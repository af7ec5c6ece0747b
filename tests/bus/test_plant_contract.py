"""The plant's side of the DUT contract on python-can's virtual bus: the Decel actuation path,
DUT faults, and what makes a run INVALID (another sender of the bench's or the DUT's frames)."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from aeb_hil.bus.clock import NS_PER_MS
from aeb_hil.bus.engine import Lateness
from aeb_hil.bus.lockstep import LockstepError, LockstepMaster
from aeb_hil.dbc.codec import Codec
from aeb_hil.plant.cli import RealtimeStats, _judge_realtime
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.node import PlantNode

CONFIG = PlantConfig(ego_speed_mps=50 / 3.6, target_speed_mps=20 / 3.6, seed=3)


def _request(codec: Codec, *, pedal: float = 0.0, decel: float = 0.0, mode: int = 0) -> can.Message:
    active = pedal > 0 or decel > 0
    return codec.encode(
        "AEB_BrakeRequest",
        {
            "BrakeRequestActive": int(active),
            "ThrottleCut": int(active),
            "WarningRequest": 0,
            "DecelRequest": decel,
            "BrakePedalCmd": pedal,
            "AebState": 3 if active else 1,
            "AebStage": 0,
            "ActiveSystem": 1,
            "ActuationMode": mode,
        },
    )


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"contract-{uuid.uuid4().hex}"
    with (
        can.Bus(interface="virtual", channel=channel) as plant_bus,
        can.Bus(interface="virtual", channel=channel) as dut_bus,
    ):
        yield plant_bus, dut_bus


def _drive(
    plant: PlantNode,
    dut_bus: can.BusABC,
    until_s: float,
    dut: Callable[[float], list[can.Message]],
) -> None:
    """Step the plant, the DUT's frames sent at each tick (the inprocess order)."""
    schedule = plant.schedule
    plant.publish(plant.k, schedule.frames_due(plant.k))
    while plant.now_s < until_s and not plant.finished:
        if schedule.tick_due(plant.k):
            for msg in dut(plant.now_s):
                dut_bus.send(msg)
            plant.poll()
        while dut_bus.recv(timeout=0) is not None:
            pass
        plant.advance()
        plant.publish(plant.k, schedule.frames_due(plant.k))


def test_decel_mode_brakes_to_the_requested_deceleration(buses) -> None:
    plant_bus, dut_bus = buses
    plant = PlantNode(plant_bus, Codec(), CONFIG)
    dut = Codec()
    decel = []

    def ecu(t: float) -> list[can.Message]:
        decel.append((t, -plant.vehicle.accel_mps2))
        return [_request(dut, decel=6.0 if t >= 0.5 else 0.0, mode=1)]

    _drive(plant, dut_bus, 1.5, ecu)
    steady = [a for t, a in decel if 0.9 <= t <= 1.4]
    assert np.mean(steady) == pytest.approx(6.0, rel=0.05)
    assert plant.truth()["dut_faults"] == []


def test_decel_mode_ignores_the_pedal_and_pedal_mode_ignores_the_decel(buses) -> None:
    plant_bus, dut_bus = buses
    plant = PlantNode(plant_bus, Codec(), CONFIG)
    dut = Codec()
    _drive(plant, dut_bus, 1.0, lambda t: [_request(dut, pedal=1.0, mode=1)])  # inactive decel
    _drive(plant, dut_bus, 2.0, lambda t: [_request(dut, decel=10.0, mode=0)])  # pedal 0
    assert max(plant.truth()["master_pressure_bar"]) < 0.5


def test_a_second_sender_of_the_brake_request_makes_the_run_invalid(buses) -> None:
    plant_bus, dut_bus = buses
    plant = PlantNode(plant_bus, Codec(), CONFIG)
    genuine, forged = Codec(), Codec()
    _drive(plant, dut_bus, 0.5, lambda t: [_request(genuine), _request(forged, pedal=1.0)])
    reasons = plant.truth()["invalid_reasons"]
    assert any("second sender" in r for r in reasons), reasons


def test_another_sender_of_the_benchs_own_frames_makes_the_run_invalid(buses) -> None:
    plant_bus, dut_bus = buses
    plant = PlantNode(plant_bus, Codec(), CONFIG)
    esc = Codec()
    foreign = esc.encode(
        "ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": 3.0}
    )
    dut = Codec()
    _drive(plant, dut_bus, 0.2, lambda t: [_request(dut), foreign] if t == 0.1 else [_request(dut)])
    reasons = plant.truth()["invalid_reasons"]
    assert reasons == ["another sender of ESC_VehicleSpeed (0x0C0) is on the bus"]


def test_bad_frames_of_the_dut_are_faults(buses) -> None:
    plant_bus, dut_bus = buses
    plant = PlantNode(plant_bus, Codec(), CONFIG)
    dut = Codec()

    def ecu(t: float) -> list[can.Message]:
        msg = _request(dut)
        if t >= 0.3:
            msg.data[0] ^= 0x5A  # a bad CRC from 0.3 s on
        return [msg]

    _drive(plant, dut_bus, 0.5, ecu)
    faults = {f["kind"]: f for f in plant.truth()["dut_faults"]}
    assert set(faults) == {"e2e", "timeout"}
    assert faults["e2e"]["t_s"] == pytest.approx(0.3)
    # the last good frame came at 0.29 s; 30 ms later it is still fresh, 31 ms later not
    assert faults["timeout"]["t_s"] == pytest.approx(0.321)


@pytest.mark.parametrize(
    ("late_ms", "slowdown", "expect"),
    [
        ([0.1] * 100, 1.0, []),
        ([0.1] * 99 + [10.0], 1.0, []),  # exactly one ECU period late is still in bound
        ([0.1] * 99 + [10.5], 1.0, ["realtime overrun: 1 of 100"]),
        ([0.1] * 100, 1.05, ["1.05x slower than real time"]),
    ],
)
def test_realtime_that_is_not_real_time_is_invalid(
    late_ms: list[float], slowdown: float, expect: list[str]
) -> None:
    plant = PlantNode(None, Codec(), CONFIG)
    late = Lateness(2 * NS_PER_MS)
    for x in late_ms:
        late.add(round(x * NS_PER_MS))
    _judge_realtime(plant, RealtimeStats(lateness=late, wall_s=10.0 * slowdown, sim_s=10.0))
    reasons = plant.bench.as_list()
    assert len(reasons) == len(expect)
    for reason, text in zip(reasons, expect, strict=True):
        assert text in reason
    assert plant.realtime is not None and plant.realtime["slowdown"] == pytest.approx(slowdown)


def test_lockstep_accepts_the_dut_as_ecu_or_dut_and_only_this_run(buses) -> None:
    plant_bus, dut_bus = buses
    codec, dut = Codec(), Codec()
    foreign: list[str] = []
    master = LockstepMaster(
        plant_bus, codec, lambda m, t: None, run_id=77, tick_timeout_s=0.3,
        on_foreign=foreign.append,
    )  # fmt: skip

    def answer(node_id: int, run_id: int) -> None:
        msg = dut_bus.recv(timeout=1.0)
        assert msg is not None
        step = int(dut.decode(msg).signals["Step"])  # type: ignore[union-attr]
        dut_bus.send(dut.encode("HIL_TickDone", {"Step": step, "NodeId": node_id, "RunId": run_id}))

    for step, node_id in ((10, 1), (20, 3)):  # each step is answered once (issue 13)
        responder = threading.Thread(target=answer, args=(node_id, 77))
        responder.start()
        master.exchange(step)
        responder.join()
    assert not foreign
    responder = threading.Thread(target=answer, args=(3, 5))
    responder.start()
    with pytest.raises(LockstepError, match="no HIL_TickDone"):
        master.exchange(30)
    responder.join()
    assert foreign and "another run" in foreign[0]
