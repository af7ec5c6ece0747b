"""PASS / FAIL / INVALID from what happened (hil_runner/verdict.py)."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.hil_runner.verdict import ACTIVATION_PRESSURE_BAR, _activation_index, outcome

FAULT = {"t_s": 2.5, "kind": "timeout", "count": 1, "detail": "silence"}


@pytest.mark.parametrize(
    ("collision", "faults", "invalid", "activated", "nuisance", "verdict", "reason"),
    [
        (False, [], [], True, False, "PASS", "no collision"),
        (True, [], [], True, False, "FAIL", "collision at 12.0 km/h"),
        (False, [FAULT], [], True, False, "FAIL", "DUT fault timeout at 2.500 s"),
        (True, [FAULT], [], True, False, "FAIL", "DUT fault timeout"),  # the fault comes first
        (False, [], ["realtime overrun"], True, False, "INVALID", "realtime overrun"),
        (True, [FAULT], ["a foreign sender"], True, False, "INVALID", "a foreign sender"),
        (False, [], [], True, True, "FAIL", "braked in a scenario where it must not"),
        (False, [], [], False, True, "PASS", "no activation"),
    ],
)
def test_outcome_table(
    collision: bool,
    faults: list[dict],
    invalid: list[str],
    activated: bool,
    nuisance: bool,
    verdict: str,
    reason: str,
) -> None:
    got, text = outcome(
        collision, faults, invalid, activated=activated, nuisance=nuisance, impact_speed_kph=12.0
    )
    assert got == verdict and reason in text


def _truth(demand: list[float], pressure: list[float]) -> dict:
    return {
        "dut_brake_demand": np.asarray(demand),
        "master_pressure_bar": np.asarray(pressure),
        "brake_pedal_cmd": np.asarray(demand),
    }


def test_activation_is_pressure_the_dut_caused_not_a_flag() -> None:
    p = ACTIVATION_PRESSURE_BAR
    assert _activation_index(_truth([0, 0, 0], [0, 0, 0])) is None
    assert _activation_index(_truth([0, 1, 1, 1], [0, 0, p - 0.01, p])) == 3
    # pressure before the DUT asked is not its activation; a demand that moved no brake neither
    assert _activation_index(_truth([0, 0, 1, 1], [5, 5, 0, 0])) is None
