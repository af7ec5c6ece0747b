"""Connected Type A: staged braking distance (μ-capped, actuator model) and its trigger."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest

from aeb_hil.dbc.enums import AebTrigger
from aeb_hil.ecu_emulator.logic.radar_aeb import RadarAebParams
from aeb_hil.ecu_emulator.logic.type_a import (
    TypeAParams,
    braking_distance_m,
    braking_distance_triggered,
    type_a_inputs,
)

KMH = 1.0 / 3.6
R = RadarAebParams()  # calibrated: stage re-evaluated from the current speed
# Fixed levels, stage chosen at brake start: the analytic integration checks below
R_FS = RadarAebParams(
    level_a_mps2=5.0, level_b_mps2=8.3, level_c_mps2=10.0, stage_from_start_speed=True
)
P = TypeAParams()
IDEAL = TypeAParams(
    actuator_dead_time_s=0.0, actuator_time_constant_s=0.0, integration_step_s=0.001
)
G = 9.81


def test_ideal_actuator_stage_a_is_v2_over_2a() -> None:
    v = 60 * KMH
    assert braking_distance_m(v, 0.85, R_FS, IDEAL) == pytest.approx(v * v / (2 * 5.0), abs=0.02)


def test_ideal_actuator_level_capped_by_mu_g() -> None:
    v = 60 * KMH
    expected = v * v / (2 * 0.4 * G)
    assert braking_distance_m(v, 0.4, R_FS, IDEAL) == pytest.approx(expected, abs=0.02)


def test_ideal_actuator_stage_b_includes_the_300_ms_level_a() -> None:
    v = 30 * KMH  # stage B: 300 ms at Level A (5.0), then Level B (8.3)
    v1 = v - 5.0 * 0.3
    expected = (v + v1) / 2 * 0.3 + v1 * v1 / (2 * 8.3)
    assert braking_distance_m(v, 0.85, R_FS, IDEAL) == pytest.approx(expected, abs=0.02)


def test_ideal_actuator_stage_c() -> None:
    v = 15 * KMH  # stage C: 10 m/s², capped at μ·g = 8.34 for μ = 0.85
    expected = v * v / (2 * 0.85 * G)
    assert braking_distance_m(v, 0.85, R_FS, IDEAL) == pytest.approx(expected, abs=0.02)


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_ideal_actuator_stepped_scheme_from_the_current_speed(mu: float) -> None:
    """Calibrated logic at 60 km/h: Level A down to v_a, Level B down to v_b (the 300 ms are
    long past), Level C to standstill, each capped at μ·g."""
    v, va, vb = 60 * KMH, R.speed_a_mps, R.speed_b_mps
    a, b, c = (min(lv, mu * G) for lv in (R.level_a_mps2, R.level_b_mps2, R.level_c_mps2))
    expected = (v * v - va * va) / (2 * a) + (va * va - vb * vb) / (2 * b) + vb * vb / (2 * c)
    assert braking_distance_m(v, mu, R, IDEAL) == pytest.approx(expected, abs=0.05)


def test_actuator_model_adds_dead_time_and_lag() -> None:
    v, a = 60 * KMH, 5.0
    td, tau = P.actuator_dead_time_s, P.actuator_time_constant_s
    # Step through dead time + first-order lag: the stop distance grows by v·(Td + τ) − a·τ²/2.
    expected = v * v / (2 * a) + v * (td + tau) - a * tau * tau / 2
    assert braking_distance_m(v, 0.85, R_FS, P) == pytest.approx(expected, abs=0.05)


@pytest.mark.parametrize(("mu", "paper_m"), [(0.85, 34.0), (0.4, 44.0)])
def test_sanity_against_the_paper_60_60_results(mu: float, paper_m: float) -> None:
    """Paper: at 60/60 braking started ~34 m (μ = 0.85) and ~44 m (μ = 0.4) before the conflict
    point. The calibrated k·BD + margin gives 36.2 m and 44.4 m (k and margin were fitted to
    the closed-loop brake starts, where the trigger fires ~1 m later; the levels to the radar
    maps); the closed loop itself is checked in tests/e2e/test_paper.py."""
    trigger_distance = P.safety_factor * braking_distance_m(60 * KMH, mu, R, P) + P.margin_m
    assert trigger_distance == pytest.approx(paper_m, rel=0.10)


def test_mu_dependence_matches_the_paper_ratio() -> None:
    """44 m / 34 m = 1.29: with the stepped scheme most of the ratio comes from the levels
    (1.23), not from k: Level B and C are capped at 0.4 g on the wet road, Level A is not."""
    ratio = braking_distance_m(60 * KMH, 0.4, R, P) / braking_distance_m(60 * KMH, 0.85, R, P)
    assert ratio == pytest.approx(44.0 / 34.0, rel=0.06)


def test_braking_distance_monotone_in_speed_and_mu() -> None:
    speeds = [v * KMH for v in range(5, 61, 5)]
    for mu in (0.3, 0.6, 0.9):
        bds = [braking_distance_m(v, mu, R, P) for v in speeds]
        assert all(b1 < b2 for b1, b2 in pairwise(bds))
    for v in speeds:
        assert braking_distance_m(v, 0.3, R, P) >= braking_distance_m(v, 0.9, R, P)


@pytest.mark.parametrize(
    ("v", "mu", "expected"),
    [
        (0.0, 0.8, 0.0),
        (-1.0, 0.8, 0.0),
        (10.0, 0.0, math.inf),
        (10.0, math.nan, math.inf),
        (math.nan, 0.8, math.inf),
    ],
)
def test_braking_distance_degenerate_inputs(v: float, mu: float, expected: float) -> None:
    assert braking_distance_m(v, mu, R, P) == expected


@pytest.mark.parametrize(
    ("bd", "distance", "expected"),
    [(30.0, 33.5, True), (30.0, 33.5 + 1e-9, False), (30.0, 10.0, True), (30.0, math.inf, False)],
)
def test_braking_distance_trigger_edge(bd: float, distance: float, expected: bool) -> None:
    # calibrated trigger: 1.1 * 30 + 0.5 = 33.5 m (inclusive)
    assert braking_distance_triggered(bd, distance, P) is expected


def test_type_a_triggers() -> None:
    v = 60 * KMH
    bd = braking_distance_m(v, 0.85, R, P)
    reach = P.safety_factor * bd + P.margin_m
    inp, got_bd = type_a_inputs(True, v, 2.0, [reach - 0.1], 0.85, R, P)
    assert inp.trigger == AebTrigger.BRAKING_DISTANCE and got_bd == pytest.approx(bd)
    inp, _ = type_a_inputs(True, v, 2.0, [reach + 0.1], 0.85, R, P)
    assert inp.trigger == AebTrigger.NONE and inp.warning  # TTC 2.0 < 2.5: warning only
    inp, _ = type_a_inputs(True, v, 1.4, [bd + 10.0], 0.85, R, P)
    assert inp.trigger == AebTrigger.TTC_V2X
    inp, none_bd = type_a_inputs(True, v, None, [], 0.85, R, P)  # no conflict: nothing
    assert inp.trigger == AebTrigger.NONE and none_bd is None


def test_unknown_map_mu_uses_default() -> None:
    v = 60 * KMH
    _, bd_none = type_a_inputs(True, v, None, [31.0], None, R, P)
    assert bd_none == pytest.approx(braking_distance_m(v, P.mu_default, R, P))


@pytest.mark.parametrize("distance_m", [36.0, 50.0, 100.0, 300.0])
def test_far_conflicts_skip_the_integration_without_changing_the_decision(
    distance_m: float,
) -> None:
    v = 60 * KMH
    inputs, bd = type_a_inputs(True, v, None, [distance_m], 0.85, R, P)
    full = braking_distance_m(v, 0.85, R, P)
    assert inputs.trigger == (
        AebTrigger.BRAKING_DISTANCE
        if P.safety_factor * full + P.margin_m >= distance_m
        else AebTrigger.NONE
    )
    assert bd is None or bd == pytest.approx(full)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"margin_m": -1.0}, "margin_m"),
        ({"safety_factor": 0.9}, "safety_factor"),
        ({"integration_step_s": 0.0}, "integration_step_s"),
        ({"actuator_time_constant_s": math.nan}, "actuator_time_constant_s"),
    ],
)
def test_params_validation(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TypeAParams(**kwargs)
