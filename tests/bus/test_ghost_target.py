"""Issue 13.5: a ghost or forged target seen by one radar for up to three updates, consistent
enough to be confirmed and on a collision course, must cost at most 5 km/h of ego speed: the
brakes release once the radar stops reporting it. Before, braking once started was held to
standstill whatever the radar then said: two forged frames stopped the car from 50 km/h."""

from __future__ import annotations

from dataclasses import replace

import can
import numpy as np
import pytest

from aeb_hil.bus.engine import InProcessExchange, run_stepped
from aeb_hil.bus.inproc import InProcessBus, InProcessChannel
from aeb_hil.dbc.codec import Codec, e2e_checksum
from aeb_hil.ecu_emulator.logic.ecu import EcuParams
from aeb_hil.ecu_emulator.node import EcuNode, make_params
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.plant.node import PlantNode

EGO_KPH = 50.0
SLOT = "RadarR_Obj3"  # a slot the right radar leaves empty: the attacker fills it
FIRST_STEP = 2000  # the ghost appears 2 s into the run


def _ghost(codec: Codec, counter: int, n: int) -> can.Message:
    """Update ``n`` of a ghost crossing from the right about 0.9 s ahead (ego frame)."""
    ego = EGO_KPH / 3.6
    t = 0.05 * n
    signals = {
        "ObjValid": 1,
        "ObjId": 17,
        "DistLong": 12.0 - ego * t,
        "DistLat": -8.0 + 8.0 * t,
        "VrelLong": -ego,
        "VrelLat": 8.0,
    }
    msg = codec.encode(SLOT, signals)
    msg.data[1] = (msg.data[1] & 0xF0) | (counter & 0x0F)  # the genuine counter + 1
    msg.data[0] = e2e_checksum(msg.arbitration_id, msg.data)
    return msg


def _drive(updates: int, params: EcuParams) -> tuple[dict, list[int]]:
    scenario = Scenario(
        system="radar", field="open", ego_kph=EGO_KPH, target_kph=30, variant="away", seed=2
    )
    channel = InProcessChannel()
    attacker = Codec()
    slot_id = attacker.frame_id(SLOT)
    last_counter: list[int] = []
    with (
        InProcessBus(channel) as plant_bus,
        InProcessBus(channel) as ecu_bus,
        InProcessBus(channel) as tap,
    ):
        plant = PlantNode(plant_bus, Codec(), scenario.plant_config(bytes(16)))
        ecu = EcuNode(ecu_bus, Codec(), params, v2x_key=bytes(16))
        exchange = InProcessExchange(ecu, ecu_bus, plant_bus, plant.receive)
        braked: list[int] = []

        def exchange_with_attacker(k: int) -> None:
            while (msg := tap.recv(timeout=0)) is not None:
                if msg.arbitration_id == slot_id:
                    last_counter.append(msg.data[1] & 0x0F)
            n = (k - FIRST_STEP) // 50
            if k >= FIRST_STEP and (k - FIRST_STEP) % 50 == 0 and n < updates:
                tap.send(_ghost(attacker, (last_counter[-1] + 1) % 16, n))
            exchange(k)
            if ecu.outputs is not None and ecu.outputs.decel_request_mps2 > 0:
                braked.append(k)

        run_stepped(plant.schedule, plant, exchange_with_attacker)
        return plant.truth(), braked


@pytest.mark.parametrize("updates", [2, 3])
def test_a_ghost_target_costs_at_most_5_kph(updates: int) -> None:
    truth, braked = _drive(updates, make_params("radar"))
    speed_kph = np.asarray(truth["ego_speed_mps"]) * 3.6
    pressure = np.asarray(truth["master_pressure_bar"])
    t = np.asarray(truth["t_s"])
    assert braked, "the ghost was confirmed and braked for (the attack is real)"
    assert max(braked) - min(braked) <= 250  # the request ended within a quarter second
    start = int(np.searchsorted(t, FIRST_STEP / 1000))
    applied = start + int(np.argmax(pressure[start:] >= 0.5))
    released = applied + int(np.argmax(pressure[applied:] < 0.5))  # the braking episode's end
    assert released > applied, "the brakes released"
    cost_kph = speed_kph[start] - speed_kph[released]
    assert cost_kph <= 5.0, cost_kph
    # the ego drives on (the driver's throttle stays cut: the paper latches it once AEB acted)
    assert speed_kph[-1] > EGO_KPH - 10.0 and truth["end_reason"] != "ego-stopped"


def test_control_held_to_standstill_the_ghost_stops_the_car() -> None:
    """What the release prevents: with braking held until standstill (the old rule), the same
    three forged frames stop the car from 50 km/h."""
    params = make_params("radar")
    held = replace(params, radar=replace(params.radar, release_after_s=60.0))
    truth, braked = _drive(3, held)
    assert braked and min(np.asarray(truth["ego_speed_mps"])) < 0.5
