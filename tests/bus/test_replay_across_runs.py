"""Issue 13.2: V2X frames recorded in one run and replayed into the next, under a key that is
configuration, must not verify. Run A (a real crossing target, recorded); run B (the target
drives away) with run A's remote-vehicle frames replayed onto its bus at the same times: with
the freshness store the ECU rejects every replay and does not brake; without it (the control)
the same replay makes Type A brake for a target that is driving away."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import can
import pytest

from aeb_hil.bus.engine import InProcessExchange, run_stepped
from aeb_hil.bus.inproc import InProcessBus, InProcessChannel
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import AUTH_FRAME, FreshnessStore
from aeb_hil.ecu_emulator.node import EcuNode, make_params
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.verdict import judge
from aeb_hil.plant.node import PlantNode

KEY = bytes(range(0x10, 0x30))
V2X_NAMES = ("V2X_RemotePos", "V2X_RemoteMotion", AUTH_FRAME[1])  # the remote vehicle's


def _run(
    scenario: Scenario, store_dir: Path | None, replay: list[tuple[int, can.Message]] = ()
) -> tuple[dict, EcuNode, list[tuple[int, can.Message]]]:
    """One inprocess run with the configured KEY; ``replay`` frames sent at their steps."""
    channel = InProcessChannel()
    codec = Codec()
    v2x_ids = {codec.frame_id(n) for n in V2X_NAMES}
    recorded: list[tuple[int, can.Message]] = []
    with (
        InProcessBus(channel) as plant_bus,
        InProcessBus(channel) as ecu_bus,
        InProcessBus(channel) as tap,
    ):
        plant = PlantNode(
            plant_bus,
            Codec(),
            dataclasses.replace(scenario.plant_config(KEY)),
            FreshnessStore(KEY, store_dir) if store_dir else None,
        )
        ecu = EcuNode(
            ecu_bus,
            Codec(),
            make_params(scenario.system),
            v2x_key=KEY,
            freshness=FreshnessStore(KEY, store_dir) if store_dir else None,
        )
        pending = sorted(replay, key=lambda item: item[0])
        exchange = InProcessExchange(ecu, ecu_bus, plant_bus, plant.receive)

        def exchange_with_attacker(k: int) -> None:
            while pending and pending[0][0] <= k:
                tap.send(pending.pop(0)[1])  # the attacker's frames reach the ECU (and plant)
            while (msg := tap.recv(timeout=0)) is not None:
                if msg.arbitration_id in v2x_ids:
                    recorded.append((k, msg))
            exchange(k)

        run_stepped(plant.schedule, plant, exchange_with_attacker)
        return {**judge(plant.truth()), **plant.meta()}, ecu, recorded


@pytest.fixture
def recorded_run_a(tmp_path: Path) -> list[tuple[int, can.Message]]:
    _, ecu, recorded = _run(
        Scenario(system="type-a", field="obstructed", ego_kph=60, target_kph=60), tmp_path
    )
    assert ecu.secoc.accepted > 20 and not ecu.secoc.rejected
    return recorded


# run B: the target drives away and none of its own V2V messages get through (5G loss 1.0), so
# only the attacker's recorded ones can describe it; the friction map still flows
AWAY = Scenario(system="type-a", field="open", ego_kph=60, target_kph=60, variant="away", loss=1.0)


def test_a_replay_into_the_next_run_is_rejected(
    recorded_run_a: list[tuple[int, can.Message]], tmp_path: Path
) -> None:
    verdict, ecu, _ = _run(AWAY, tmp_path, replay=recorded_run_a)
    replayed_auths = sum(
        1
        for _, m in recorded_run_a
        if m.arbitration_id in {ecu.codec.frame_id(n) for n in AUTH_FRAME.values()}
    )
    # every replayed authenticator was rejected: its freshness is older than run B's first one
    rejected = sum(ecu.secoc.rejected.values())
    assert rejected >= replayed_auths > 20
    assert set(ecu.secoc.rejected) <= {"replayed", "bad-mac", "freshness-out-of-window"}
    assert not verdict["aeb_activated"]
    # and the ECU said so: AEB_Status.FaultFlags SECURITY, which the result carries
    assert "security" in verdict["ecu_fault_flags"], verdict["ecu_fault_flags"]


def test_control_without_the_store_the_same_replay_makes_it_brake(
    recorded_run_a: list[tuple[int, can.Message]],
) -> None:
    verdict, ecu, _ = _run(AWAY, None, replay=recorded_run_a)
    assert ecu.secoc.accepted > 0  # the attack the store defeats
    assert verdict["aeb_activated"]
    assert "security" not in verdict["ecu_fault_flags"]
