"""The ECU's PI acceleration controller (10 ms) on the real plant (1 kHz vehicle, brakes, tyres):
a step of 8 m/s^2 tracked within 300 ms, overshoot below 10 % (issue: ECU emulator, item 7)."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.ecu_emulator.logic.controller import ControllerParams, PiState, pi_step
from aeb_hil.plant import vehicle
from aeb_hil.plant.vehicle import VehicleInputs, VehicleParams

IMU_BIAS_MPS2 = 0.05  # the plant's IMU model: constant bias plus white noise
IMU_SIGMA_MPS2 = 0.05


def step_response(target: float, mu: float, speed_mps: float, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    vp = VehicleParams()
    state = vehicle.initial_state(speed_mps, vp)
    pi, pedal = PiState(), 0.0
    params = ControllerParams()
    times, decels = [], []
    for k in range(1200):
        if k % 10 == 0:  # the ECU tick, with the IMU as it measures
            measured = -state.accel_mps2 + IMU_BIAS_MPS2 + IMU_SIGMA_MPS2 * rng.standard_normal()
            pi, pedal = pi_step(pi, target, measured, params)
        state, _ = vehicle.step(state, VehicleInputs(0.0, pedal, mu), vp, 0.001)
        times.append(k * 0.001)
        decels.append(-state.accel_mps2)
        if state.speed_mps < 3.0:  # ABS cut-off region: the step is over
            break
    t, d = np.asarray(times), np.asarray(decels)
    return t, np.convolve(d, np.ones(10) / 10, mode="same")  # 10 ms, as the IMU frames see it


@pytest.mark.parametrize(("mu", "speed_kph", "seed"), [(0.85, 60, 0), (0.85, 40, 1), (1.0, 60, 2)])
def test_8_mps2_step_within_300_ms_without_overshoot(
    mu: float, speed_kph: float, seed: int
) -> None:
    target = 8.0
    t, d = step_response(target, mu, speed_kph / 3.6, seed)
    inside = np.flatnonzero(np.abs(d - target) <= 0.1 * target)
    assert inside.size and t[inside[0]] <= 0.300
    assert d.max() <= 1.10 * target
    settled = d[(t > 0.3) & (t < 1.0)]
    assert np.all(np.abs(settled - target) <= 0.1 * target)


def test_step_beyond_the_friction_limit_saturates_without_windup() -> None:
    # at mu = 0.4 only ~3.9 m/s^2 exist: the pedal must not wind up beyond what ABS can use
    t, d = step_response(8.0, 0.4, 60 / 3.6, 3)
    assert d.max() < 4.6
    assert np.mean(d[(t > 0.4) & (t < 1.5)]) > 3.4
