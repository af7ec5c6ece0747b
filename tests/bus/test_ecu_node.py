"""The ECU node on python-can's virtual bus: fed E2E frames of a crossing target on simulated
time, observed through cantools' Tester."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import cantools
import pytest

from aeb_hil.dbc.codec import VEHICLE_DBC, Codec
from aeb_hil.dbc.enums import AebState, FaultFlag
from aeb_hil.ecu_emulator.node import EcuNode, make_params

EGO_MPS = 40 / 3.6
TARGET_MPS = 30 / 3.6
COLLISION_S = 3.0  # both reach the crossing point at t = 3 s at constant speed
TICK_S = 0.01


@dataclass
class Bench:
    node: EcuNode
    node_bus: can.BusABC
    feeder_bus: can.BusABC
    tester: cantools.tester.Tester
    feeder: Codec


@pytest.fixture
def bench() -> Iterator[Bench]:
    channel = f"ecu-test-{uuid.uuid4().hex}"
    db = cantools.database.load_file(str(VEHICLE_DBC))
    with (
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as node_bus,
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as feeder_bus,
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as tester_bus,
    ):
        tester = cantools.tester.Tester("AEB_ECU", db, tester_bus, "")
        node = EcuNode(node_bus, Codec(), make_params("radar"))
        try:
            yield Bench(node, node_bus, feeder_bus, tester, Codec())
        finally:
            tester._notifier.stop()  # cantools offers no public way to stop its receive thread


def send_inputs(b: Bench, t: float, *, radar: bool = True, speed: bool = True) -> None:
    """Frames due at t for an ego at EGO_MPS and a target crossing from the right."""
    k = round(t / 0.001)
    send = b.feeder_bus.send
    enc = b.feeder.encode
    if speed and k % 10 == 0:
        send(enc("ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": EGO_MPS}))
        send(enc("ACU_IMU", {"LongAccel": 0.0, "LatAccel": 0.0, "YawRate": 0.0}))
    if radar and k % 50 == 0:
        remaining = COLLISION_S - t
        obj = {
            "ObjValid": 1,
            "ObjId": 7,
            "DistLong": EGO_MPS * remaining,
            "DistLat": -TARGET_MPS * remaining,
            "VrelLong": -EGO_MPS,
            "VrelLat": TARGET_MPS,
        }
        empty = {k2: 0 for k2 in obj}
        for prefix in ("RadarF", "RadarL", "RadarR"):
            for slot in range(4):
                seen = prefix == "RadarR" and slot == 0 and -obj["DistLat"] < 60
                send(enc(f"{prefix}_Obj{slot}", obj if seen else empty, saturate=True))


def tick(b: Bench, t: float) -> dict:
    while (msg := b.node_bus.recv(timeout=0)) is not None:
        b.node.receive(msg, round(t * 1e9))
    b.node.tick(round(t * 1e9))
    return b.tester.expect("AEB_BrakeRequest", None, timeout=2.0, discard_other_messages=False)


def run_until(b: Bench, end_s: float, **kwargs: bool) -> list[tuple[float, dict]]:
    out = []
    for k in range(round(end_s / 0.001)):
        t = k * 0.001
        send_inputs(b, t, **kwargs)
        if k and k % 10 == 0:
            out.append((t, tick(b, t)))
    return out


def test_brakes_when_ttc_drops_below_1_5_s(bench: Bench) -> None:
    history = run_until(bench, 2.5)
    braking = [t for t, sig in history if sig["BrakeRequestActive"]]
    assert braking, "the ECU never requested braking"
    first = braking[0]
    ttc_at_first = COLLISION_S - first
    # request when TTC < 1.5 s; radar frames come every 50 ms, the logic runs every 10 ms
    assert 1.5 - 0.06 - TICK_S <= ttc_at_first < 1.5
    before = [sig for t, sig in history if t < first]
    assert all(sig["AebState"] in ("Standby", "Warning") for sig in before)
    assert any(sig["WarningRequest"] for sig in before), "warning ahead of braking"
    last = history[-1][1]
    assert last["AebState"] == "Braking" and last["ThrottleCut"] == 1
    assert last["DecelRequest"] > 0 and 0 < last["BrakePedalCmd"] <= 1


def test_stale_inputs_stop_the_braking_and_report_a_fault(bench: Bench) -> None:
    history = run_until(bench, 2.2)
    assert history[-1][1]["BrakeRequestActive"] == 1
    # the speed frames stop: after the timeout (3 periods) there is no braking on stale data
    t0 = 2.2
    for k in range(1, 80):
        t = t0 + k * 0.001
        send_inputs(bench, t, speed=False)
        if k % 10 == 0:
            sig = tick(bench, t)
    assert sig["BrakeRequestActive"] == 0 and sig["DecelRequest"] == 0
    assert sig["AebState"] == "Fault"
    bench.tester.flush_input()
    for k in (80, 90):  # AEB_Status goes out every second tick
        tick(bench, t0 + k * 0.001)
    status = bench.tester.expect("AEB_Status", None, timeout=2.0, discard_other_messages=False)
    assert status["FaultFlags"] & FaultFlag.SPEED


def test_corrupted_frames_are_counted_and_not_used(bench: Bench) -> None:
    msg = bench.feeder.encode(
        "ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": 10.0}
    )
    msg.data[3] ^= 0x01
    bench.feeder_bus.send(msg)
    sig = tick(bench, 0.01)
    assert bench.node.rejected["bad-crc"] == 1
    assert bench.node.snapshot(10_000_000).ego_speed_mps is None
    assert sig["AebState"] in ("Fault", "Standby")


def test_recovers_when_good_frames_return(bench: Bench) -> None:
    run_until(bench, 0.5, speed=False)
    assert bench.node.outputs is not None and bench.node.outputs.state is AebState.FAULT
    for k in range(500, 700):
        t = k * 0.001
        send_inputs(bench, t)
        if k % 10 == 0:
            tick(bench, t)
    assert bench.node.outputs.state is not AebState.FAULT


def test_inputs_not_received_yet_are_no_fault_during_start_up(bench: Bench) -> None:
    """Issue 15.5: every trace began with AebState=Fault, FaultFlags=31 (speed, IMU, radar,
    GNSS, V2X) before the first inputs could arrive, and clean runs listed those flags."""
    startup = bench.node.node_params.startup_s
    t = 0.0
    while t < startup - 1e-9:
        sig = tick(bench, t)
        assert sig["AebState"] == "Standby" and sig["BrakeRequestActive"] == 0
        assert bench.node.outputs is not None and bench.node.outputs.fault_flags == 0
        t = round(t + TICK_S, 6)
    # still nothing after the start-up: now it is a fault, as before
    sig = tick(bench, t)
    assert sig["AebState"] == "Fault"
    assert bench.node.outputs is not None and bench.node.outputs.fault_flags & FaultFlag.SPEED
