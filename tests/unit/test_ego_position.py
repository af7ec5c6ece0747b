"""The ego position between GNSS fixes: dead reckoning with the CAN speed, fix corrections,
a speed offset learnt from the Doppler speed (issue 17)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.ecu_emulator.logic.ego_position import (
    EgoPositionParams,
    EgoPositionState,
    GnssFix,
    step_ego_position,
)

P = EgoPositionParams()
DT = 0.01


def _drive(
    speed_mps: float,
    seconds: float,
    can_bias: float = 0.0,
    sigma_m: float = 0.0,
    doppler_sigma_mps: float = 0.0,
    seed: int = 0,
) -> tuple[list[float], list[float], list[float]]:
    """Constant speed along x; 10 Hz fixes with white position noise. Returns the errors of the
    estimate (m), of the raw fix held between fixes (m), and of the speed used (m/s)."""
    rng = np.random.default_rng(seed)
    state = EgoPositionState()
    x_true = 0.0
    fix: GnssFix | None = None
    est, raw, spd = [], [], []
    for k in range(round(seconds / DT)):
        if k % 10 == 0:
            noise = float(rng.normal(0.0, sigma_m)) if sigma_m else 0.0
            dop = float(rng.normal(0.0, doppler_sigma_mps)) if doppler_sigma_mps else 0.0
            fix = GnssFix(x_true + noise, 0.0, 0.0, speed_mps + dop, 0.0)
            fix_time = k * DT
        assert fix is not None
        aged = GnssFix(fix.x_m, fix.y_m, fix.heading_rad, fix.speed_mps, k * DT - fix_time)
        state, out = step_ego_position(state, aged, speed_mps * (1 - can_bias), 0.0, DT, P)
        assert out is not None
        est.append(out[0] - x_true)
        raw.append(fix.x_m - x_true)
        spd.append(out[2] - speed_mps)
        x_true += speed_mps * DT
    return est, raw, spd


def test_no_fix_no_position_and_the_state_is_dropped() -> None:
    state, out = step_ego_position(EgoPositionState(1.0, 2.0, 1.0, 2.0), None, 10.0, 0.0, DT, P)
    assert out is None and math.isnan(state.x_m)
    bad = GnssFix(math.nan, 0.0, 0.0, 10.0, 0.0)
    assert step_ego_position(EgoPositionState(), bad, 10.0, 0.0, DT, P)[1] is None


def test_between_fixes_the_position_moves_with_the_speed() -> None:
    """The old behaviour stood still for 100 ms and jumped 1.7 m at 60 km/h."""
    est, raw, _ = _drive(60 / 3.6, 1.0)
    assert max(abs(e) for e in est) < 1e-9
    assert max(abs(r) for r in raw) == pytest.approx(60 / 3.6 * 0.09, rel=0.01)


def test_a_fix_correction_moves_the_estimate_by_the_gain_only() -> None:
    state, _ = step_ego_position(
        EgoPositionState(), GnssFix(0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, DT, P
    )
    state, out = step_ego_position(state, GnssFix(0.5, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, DT, P)
    assert out is not None and out[0] == pytest.approx(P.fix_gain * 0.5)
    state, out = step_ego_position(state, GnssFix(10.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, DT, P)
    assert out is not None and out[0] == pytest.approx(10.0)  # a jump above reset_m: reset


def test_fix_noise_is_filtered() -> None:
    est, raw, _ = _drive(15.0, 30.0, sigma_m=0.1)
    assert float(np.std(est[200:])) < 0.5 * float(np.std(raw[200:]))


@pytest.mark.parametrize("bias", [0.02, -0.02, 0.05])
def test_a_biased_can_speed_is_learnt_from_the_doppler_speed(bias: float) -> None:
    _, _, spd = _drive(10.0, 5.0, can_bias=bias, doppler_sigma_mps=0.05)
    assert abs(float(np.mean(spd[200:]))) < 0.02  # the 2-5 % (0.2-0.5 m/s) bias is gone
    assert abs(spd[0]) == pytest.approx(abs(bias) * 10.0)


@settings(max_examples=50, deadline=None)
@given(
    speed=st.floats(0.0, 40.0),
    heading=st.floats(-math.pi, math.pi),
    offset=st.floats(-5.0, 5.0),
)
def test_the_speed_offset_stays_within_its_bound(
    speed: float, heading: float, offset: float
) -> None:
    state = EgoPositionState(0.0, 0.0, 1.0, 1.0, offset, 0.1)
    fix = GnssFix(0.0, 0.0, heading, speed + 3.0, 0.0)
    new, out = step_ego_position(state, fix, speed, 0.0, DT, P)
    assert out is not None
    assert abs(new.speed_offset_mps) <= P.max_offset_ratio * speed + 1e-12
    assert abs(out[2] - speed) <= P.max_offset_ratio * speed + 1e-12


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fix_gain": 0.0}, "fix_gain"),
        ({"max_offset_ratio": 2.0}, "max_offset_ratio"),
        ({"offset_time_constant_s": 0.0}, "offset_time_constant_s"),
        ({"reset_m": -1.0}, "reset_m"),
    ],
)
def test_params_validation(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        EgoPositionParams(**kwargs)
