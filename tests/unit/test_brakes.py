"""Unit tests of plant.brakes: hydraulic step response (dead time, lag, rate limit, maximum,
front/rear split) and the per-wheel ABS logic driven with synthetic wheel signals."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import pytest

from aeb_hil.plant import brakes
from aeb_hil.plant.brakes import (
    ABS_APPLY,
    ABS_DUMP,
    ABS_HOLD,
    ABS_PASSIVE,
    BrakeInputs,
    BrakeParams,
)

DT_S = 0.001
PARAMS = BrakeParams()
# For the logic tests the ABS decides every step (the default cycle is 5 ms).
PARAMS_1MS = BrakeParams(abs_cycle_s=DT_S)
ZERO4 = (0.0, 0.0, 0.0, 0.0)


def _inputs(
    pedal: float,
    slip: tuple[float, float, float, float] = ZERO4,
    accel: tuple[float, float, float, float] = ZERO4,
    speed_mps: float = 20.0,
) -> BrakeInputs:
    return BrakeInputs(pedal=pedal, wheel_slip=slip, wheel_accel_mps2=accel, speed_mps=speed_mps)


def _response(pedal: float, steps: int, params: BrakeParams = PARAMS, dt_s: float = DT_S):
    state = brakes.initial_state(params, DT_S)
    outs = []
    for _ in range(steps):
        state, out = brakes.step(state, _inputs(pedal), params, dt_s)
        outs.append(out)
    return state, outs


def test_dead_time() -> None:
    _, outs = _response(1.0, 100)
    n_dead = round(PARAMS.dead_time_s / DT_S)
    assert n_dead == 40
    # Output k is the pressure at t = (k + 1) dt: zero up to and including t = dead time.
    assert all(o.master_pressure_bar == 0.0 for o in outs[:n_dead])
    assert outs[n_dead].master_pressure_bar > 0.0


@pytest.mark.parametrize("dead_time_s", [0.0, 0.03, 0.06])
def test_dead_time_is_a_parameter(dead_time_s: float) -> None:
    params = BrakeParams(dead_time_s=dead_time_s)
    _, outs = _response(1.0, 100, params)
    first = next(k for k, o in enumerate(outs) if o.master_pressure_bar > 0.0)
    assert first == round(dead_time_s / DT_S)


def test_dead_time_kept_when_step_size_changes() -> None:
    # The delay line was sized for 1 ms; at 2 ms steps it is resized to 20 samples = 40 ms.
    _, outs = _response(1.0, 50, dt_s=0.002)
    first = next(k for k, o in enumerate(outs) if o.master_pressure_bar > 0.0)
    assert first * 0.002 == pytest.approx(PARAMS.dead_time_s)


def test_time_constant_in_the_linear_range() -> None:
    # Small pedal: the lag's slope (12 bar / 80 ms = 150 bar/s) stays below the rate limit.
    pedal = 0.1
    target = pedal * PARAMS.max_pressure_bar
    _, outs = _response(pedal, 600)
    n_dead = round(PARAMS.dead_time_s / DT_S)
    n_tau = round(PARAMS.time_constant_s / DT_S)
    p_tau = outs[n_dead + n_tau - 1].master_pressure_bar
    assert p_tau == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=1e-9)
    p_3tau = outs[n_dead + 3 * n_tau - 1].master_pressure_bar
    assert p_3tau == pytest.approx(target * (1.0 - math.exp(-3.0)), rel=1e-9)
    assert outs[-1].master_pressure_bar == pytest.approx(target, rel=1e-3)


def test_rate_limit_and_maximum_pressure() -> None:
    _, outs = _response(1.0, 1500)
    p = [0.0] + [o.master_pressure_bar for o in outs]
    slopes = [(b - a) / DT_S for a, b in itertools.pairwise(p)]
    assert max(slopes) == pytest.approx(PARAMS.rate_limit_bar_per_s, rel=1e-9)
    assert all(s <= PARAMS.rate_limit_bar_per_s * (1 + 1e-9) for s in slopes)
    # Full demand: rate-limited right after the dead time (0.8 bar per 1 ms step).
    n_dead = round(PARAMS.dead_time_s / DT_S)
    assert all(s == pytest.approx(800.0) for s in slopes[n_dead + 1 : n_dead + 50])
    assert max(p) <= PARAMS.max_pressure_bar
    assert p[-1] == pytest.approx(PARAMS.max_pressure_bar, rel=1e-6)


def test_release_is_rate_limited_and_reaches_zero() -> None:
    state, _ = _response(1.0, 2000)
    p_prev = state.master_pressure_bar
    pressures = []
    for _ in range(1000):
        state, out = brakes.step(state, _inputs(0.0), PARAMS, DT_S)
        assert p_prev - out.master_pressure_bar <= PARAMS.rate_limit_bar_per_s * DT_S + 1e-9
        p_prev = out.master_pressure_bar
        pressures.append(p_prev)
    # Still at full pressure during the dead time, then it falls to zero.
    assert pressures[39] == pytest.approx(PARAMS.max_pressure_bar, rel=1e-6)
    assert pressures[-1] == pytest.approx(0.0, abs=1e-2)


def test_front_rear_split_visible_in_torques() -> None:
    _, outs = _response(0.5, 800)
    out = outs[-1]
    assert out.front_pressure_bar == out.master_pressure_bar == out.rear_pressure_bar
    fl, fr, rl, rr = out.brake_torque_nm
    assert fl == fr and rl == rr
    assert fl / (fl + rl) == pytest.approx(PARAMS.front_split)
    assert fl == pytest.approx(21.0 * out.master_pressure_bar)
    assert rl == pytest.approx(9.0 * out.master_pressure_bar)
    assert 2 * (fl + rl) == pytest.approx(PARAMS.torque_gain_nm_per_bar * out.master_pressure_bar)


def test_pedal_is_clipped() -> None:
    _, outs = _response(1.7, 2000)
    assert outs[-1].master_pressure_bar == pytest.approx(PARAMS.max_pressure_bar, rel=1e-6)
    _, outs = _response(-0.3, 200)
    assert outs[-1].master_pressure_bar == 0.0


def test_full_pedal_locks_wheels_on_dry_road_without_abs() -> None:
    # Requirement: pedal 1.0 demands more torque than the tyres can transmit on μ = 0.85,
    # even on the loaded front axle (load transfer at 8.5 m/s²) and the unloaded rear.
    m, g, r, h, wheelbase, lf = 1400.0, 9.81, 0.31, 0.55, 2.64, 1.056
    fz_front_wheel = 0.5 * m * (g * (wheelbase - lf) + 8.5 * h) / wheelbase
    fz_rear_wheel = 0.5 * m * g - fz_front_wheel
    p = PARAMS.max_pressure_bar
    assert PARAMS.front_gain_nm_per_bar * p > 0.85 * fz_front_wheel * r
    assert PARAMS.rear_gain_nm_per_bar * p > 0.85 * fz_rear_wheel * r


def _pressurised_state():
    state, _ = _response(1.0, 2000)
    assert state.master_pressure_bar == pytest.approx(120.0, rel=1e-6)
    return state


def test_abs_dump_hold_apply_cycle_on_one_wheel() -> None:
    state = _pressurised_state()
    p0 = state.wheel_pressure_bar[0]
    # FL slip above the upper threshold while still decelerating: dump.
    state, out = brakes.step(
        state, _inputs(1.0, (0.3, 0.0, 0.0, 0.0), (-40.0, 0, 0, 0)), PARAMS_1MS, DT_S
    )
    assert out.abs_mode == (ABS_DUMP, ABS_PASSIVE, ABS_PASSIVE, ABS_PASSIVE)
    assert state.abs_active == (True, False, False, False)
    assert out.wheel_pressure_bar[0] == pytest.approx(p0 - PARAMS.abs_dump_rate_bar_per_s * DT_S)
    assert all(x == out.master_pressure_bar for x in out.wheel_pressure_bar[1:])
    assert out.front_pressure_bar < out.master_pressure_bar
    assert out.rear_pressure_bar == pytest.approx(out.master_pressure_bar)
    for _ in range(9):
        state, out = brakes.step(
            state, _inputs(1.0, (0.3, 0, 0, 0), (-10.0, 0, 0, 0)), PARAMS_1MS, DT_S
        )
    assert out.wheel_pressure_bar[0] == pytest.approx(p0 - 10 * 1.5)
    # The wheel spins up again: hold, even though the slip is still high.
    state, out = brakes.step(
        state, _inputs(1.0, (0.25, 0, 0, 0), (20.0, 0, 0, 0)), PARAMS_1MS, DT_S
    )
    assert out.abs_mode[0] == ABS_HOLD
    held = out.wheel_pressure_bar[0]
    state, out = brakes.step(
        state, _inputs(1.0, (0.15, 0, 0, 0), (20.0, 0, 0, 0)), PARAMS_1MS, DT_S
    )
    assert out.abs_mode[0] == ABS_HOLD
    assert out.wheel_pressure_bar[0] == held
    # Slip recovered below the lower threshold: slow re-apply.
    state, out = brakes.step(state, _inputs(1.0, (0.05, 0, 0, 0), (0.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    assert out.abs_mode[0] == ABS_APPLY
    assert out.wheel_pressure_bar[0] == pytest.approx(held + PARAMS.abs_apply_rate_bar_per_s * DT_S)
    # Re-apply continues until the slip passes the upper threshold again, capped by the master.
    for _ in range(200):
        state, out = brakes.step(
            state, _inputs(1.0, (0.15, 0, 0, 0), (-5.0, 0, 0, 0)), PARAMS_1MS, DT_S
        )
    assert out.abs_mode[0] == ABS_APPLY
    assert out.wheel_pressure_bar[0] == pytest.approx(out.master_pressure_bar)
    state, out = brakes.step(
        state, _inputs(1.0, (0.26, 0, 0, 0), (-30.0, 0, 0, 0)), PARAMS_1MS, DT_S
    )
    assert out.abs_mode[0] == ABS_DUMP


def test_abs_hold_goes_back_to_dump_if_wheel_keeps_decelerating() -> None:
    state = _pressurised_state()
    state, _ = brakes.step(state, _inputs(1.0, (0.3, 0, 0, 0), (-40.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    state, out = brakes.step(state, _inputs(1.0, (0.3, 0, 0, 0), (5.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    assert out.abs_mode[0] == ABS_HOLD
    state, out = brakes.step(state, _inputs(1.0, (0.3, 0, 0, 0), (-5.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    assert out.abs_mode[0] == ABS_DUMP


def test_abs_reapplies_when_reacceleration_ends_between_thresholds() -> None:
    state = _pressurised_state()
    state, _ = brakes.step(state, _inputs(1.0, (0.3, 0, 0, 0), (-40.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    state, out = brakes.step(state, _inputs(1.0, (0.2, 0, 0, 0), (5.0, 0, 0, 0)), PARAMS_1MS, DT_S)
    assert out.abs_mode[0] == ABS_HOLD
    state, out = brakes.step(
        state, _inputs(1.0, (0.15, 0, 0, 0), (-8.0, 0, 0, 0)), PARAMS_1MS, DT_S
    )
    assert out.abs_mode[0] == ABS_APPLY


def test_abs_decides_once_per_control_cycle() -> None:
    # Default cycle 5 ms: the valve command changes only at decision instants, 5 steps apart,
    # and persists in between, whatever the wheel signals do.
    assert PARAMS.abs_cycle_s == pytest.approx(0.005)
    state = _pressurised_state()
    modes = []
    signals = [((0.3,) * 4, (-40.0,) * 4)] * 7 + [((0.3,) * 4, (30.0,) * 4)] * 13
    for slip, accel in signals:
        state, out = brakes.step(state, _inputs(1.0, slip, accel), PARAMS, DT_S)
        modes.append(out.abs_mode[0])
    first_dump = modes.index(ABS_DUMP)
    assert first_dump < 5
    assert all(m == ABS_PASSIVE for m in modes[:first_dump])
    changes = [k for k in range(1, len(modes)) if modes[k] != modes[k - 1]]
    assert changes  # dump -> hold after the wheel re-accelerates
    assert all((k - first_dump) % 5 == 0 for k in changes)
    hold_from = modes.index(ABS_HOLD)
    assert hold_from >= 7  # decided at the first decision instant from the spin-up at step 7
    assert hold_from - 7 <= 5
    assert all(m == ABS_HOLD for m in modes[hold_from:])


def test_abs_dump_never_below_zero_and_wheel_never_above_master() -> None:
    state = _pressurised_state()
    for _ in range(200):
        state, out = brakes.step(state, _inputs(1.0, (0.9,) * 4, (-50.0,) * 4), PARAMS_1MS, DT_S)
    assert out.wheel_pressure_bar == ZERO4
    assert out.brake_torque_nm == ZERO4
    # Driver releases the pedal: wheel pressures follow the master down.
    state = _pressurised_state()
    for _ in range(300):
        state, out = brakes.step(state, _inputs(0.0), PARAMS_1MS, DT_S)
        assert all(p <= out.master_pressure_bar for p in out.wheel_pressure_bar)


@pytest.mark.parametrize(
    ("params", "speed_mps"),
    [
        (BrakeParams(abs_enabled=False), 20.0),
        (PARAMS, PARAMS.abs_min_speed_mps * 0.99),
    ],
)
def test_abs_does_not_regulate_when_disabled_or_slow(params: BrakeParams, speed_mps: float) -> None:
    state = brakes.initial_state(params, DT_S)
    for _ in range(500):
        state, out = brakes.step(
            state, _inputs(1.0, (1.0,) * 4, (-80.0,) * 4, speed_mps), params, DT_S
        )
        assert out.abs_mode == (ABS_PASSIVE,) * 4
        assert out.wheel_pressure_bar == (out.master_pressure_bar,) * 4


def test_after_abs_cutoff_wheel_pressure_refills_at_hydraulic_rate() -> None:
    state = _pressurised_state()
    for _ in range(50):
        state, _ = brakes.step(state, _inputs(1.0, (0.9,) * 4, (-50.0,) * 4), PARAMS_1MS, DT_S)
    low = state.wheel_pressure_bar[0]
    assert low < 60.0
    state, out = brakes.step(state, _inputs(1.0, (1.0,) * 4, (-50.0,) * 4, 0.5), PARAMS_1MS, DT_S)
    assert out.abs_mode == (ABS_PASSIVE,) * 4
    assert out.wheel_pressure_bar[0] == pytest.approx(low + PARAMS.rate_limit_bar_per_s * DT_S)


def test_initial_state() -> None:
    state = brakes.initial_state(PARAMS)
    assert len(state.delay_line_bar) == 40
    assert state.master_pressure_bar == 0.0
    assert state.wheel_pressure_bar == ZERO4
    with pytest.raises(ValueError, match="dt_s"):
        brakes.initial_state(PARAMS, 0.0)


def test_step_is_pure() -> None:
    state = _pressurised_state()
    snapshot = dataclasses.replace(state)
    a = brakes.step(state, _inputs(0.3, (0.3, 0.1, 0, 0), (-40.0, 0, 0, 0)), PARAMS, DT_S)
    b = brakes.step(state, _inputs(0.3, (0.3, 0.1, 0, 0), (-40.0, 0, 0, 0)), PARAMS, DT_S)
    assert a == b
    assert state == snapshot


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_pressure_bar", 0.0),
        ("max_pressure_bar", -10.0),
        ("dead_time_s", -0.01),
        ("dead_time_s", 2.0),
        ("time_constant_s", 0.0),
        ("rate_limit_bar_per_s", math.nan),
        ("torque_gain_nm_per_bar", -1.0),
        ("front_split", 1.2),
        ("front_split", -0.1),
        ("abs_slip_upper", 1.5),
        ("abs_slip_lower", 0.0),
        ("abs_dump_rate_bar_per_s", 0.0),
        ("abs_apply_rate_bar_per_s", -5.0),
        ("abs_min_speed_mps", -1.0),
        ("abs_reaccel_mps2", math.inf),
    ],
)
def test_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        kwargs: dict[str, Any] = {field: value}
        BrakeParams(**kwargs)


def test_abs_thresholds_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="abs_slip_lower"):
        BrakeParams(abs_slip_lower=0.3, abs_slip_upper=0.2)


def _ebd_step(slips: tuple[float, float, float, float], wheel_bar: float = 40.0) -> Any:
    """One step from wheel pressures at ``wheel_bar`` with the master cylinder rising to 80."""
    params = BrakeParams(dead_time_s=0.0)
    state = dataclasses.replace(
        brakes.initial_state(params, DT_S),
        delay_line_bar=(),
        master_pressure_bar=wheel_bar,
        wheel_pressure_bar=(wheel_bar,) * 4,
    )
    inputs = BrakeInputs(80.0 / params.max_pressure_bar, slips, (0.0,) * 4, 15.0)
    return brakes.step(state, inputs, params, DT_S)[1]


@pytest.mark.parametrize(
    ("rear_slip", "rear"),
    [(0.05, "follows"), (0.075, "held"), (0.10, "released")],
)
def test_ebd_holds_then_releases_a_rear_wheel_that_slips_ahead_of_the_front(
    rear_slip: float, rear: str
) -> None:
    """Issue 17: with the fixed 70/30 split the rear wheels slipped first above ~4.7 m/s^2.
    Front slip 0.04: a rear within 0.02 of it follows the master, one 0.02-0.04 ahead is held,
    one further ahead is released (at the re-apply rate)."""
    out = _ebd_step((0.04, 0.04, rear_slip, rear_slip))
    assert out.wheel_pressure_bar[0] > 40.0  # the front follows the master cylinder
    rear_p = out.wheel_pressure_bar[2]
    expected = {"follows": rear_p > 40.0, "held": rear_p == 40.0, "released": rear_p < 40.0}
    assert expected[rear]


def test_ebd_off_or_below_the_abs_cut_off_leaves_the_rear_alone() -> None:
    slips = (0.0, 0.0, 0.2, 0.2)
    params = BrakeParams(dead_time_s=0.0, ebd_enabled=False)
    state = dataclasses.replace(brakes.initial_state(params, DT_S), delay_line_bar=())
    out = brakes.step(state, BrakeInputs(0.5, slips, (0.0,) * 4, 15.0), params, DT_S)[1]
    assert out.wheel_pressure_bar[2] == out.wheel_pressure_bar[0] > 0.0
    on = BrakeParams(dead_time_s=0.0)
    slow = brakes.step(state, BrakeInputs(0.5, slips, (0.0,) * 4, 0.5), on, DT_S)[1]
    assert slow.wheel_pressure_bar[2] == slow.wheel_pressure_bar[0] > 0.0
