"""Issue 17: results that were artefacts of the set-up, not of the logic (inprocess runs)."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.hil_runner.commands import format_verdict
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run
from aeb_hil.hil_runner.verdict import SETUP_TRIGGER_S, setup_problems

TYPE_B_WET = {"system": "type-b", "field": "obstructed", "mu": 0.4, "ego_kph": 60, "target_kph": 60}


def test_a_run_that_starts_inside_the_trigger_range_is_an_invalid_set_up() -> None:
    """17.1: with the old 5 s lead Type B on a wet road brakes at once, so the 'braking distance'
    it reported (84.1 m) was the start distance."""
    record = run(Scenario(**TYPE_B_WET, lead_s=5.0)).record
    assert record["verdict"] == "INVALID"
    assert record["request_start_s"] < SETUP_TRIGGER_S
    assert any("set-up" in r and "--lead-s" in r for r in record["invalid_reasons"])


def test_with_the_ncap_lead_type_b_brakes_where_its_trigger_says() -> None:
    """The default lead is Euro NCAP's 8 s: the trigger fires by itself, 103 m out (a hand
    calculation of the exponential profile's start gives 104.8 m)."""
    record = run(Scenario(**TYPE_B_WET)).record
    assert record["verdict"] == "PASS", record["verdict_reason"]
    assert record["request_start_s"] > 1.0
    assert record["request_start_distance_m"] == pytest.approx(104.8, abs=2.5)


@pytest.mark.parametrize(
    ("request_start_s", "problems"),
    [(None, 0), (0.0, 1), (0.99, 1), (SETUP_TRIGGER_S, 0), (2.5, 0)],
)
def test_only_a_request_in_the_first_second_is_a_set_up_problem(
    request_start_s: float | None, problems: int
) -> None:
    verdict = {"request_start_s": request_start_s, "request_start_distance_m": 50.0}
    assert len(setup_problems(verdict, 8.0)) == problems


WET_WRONG_MAP = {
    "system": "type-a",
    "field": "obstructed",
    "mu": 0.4,
    "mu_map": 0.85,
    "ego_kph": 60,
    "target_kph": 60,
}


def _stage_drops(truth: dict) -> int:
    """How often the deceleration request fell while the DUT kept requesting braking."""
    req = np.asarray(truth["decel_request_mps2"])
    active = np.asarray(truth["brake_request_active"]) > 0
    both = active[1:] & active[:-1]
    return int(np.sum(both & (req[1:] < req[:-1] - 0.01)))


@pytest.mark.parametrize("mu_map", [0.4, 0.85], ids=["right-map", "optimistic-map"])
def test_type_a_on_a_wet_road_never_drops_a_stage_while_braking(mu_map: float) -> None:
    """17.4: the ESC's reference speed dips under ABS; the request used to flip 8 <-> 3.5 and
    10 <-> 8 m/s^2 in 10 ms blips around the band thresholds."""
    result = run(Scenario(**{**WET_WRONG_MAP, "mu_map": mu_map}))
    assert _stage_drops(result.truth) == 0


def test_a_run_without_contact_says_when_the_ego_entered_the_targets_path() -> None:
    """17.4: with an optimistic map the ego ends past the conflict point; it counts as no
    collision only because the target had gone, and the verdict says so."""
    record = run(Scenario(**WET_WRONG_MAP)).record
    assert not record["collision"] and record["stop_distance_m"] is None
    assert record["path_entry_speed_kph"] > 5.0
    text = format_verdict(record)
    assert "entered the target's path at" in text and "the target had gone" in text
