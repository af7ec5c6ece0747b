"""Unit tests of plant.driver: PI speed keeping, saturation, anti-windup, latched throttle cut."""

from __future__ import annotations

import math

import pytest

from aeb_hil.plant import driver, vehicle
from aeb_hil.plant.driver import DriverInputs, DriverParams

DT_S = 0.001
PARAMS = DriverParams(set_speed_mps=15.0)


def test_at_set_speed_throttle_is_the_integral_part() -> None:
    state = driver.initial_state(PARAMS, throttle=0.07)
    state, out = driver.step(state, DriverInputs(speed_mps=15.0), PARAMS, DT_S)
    assert out.throttle == pytest.approx(0.07)
    assert state.integral_throttle == pytest.approx(0.07)
    assert out.brake_pedal == 0.0
    assert not out.throttle_cut_latched


@pytest.mark.parametrize(
    ("speed_mps", "expected"),
    [
        (14.0, 0.1 + 0.30 * 1.0),  # 1 m/s slow: more throttle
        (15.2, 0.1 - 0.30 * 0.2),  # 0.2 m/s fast: less throttle
        (16.0, 0.0),  # too fast: clipped at 0, the driver does not brake
        (5.0, 1.0),  # far too slow: clipped at full throttle
    ],
)
def test_proportional_action_and_saturation(speed_mps: float, expected: float) -> None:
    state = driver.initial_state(PARAMS, throttle=0.1)
    _, out = driver.step(state, DriverInputs(speed_mps=speed_mps), PARAMS, DT_S)
    assert out.throttle == pytest.approx(expected)
    assert out.brake_pedal == 0.0


def test_integral_action() -> None:
    state = driver.initial_state(PARAMS, throttle=0.1)
    for _ in range(1000):
        state, _ = driver.step(state, DriverInputs(speed_mps=14.5), PARAMS, DT_S)
    # ∫ k_i e dt over 1 s with e = 0.5 m/s and k_i = 0.1 /m.
    assert state.integral_throttle == pytest.approx(0.1 + 0.1 * 0.5 * 1.0)


def test_anti_windup_while_saturated() -> None:
    state = driver.initial_state(PARAMS, throttle=0.5)
    for _ in range(5000):
        state, out = driver.step(state, DriverInputs(speed_mps=0.0), PARAMS, DT_S)
        assert out.throttle == 1.0
    assert state.integral_throttle == pytest.approx(0.5)  # frozen while saturated
    # Back at the set speed the throttle returns at once to the (unwound) integral part.
    _, out = driver.step(state, DriverInputs(speed_mps=15.0), PARAMS, DT_S)
    assert out.throttle == pytest.approx(0.5)


def test_throttle_cut_latches() -> None:
    state = driver.initial_state(PARAMS, throttle=0.2)
    state, out = driver.step(state, DriverInputs(speed_mps=10.0), PARAMS, DT_S)
    assert out.throttle > 0.0
    state, out = driver.step(state, DriverInputs(10.0, throttle_cut=True), PARAMS, DT_S)
    assert out.throttle == 0.0
    assert out.throttle_cut_latched
    # The ECU drops the request: the driver still cannot press the gas.
    for _ in range(2000):
        state, out = driver.step(state, DriverInputs(2.0, throttle_cut=False), PARAMS, DT_S)
        assert out.throttle == 0.0
        assert out.throttle_cut_latched
    assert state.throttle_cut_latched


@pytest.mark.parametrize(("pedal", "expected"), [(0.0, 0.0), (0.4, 0.4), (1.0, 1.0), (1.3, 1.0)])
def test_scripted_brake_pedal_passes_through(pedal: float, expected: float) -> None:
    state = driver.initial_state(PARAMS)
    _, out = driver.step(state, DriverInputs(15.0, brake_pedal=pedal), PARAMS, DT_S)
    assert out.brake_pedal == expected
    state = driver.step(state, DriverInputs(15.0, throttle_cut=True), PARAMS, DT_S)[0]
    _, out = driver.step(state, DriverInputs(15.0, brake_pedal=pedal), PARAMS, DT_S)
    assert out.brake_pedal == expected


def test_closed_loop_with_vehicle_reaches_and_holds_set_speed() -> None:
    vparams = vehicle.VehicleParams()
    dparams = DriverParams(set_speed_mps=60.0 / 3.6)
    state = vehicle.initial_state(50.0 / 3.6, vparams)
    dstate = driver.initial_state(dparams, vehicle.equilibrium_throttle(50.0 / 3.6, vparams))
    speeds = []
    for _ in range(25000):
        dstate, dout = driver.step(dstate, DriverInputs(state.speed_mps), dparams, DT_S)
        state, _ = vehicle.step(
            state, vehicle.VehicleInputs(dout.throttle, dout.brake_pedal, 0.85), vparams, DT_S
        )
        speeds.append(state.speed_mps)
    assert max(speeds) < dparams.set_speed_mps + 0.5  # well damped: small overshoot
    assert speeds[-1] == pytest.approx(dparams.set_speed_mps, abs=0.05)
    # The integral part converged to the vehicle's equilibrium throttle.
    assert dstate.integral_throttle == pytest.approx(
        vehicle.equilibrium_throttle(dparams.set_speed_mps, vparams), abs=0.01
    )


def test_initial_state_validation() -> None:
    with pytest.raises(ValueError, match="throttle"):
        driver.initial_state(PARAMS, throttle=1.5)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("set_speed_mps", -1.0),
        ("set_speed_mps", math.nan),
        ("kp_per_mps", -0.1),
        ("ki_per_m", math.inf),
    ],
)
def test_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        DriverParams(**{field: value})
