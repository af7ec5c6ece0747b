"""The ESC's deceleration controller (plant/esc.py) on the real vehicle model."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.plant import esc, vehicle

DT_S = 0.001
VP = vehicle.VehicleParams()
PARAMS = esc.EscParams(decel_per_unit_demand_mps2=vehicle.decel_per_unit_pedal_mps2(VP))


def _track(target_mps2: float, mu: float, steps: int = 1500) -> np.ndarray:
    """10 ms means of the deceleration while the ESC tracks a constant request from 80 km/h."""
    state, ctl = vehicle.initial_state(80 / 3.6, VP), esc.IDLE
    decel = []
    for _ in range(steps):
        ctl, demand = esc.step(ctl, target_mps2, -state.accel_mps2, PARAMS, DT_S)
        state, _ = vehicle.step(
            state, vehicle.VehicleInputs(throttle=0.0, brake_pedal=demand, road_mu=mu), VP, DT_S
        )
        decel.append(-state.accel_mps2)
    return np.asarray(decel).reshape(-1, 10).mean(axis=1)


@pytest.mark.parametrize("target", [3.5, 6.0, 8.0])
def test_a_step_is_tracked_fast_and_without_overshoot(target: float) -> None:
    a = _track(target, mu=0.85)
    t90_s = np.argmax(a >= 0.9 * target) * 0.01
    assert 0.1 < t90_s <= 0.25  # the hydraulics' 40 ms dead time + 80 ms lag bound it from below
    assert a.max() <= 1.05 * target
    assert np.mean(a[60:140]) == pytest.approx(target, rel=0.04)


def test_friction_limits_without_wind_up_and_release_is_immediate() -> None:
    a = _track(8.0, mu=0.4)
    assert np.mean(a[60:140]) == pytest.approx(0.4 * 9.81, rel=0.1)  # ABS at the friction limit
    state = esc.EscState(integral=0.3, reference_mps2=8.0)
    assert esc.step(state, None, 4.0, PARAMS, DT_S) == (esc.IDLE, 0.0)
    assert esc.step(state, 0.0, 4.0, PARAMS, DT_S) == (esc.IDLE, 0.0)


@pytest.mark.parametrize(
    ("request_mps2", "expected_ff"),
    [(5.0, 5.0 / 16.6), (10.0, 10.0 / 16.6), (15.0, 10.0 / 16.6), (float("nan"), 0.0)],
)
def test_the_request_is_capped_at_full_aeb_braking(request_mps2: float, expected_ff: float) -> None:
    params = esc.EscParams(ki_per_mps2_s=0.0)
    _, demand = esc.step(esc.IDLE, request_mps2, 0.0, params, DT_S)
    assert demand == pytest.approx(expected_ff)
