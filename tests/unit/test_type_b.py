"""Connected Type B: exponential profile solve (eq. 6.8-6.10), trigger, re-solve, μ correction."""

from __future__ import annotations

import math

import pytest

from aeb_hil.dbc.enums import AebStage, AebState, AebTrigger
from aeb_hil.ecu_emulator.logic.type_b import (
    TypeBConflict,
    TypeBInputs,
    TypeBParams,
    TypeBState,
    braking_request,
    level_for_final_decel,
    predict_after_lag,
    profile_stop_distance_m,
    rate_limited,
    solve_exp_profile,
    step_type_b,
    type_b_triggered,
)

KMH = 1.0 / 3.6
P = TypeBParams()
G = 9.81


@pytest.mark.parametrize(
    ("v", "d", "b"),
    [
        (60 * KMH, 20.0, 2.5),
        (60 * KMH, 40.0, 1.2),
        (30 * KMH, 10.0, 2.0),
        (10.0, 49.9, 1.0),
        (16.0, 0.5, 2.0),
    ],
)
def test_solution_satisfies_v_T_zero_and_s_T_d(v: float, d: float, b: float) -> None:
    sol = solve_exp_profile(v, d, b)
    assert sol is not None
    a, t_stop = sol.alpha_per_s, sol.stop_time_s
    e = math.exp(a * t_stop)
    assert v - b / a * (e - 1.0) == pytest.approx(0.0, abs=1e-9)  # eq. 6.9, v(T) = 0
    assert v * t_stop - b / a**2 * (e - 1.0) + b / a * t_stop == pytest.approx(d, rel=1e-9)  # 6.10
    assert sol.final_decel_mps2 == pytest.approx(b * e)  # eq. 6.8 at T
    assert profile_stop_distance_m(v, b, a) == pytest.approx(d, rel=1e-9)


def test_solution_by_numerical_integration_of_the_profile() -> None:
    v0, d, b = 60 * KMH, 25.0, 0.3 * 0.85 * G
    sol = solve_exp_profile(v0, d, b)
    assert sol is not None
    h, v, s, t = 1e-4, v0, 0.0, 0.0
    while v > 0.0:
        acc = b * math.exp(sol.alpha_per_s * t)
        s += v * h
        v -= acc * h
        t += h
    assert s == pytest.approx(d, abs=0.01)
    assert t == pytest.approx(sol.stop_time_s, abs=1e-3)


@pytest.mark.parametrize(
    ("v", "d", "b"),
    [
        (10.0, 50.0, 1.0),  # d = v²/2b exactly: constant b suffices, no α > 0
        (10.0, 80.0, 1.0),  # beyond the constant-deceleration distance
        (10.0, 0.0, 1.0),
        (10.0, -3.0, 1.0),
        (0.0, 10.0, 1.0),
        (10.0, 10.0, 0.0),
        (math.nan, 10.0, 1.0),
        (10.0, math.inf, 1.0),
        (1e6, 1e-9, 0.1),  # absurdly short: x beyond the bracket, no exception, no overflow
    ],
)
def test_no_solution_returns_none(v: float, d: float, b: float) -> None:
    assert solve_exp_profile(v, d, b) is None


def test_trigger_threshold_a_T_vs_a_max_mu_g_minus_a_tuned() -> None:
    v, mu = 60 * KMH, 0.85
    b = P.k_min * mu * G
    threshold = P.a_max * mu * G - P.a_tuned_mps2
    # Scan the distance downwards: the trigger flips exactly once, where |a(T)| crosses threshold.
    flips = []
    previous = False
    for i in range(2000, 0, -1):
        d = i * 0.05
        fired, prof = type_b_triggered(v, d, b, mu, P)
        if prof is not None:
            assert fired == (prof.final_decel_mps2 >= threshold)
        if fired != previous:
            flips.append(d)
            previous = fired
    assert len(flips) == 1
    # the profile is solved from the state one actuator lag ahead (no braking yet: a = 0)
    v_p, d_p = predict_after_lag(v, flips[0], 0.0, P.actuator_lag_s)
    assert (v_p, d_p) == (v, pytest.approx(flips[0] - v * P.actuator_lag_s))
    prof = solve_exp_profile(v_p, d_p, b)
    assert prof is not None
    assert prof.final_decel_mps2 == pytest.approx(threshold, abs=0.05)


def test_trigger_edge_cases() -> None:
    assert type_b_triggered(10.0, 0.0, 2.0, 0.85, P) == (True, None)  # at the stop point
    assert type_b_triggered(10.0, 100.0, 2.0, 0.85, P) == (False, None)  # far: no threat
    fired, prof = type_b_triggered(1e4, 1e-6, 2.0, 0.85, P)  # too close for any profile
    assert fired and prof is None


def test_request_follows_the_profile_and_never_plans_above_the_cap() -> None:
    v, mu, dt = 60 * KMH, 0.85, 0.01
    cap = P.a_max * mu * G
    b = P.k_min * mu * G
    d = 42.0  # about where the trigger fires at 60 km/h, μ = 0.85
    r = braking_request(v, d, b, mu, dt, P)
    assert r.profile is not None and r.profile.final_decel_mps2 <= cap and not r.infeasible
    assert r.decel_mps2 == pytest.approx(b * math.exp(r.profile.alpha_per_s * dt))
    # The plan fell behind (its end would be above a_max·μ·g) but a constant cap still stops:
    # re-planned to end exactly at the cap, never above it.
    fast = TypeBParams(actuator_lag_s=0.0)
    r = braking_request(v, 22.0, 5.0, mu, dt, fast)
    behind = solve_exp_profile(v, 22.0, 5.0)
    assert behind is not None and behind.final_decel_mps2 > cap
    assert r.profile is not None and r.profile.final_decel_mps2 == pytest.approx(cap)
    assert 5.0 < r.decel_mps2 <= cap and not r.infeasible
    # Current level already stops before the point: hold it.
    r = braking_request(10.0, 60.0, 3.0, mu, dt, P)
    assert r.profile is None and r.decel_mps2 == pytest.approx(3.0) and not r.infeasible


@pytest.mark.parametrize(
    ("v", "d", "infeasible"),
    [
        (10.0, 10.0 * 10.0 / (2 * P.a_max * 0.85 * G) - P.stop_tolerance_m + 0.05, False),
        (10.0, 10.0 * 10.0 / (2 * P.a_max * 0.85 * G) - P.stop_tolerance_m - 0.05, True),
        (10.0, -1.0, True),  # past the stop point at speed
        (0.5, -1.0, False),  # past it, but the rest of the stop is 2 cm: nothing to gain
    ],
)
def test_escalation_only_when_a_constant_cap_overshoots_by_more_than_the_tolerance(
    v: float, d: float, infeasible: bool
) -> None:
    r = braking_request(v, d, 5.0, 0.85, 0.01, TypeBParams(actuator_lag_s=0.0))
    assert r.infeasible == infeasible
    assert (r.decel_mps2 == P.decel_ceiling_mps2) == infeasible


@pytest.mark.parametrize(
    ("previous", "target", "expected"),
    [(0.0, 2.5, 0.25), (2.0, 2.1, 2.1), (5.0, 10.0, 5.25), (5.0, 0.0, 4.75), (3.0, 3.0, 3.0)],
)
def test_rate_limit(previous: float, target: float, expected: float) -> None:
    assert rate_limited(previous, target, P.jerk_limit_mps3 * 0.01) == pytest.approx(expected)


def _inputs(
    v: float,
    x_front: float,
    mu: float | None,
    conflict_x: float | None,
    decel: float | None = 0.0,
    available: bool = True,
) -> TypeBInputs:
    conflicts: tuple[TypeBConflict, ...] = ()
    if conflict_x is not None:
        conflicts = (TypeBConflict(7, conflict_x, 0.0, conflict_x - x_front, 2.0),)
    return TypeBInputs(available, v, x_front, 0.0, 0.0, decel, mu, conflicts)


def _simulate(
    mu_true: float,
    mu_before: float,
    mu_after: float | None,
    v0: float = 60 * KMH,
    lag_s: float = 0.08,
    t_end: float = 15.0,
    speed_bias: float = 0.0,
    after_s: float = 1.0,
) -> dict[str, float]:
    """Ego on the x axis towards a conflict point at x = 0, tyre limited at μ_true·g, brake
    lag; the function sees the speed ``speed_bias`` low while braking, and ``mu_after``
    ``after_s`` after the brake start."""
    dt, x, v, a = 0.01, -150.0, v0, 0.0
    state = TypeBState()
    start_x: float | None = None
    peak = max_step = last = 0.0
    brake_t = 0.0
    escalated_t: float | None = None
    for _ in range(round(t_end / dt)):
        late = start_x is not None and brake_t >= after_s and mu_after is not None
        mu = mu_after if late else mu_before
        seen_v = v * (1.0 - speed_bias) if start_x is not None else v
        conflict = 0.0 if x < 0 else None
        state, out = step_type_b(state, _inputs(seen_v, x, mu, conflict, a), P, dt)
        if out.mode == AebState.HOLD:
            break
        if out.mode == AebState.BRAKING:
            assert out.trigger == AebTrigger.TYPE_B
            if out.stage == AebStage.TYPE_B_ESCALATION and escalated_t is None:
                escalated_t = brake_t
            if start_x is None:
                start_x = x
            brake_t += dt
            max_step = max(max_step, abs(out.decel_request_mps2 - last))
        last = out.decel_request_mps2
        peak = max(peak, out.decel_request_mps2)
        a += (min(out.decel_request_mps2, mu_true * G) - a) * (1 - math.exp(-dt / lag_s))
        v = max(v - a * dt, 0.0)
        x += v * dt
    assert start_x is not None
    return {
        "start_x": start_x,
        "stop_x": x,
        "peak": peak,
        "v_end": v,
        "max_step": max_step,
        "escalated_t": math.inf if escalated_t is None else escalated_t,
    }


@pytest.mark.parametrize("speed_bias", [0.0, 0.02], ids=["exact-speed", "speed-2%-low"])
@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_closed_loop_stops_at_the_point_smoothly(mu: float, speed_bias: float) -> None:
    """Issue 17: the request rises from k_min·μ·g towards the end value the trigger implies
    (a_max·μ·g − a_tuned) and never above a_max·μ·g; every step within the jerk bound; no
    escalation. A speed read 2 % low (the ESC under braking, if nothing corrects it) makes the
    plan look behind: the request then ends at the cap, still without a step."""
    r = _simulate(mu, mu, None, speed_bias=speed_bias)
    assert r["v_end"] < P.standstill_speed_mps / (1.0 - speed_bias)  # ended in HOLD
    assert -P.stop_margin_m - P.stop_tolerance_m <= r["stop_x"] <= 0.0
    assert r["peak"] <= P.a_max * mu * G + 1e-9
    if speed_bias == 0.0:
        assert r["peak"] <= P.a_max * mu * G - P.a_tuned_mps2 + 0.15 * mu * G
    assert r["max_step"] <= P.jerk_limit_mps3 * 0.01 + 1e-9
    assert r["escalated_t"] == math.inf


def test_optimistic_map_mu_starts_later_and_escalates_once_the_road_is_known() -> None:
    """Paper case: map μ = 0.6, real μ = 0.4. The optimistic map starts braking later than the
    right one; once the lower μ is known (here 1 s into the braking) the plan was made for a road
    that is not there: maximum braking, reached within the jerk bound ("the maximum possible
    deceleration is reached as fast as possible"). Without the estimate the plan (ending at
    a_max·0.6·g − a_tuned = 3.7 m/s², inside the real 0.4·g) is followed and still stops."""
    with_estimate = _simulate(0.4, 0.6, 0.4)
    without = _simulate(0.4, 0.6, None)
    known = _simulate(0.4, 0.4, None)
    for r in (with_estimate, without, known):
        assert r["v_end"] < P.standstill_speed_mps and r["stop_x"] <= 0.0
        assert r["max_step"] <= P.jerk_limit_mps3 * 0.01 + 1e-9
    for r in (without, known):
        assert -P.stop_margin_m - 1.0 <= r["stop_x"]
    assert with_estimate["escalated_t"] == pytest.approx(1.0 + P.escalation_debounce_s, abs=0.02)
    assert with_estimate["peak"] == P.decel_ceiling_mps2
    assert without["escalated_t"] == known["escalated_t"] == math.inf
    assert without["peak"] <= P.a_max * 0.6 * G
    assert with_estimate["start_x"] > known["start_x"] + 10.0  # starts braking later
    assert known["peak"] <= P.a_max * 0.4 * G  # the right map stays inside its cap


def test_a_single_low_friction_sample_does_not_escalate() -> None:
    state, _ = step_type_b(TypeBState(), _inputs(16.0, -40.0, 0.85, 0.0), P, 0.01)
    state, out = step_type_b(state, _inputs(15.95, -39.84, 0.3, 0.0), P, 0.01)
    assert out.stage == AebStage.TYPE_B_PROFILE  # held, not escalated yet
    state, out = step_type_b(state, _inputs(15.9, -39.68, 0.85, 0.0), P, 0.01)
    assert out.stage == AebStage.TYPE_B_PROFILE and not state.max_braking


@pytest.mark.parametrize(
    ("v", "d", "a", "lag", "expected"),
    [
        (10.0, 20.0, 0.0, 0.1, (10.0, 19.0)),  # not braking: coasts v·L
        (10.0, 20.0, 5.0, 0.1, (9.5, 20.0 - 0.975)),
        (1.0, 20.0, 10.0, 0.5, (0.0, 20.0 - 0.05)),  # stops inside the lag
        (10.0, 20.0, 5.0, 0.0, (10.0, 20.0)),
    ],
)
def test_predict_after_lag(
    v: float, d: float, a: float, lag: float, expected: tuple[float, float]
) -> None:
    assert predict_after_lag(v, d, a, lag) == pytest.approx(expected)


def test_hold_at_standstill_and_release_on_stale_inputs() -> None:
    state, out = step_type_b(TypeBState(), _inputs(16.0, -20.0, 0.85, 0.0), P, 0.01)
    assert out.mode == AebState.BRAKING
    _, out2 = step_type_b(state, _inputs(0.1, -5.0, 0.85, None), P, 0.01)
    assert out2.mode == AebState.HOLD and out2.decel_request_mps2 == 0.0 and out2.throttle_cut
    state3, out3 = step_type_b(state, _inputs(16.0, -19.8, 0.85, 0.0, available=False), P, 0.01)
    assert out3.mode == AebState.FAULT and out3.decel_request_mps2 == 0.0
    assert state3 == TypeBState()


def test_braking_continues_on_the_latched_point_when_conflict_is_lost() -> None:
    state, out = step_type_b(TypeBState(), _inputs(16.0, -20.0, 0.85, 0.0), P, 0.01)
    assert out.mode == AebState.BRAKING
    state, out = step_type_b(state, _inputs(15.9, -19.84, 0.85, None), P, 0.01)
    assert out.mode == AebState.BRAKING and out.distance_m == pytest.approx(19.84 - P.stop_margin_m)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"k_min": 0.0}, "k_min"),
        ({"a_max": 1.5}, "a_max"),
        ({"k_min": 0.9}, "k_min"),
        ({"decel_ceiling_mps2": 20.0}, "decel_ceiling_mps2"),
        ({"a_tuned_mps2": -1.0}, "a_tuned"),
    ],
)
def test_params_validation(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TypeBParams(**kwargs)


def test_maximum_braking_is_latched_until_standstill() -> None:
    # Point far too close for any profile at 16 m/s: ceiling at once, then latched even when
    # the following re-solves (far point, low speed) would ask for less.
    state, out = step_type_b(TypeBState(), _inputs(16.0, -3.5, 0.85, 0.0), P, 0.01)
    assert state.max_braking and out.stage == AebStage.TYPE_B_ESCALATION
    assert out.decel_request_mps2 == pytest.approx(P.jerk_limit_mps3 * 0.01)  # jerk-limited
    for _ in range(round(P.decel_ceiling_mps2 / (P.jerk_limit_mps3 * 0.01)) - 1):
        state, out = step_type_b(state, _inputs(16.0, -3.5, 0.85, 0.0), P, 0.01)
    assert out.decel_request_mps2 == pytest.approx(P.decel_ceiling_mps2)
    state, out = step_type_b(state, _inputs(5.0, -200.0, 0.85, None), P, 0.01)
    assert out.mode == AebState.BRAKING and out.decel_request_mps2 == P.decel_ceiling_mps2
    state, out = step_type_b(state, _inputs(0.0, -200.0, 0.85, None), P, 0.01)
    assert out.mode == AebState.HOLD and out.decel_request_mps2 == 0.0


def test_level_for_final_decel_stops_in_d_and_ends_at_the_given_value() -> None:
    v, d, a_end = 12.0, 16.0, 5.0
    prof = level_for_final_decel(v, d, a_end)
    assert prof is not None and prof.final_decel_mps2 == pytest.approx(a_end)
    assert profile_stop_distance_m(v, prof.initial_decel_mps2, prof.alpha_per_s) == pytest.approx(d)
    assert level_for_final_decel(v, v * v / (2 * a_end) - 0.1, a_end) is None  # too weak
