"""Issue 17: results that were artefacts of the set-up, not of the logic (inprocess runs)."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.ecu_emulator.friction import (
    FrictionEstimate,
    FrictionEstimator,
    FrictionMeasurement,
)
from aeb_hil.ecu_emulator.logic.type_b import TypeBParams
from aeb_hil.ecu_emulator.trust import TrustParams
from aeb_hil.hil_runner.commands import format_verdict
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run
from aeb_hil.hil_runner.verdict import SETUP_TRIGGER_S, setup_problems
from aeb_hil.units import GRAVITY_MPS2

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


# --- Type B as the paper draws it; an estimator that knows what it does not know -------------
JERK_STEP = TypeBParams().jerk_limit_mps3 * 0.01  # per ECU cycle


def _type_b(mu: float, mu_map: float | None = None) -> dict:
    kw: dict = {
        "system": "type-b",
        "field": "obstructed",
        "mu": mu,
        "ego_kph": 60,
        "target_kph": 60,
    }
    if mu_map is not None:
        kw["mu_map"] = mu_map
    result = run(Scenario(**kw))
    req = np.asarray(result.truth["decel_request_mps2"])
    active = np.asarray(result.truth["brake_request_active"]) > 0
    both = active[1:] & active[:-1]
    return {
        "record": result.record,
        "truth": result.truth,
        "peak": float(req.max()),
        "max_step": float(np.abs(np.diff(req))[both].max()),
    }


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_type_b_is_smooth_to_standstill_with_the_full_ecu(mu: float) -> None:
    """17.2, done when: first request after >= 1 s, peak <= 0.85 mu g, no step above the jerk
    bound (it used to latch to the 10 m/s^2 ceiling with 1.3-3 m to go in 8 of 8 runs)."""
    r = _type_b(mu)
    rec = r["record"]
    assert rec["verdict"] == "PASS" and rec["request_start_s"] >= 1.0
    assert r["peak"] <= 0.85 * mu * GRAVITY_MPS2
    assert r["max_step"] <= JERK_STEP + 1e-6
    assert rec["ecu_stages"] == ["type-b-profile"]  # never escalated


@pytest.fixture
def estimates(monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, FrictionEstimate]]:
    rows: list[tuple[float, FrictionEstimate]] = []
    update = FrictionEstimator.update

    def recording(self: FrictionEstimator, m: FrictionMeasurement) -> FrictionEstimate:
        est = update(self, m)
        rows.append((m.time_s, est))
        return est

    monkeypatch.setattr(FrictionEstimator, "update", recording)
    return rows


@pytest.mark.parametrize(
    ("system", "mu", "mu_map"),
    [("type-b", 0.85, None), ("type-a", 0.85, None), ("type-b", 0.4, 0.6)],
)
def test_no_confident_wrong_friction_estimate_in_the_closed_loop(
    system: str, mu: float, mu_map: float | None, estimates: list
) -> None:
    """17.3: below the tyre's peak the estimator reported 0.41-0.47 with confidence 0.91-0.98
    on a 0.85 road and 0.31 with 0.8 on a 0.4 one (snow/ice shapes fit low-slip data)."""
    kw = {"system": system, "field": "obstructed", "mu": mu, "ego_kph": 60, "target_kph": 60}
    if mu_map is not None:
        kw["mu_map"] = mu_map
    run(Scenario(**kw))
    trusted = TrustParams().min_confidence
    confident = [e for _, e in estimates if e.known and e.confidence >= trusted]
    wrong = [
        (round(e.mu, 3), round(e.confidence, 2)) for e in confident if abs(e.mu - mu) > 0.1 * mu
    ]
    assert wrong == []
    assert len(estimates) > 100  # the estimator did run


def test_an_optimistic_map_is_capped_by_the_tyres_and_type_b_brakes_at_the_limit(
    estimates: list,
) -> None:
    """The paper's map-0.6-on-0.4 case: once the tyres have shown that the road cannot give
    the planned 0.6, the maximum possible deceleration is reached as fast as possible: 90 % of
    mu g within 0.35 s (50 ms debounce + the 25 m/s^3 ramp + 0.12 s of brake) of the upper bound
    falling below the plan."""
    r = _type_b(0.4, mu_map=0.6)
    rec = r["record"]
    assert rec["verdict"] == "PASS" and "type-b-escalation" in rec["ecu_stages"]
    assert r["max_step"] <= JERK_STEP + 1e-6
    below = [
        t
        for t, e in estimates
        if e.known and e.mu_upper_bound is not None and e.mu_upper_bound < 0.6 - 0.05
    ]
    assert below, "the tyres never showed the map was optimistic"
    t_s = np.asarray(r["truth"]["t_s"])
    decel = -np.asarray(r["truth"]["ego_accel_mps2"])
    at_limit = t_s[(decel >= 0.9 * 0.4 * GRAVITY_MPS2) & (t_s > below[0])]
    assert at_limit.size and at_limit[0] - below[0] <= 0.35


@pytest.mark.parametrize("system", ["type-a", "type-b"])
def test_the_connected_systems_work_on_standalone_gnss(system: str) -> None:
    """17.5: standalone GNSS used to report 11.2 m, above the ECU's 2 m limit, so both
    connected systems faulted and Type A collided at 57.8 km/h. With the errors correlated over
    minutes and common to both cars, and the gate judging a standalone fix as such, they work."""
    record = run(
        Scenario(
            system=system,
            field="obstructed",
            mu=0.85,
            ego_kph=60,
            target_kph=60,
            gnss_mode="standalone",
        )
    ).record
    assert record["verdict"] == "PASS", record["verdict_reason"]
    assert "gnss" not in record["ecu_fault_flags"]
