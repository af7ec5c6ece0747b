"""Issue 13: a local attacker on the bench's bus during a real multi-process lockstep run
(loopback only, a broker of the test's own). Every attack ends the run INVALID with the foreign
sender named: never a clean verdict, never a crashed ECU."""

from __future__ import annotations

import threading
from collections.abc import Callable

import can
import pytest

from aeb_hil.bus.broker import BrokerProcess
from aeb_hil.bus.config import BusConfig, open_bus
from aeb_hil.dbc.codec import Codec
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run

pytestmark = pytest.mark.slow

ATTACK_AT_STEP = 1500  # 1.5 s into the run


Attack = Callable[[can.BusABC, Codec, int, int], None]  # (bus, codec, step, run_id)


def _attacker(url: str, attack: Attack, done: threading.Event, until: threading.Event) -> None:
    """Listen to the run; from ATTACK_AT_STEP on, attack at every tick (or once)."""
    codec = Codec()
    tick_id = codec.frame_id("HIL_Tick")
    with open_bus({"interface": "remote", "channel": url}) as bus:
        while not until.is_set():
            msg = bus.recv(timeout=0.1)
            if msg is None or msg.arbitration_id != tick_id:
                continue
            tick = codec.decode(msg)
            if tick is None or not tick.fresh:
                continue
            step, run_id = int(tick.signals["Step"]), int(tick.signals["RunId"])
            if step >= ATTACK_AT_STEP:
                attack(bus, codec, step, run_id)
                done.set()


def _once(attack: Attack) -> Attack:
    fired = threading.Event()

    def wrapper(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
        if not fired.is_set():
            fired.set()
            attack(bus, codec, step, run_id)

    return wrapper


def _tick_freeze(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
    bus.send(codec.encode("HIL_Tick", {"Step": 0xFFFFFFFF, "RunId": run_id}))


def _done_ahead(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
    bus.send(codec.encode("HIL_TickDone", {"Step": step, "NodeId": 1, "RunId": run_id}))


def _run_control_stop(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
    bus.send(codec.encode("HIL_RunControl", {"Command": 2, "ScenarioId": 0, "RunId": run_id}))


_brake_codec = Codec()


def _forged_brake(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
    bus.send(
        _brake_codec.encode(
            "AEB_BrakeRequest",
            {
                "BrakeRequestActive": 1,
                "ThrottleCut": 1,
                "WarningRequest": 0,
                "DecelRequest": 10.0,
                "BrakePedalCmd": 1.0,
                "AebState": 3,
                "AebStage": 3,
                "ActiveSystem": 1,
                "ActuationMode": 0,
            },
        )
    )


def _junk_v2x(bus: can.BusABC, codec: Codec, step: int, run_id: int) -> None:
    bus.send(codec.encode("V2X_RemotePos", {"VehicleId": 1, "PosX": 0.0, "PosY": -10.0}))
    bus.send(codec.encode("V2X_MapAuth", {"AuthTarget": 2, "Freshness": 12345, "Mac": 1}))


@pytest.mark.parametrize(
    ("attack", "reason"),
    [
        (_once(_tick_freeze), "another sender of HIL_Tick"),
        (_done_ahead, "HIL_TickDone"),
        (_once(_run_control_stop), "another sender of HIL_RunControl"),
        (_forged_brake, "second sender"),
        (_once(_junk_v2x), "another sender of V2X_"),
    ],
    ids=["tick-freeze", "done-ahead", "run-control-stop", "forged-brake-request", "junk-v2x"],
)
def test_an_attack_makes_the_run_invalid_never_a_verdict(attack: Attack, reason: str) -> None:
    scenario = Scenario(
        system="type-a", field="obstructed", ego_kph=60, target_kph=60, mode="lockstep"
    )
    with BrokerProcess.start() as broker:
        config = BusConfig({"interface": "remote", "channel": broker.url}, origin="arguments")
        done, until = threading.Event(), threading.Event()
        thread = threading.Thread(
            target=_attacker, args=(broker.url, attack, done, until), daemon=True
        )
        thread.start()
        try:
            record = run(scenario, bus_config=config, start_timeout_s=10).record
        finally:
            until.set()
            thread.join(5)
    assert done.is_set(), "the attack never fired"
    assert record["verdict"] == "INVALID", record["verdict_reason"]
    assert not record["valid"] and not record["passed"]
    assert any(reason in text for text in record["invalid_reasons"]), record["invalid_reasons"]
    # the ECU survived: whatever ended the run, it was not a crash of the receive path
    assert not any("Traceback" in f["detail"] for f in record["dut_faults"])
