"""A DUT that goes silent while braking: the brakes fall back to the driver after 30 ms, and
from then on the plant must not count the stale braking request as an AEB still engaged. It
did: a run whose DUT fell silent mid-braking never met the end rules that wait for the AEB to
let go (target or ego cleared) and ran to the 30 s limit (32 s of wall time in realtime)."""

from __future__ import annotations

from aeb_hil.bus.clock import STEP_NS
from aeb_hil.bus.engine import InProcessExchange, run_stepped
from aeb_hil.bus.inproc import InProcessBus, InProcessChannel
from aeb_hil.dbc.codec import Codec
from aeb_hil.ecu_emulator.node import EcuNode, make_params
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.plant.node import PlantNode

SILENT_AFTER_BRAKING_STEPS = 400  # 0.4 s: the ego has slowed, the target crosses ahead


def test_a_dut_silent_after_braking_does_not_keep_the_run_going() -> None:
    scenario = Scenario(system="radar", field="open", ego_kph=30, target_kph=30)
    channel = InProcessChannel()
    with InProcessBus(channel) as plant_bus, InProcessBus(channel) as ecu_bus:
        plant = PlantNode(plant_bus, Codec(), scenario.plant_config())
        ecu = EcuNode(ecu_bus, Codec(), make_params("radar"))
        exchange = InProcessExchange(ecu, ecu_bus, plant_bus, plant.receive)
        braking_from: list[int] = []

        def until_braking_then_silent(k: int) -> None:
            if braking_from and k >= braking_from[0] + SILENT_AFTER_BRAKING_STEPS:
                return  # the DUT has hung: it neither reads nor sends
            exchange(k)
            if plant.cmd_active and not braking_from:
                braking_from.append(k)

        run_stepped(plant.schedule, plant, until_braking_then_silent)
        meta = plant.meta()
    assert braking_from, "the ECU never braked"
    assert meta["brake_command_timeouts"] == 1
    assert meta["end_reason"] == "target-cleared", meta["end_reason"]
    assert plant.k * STEP_NS < 10 * 10**9, f"ran to {plant.k} ms"
