"""Hypothesis properties of the ego-vehicle plant (plant.vehicle with brakes, tyres, ABS)."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.plant import vehicle
from aeb_hil.plant.vehicle import VehicleInputs, VehicleParams

DT_S = 0.001
PARAMS = VehicleParams()
PARAMS_NO_ABS = dataclasses.replace(
    PARAMS, brakes=dataclasses.replace(PARAMS.brakes, abs_enabled=False)
)

# A pedal sequence: segments of (pedal value, duration in steps); pedal jumps are allowed.
segments = st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 400)), min_size=1, max_size=8)
speeds = st.floats(0.0, 40.0)
mus = st.floats(0.05, 1.5)


def _run(
    speed_mps: float,
    mu: float,
    pedal_segments: list[tuple[float, int]],
    throttle_segments: list[tuple[float, int]] | None,
    params: VehicleParams,
):
    state = vehicle.initial_state(speed_mps, params)
    pedals = [p for p, n in pedal_segments for _ in range(n)]
    if throttle_segments is None:
        throttles = [0.0] * len(pedals)
    else:
        throttles = [t for t, n in throttle_segments for _ in range(n)]
    steps = min(len(pedals), len(throttles))
    for k in range(steps):
        new_state, out = vehicle.step(
            state, VehicleInputs(throttles[k], pedals[k], mu), params, DT_S
        )
        yield state, new_state, out
        state = new_state


@settings(max_examples=40, deadline=None)
@given(speed=speeds, mu=mus, pedal=segments, use_abs=st.booleans())
def test_kinetic_energy_never_increases_without_throttle(
    speed: float, mu: float, pedal: list[tuple[float, int]], use_abs: bool
) -> None:
    params = PARAMS if use_abs else PARAMS_NO_ABS
    for old, new, _ in _run(speed, mu, pedal, None, params):
        e_old = vehicle.kinetic_energy_j(old, params)
        e_new = vehicle.kinetic_energy_j(new, params)
        assert e_new <= e_old + 1e-9 * (1.0 + e_old)


@settings(max_examples=40, deadline=None)
@given(
    speed=speeds,
    mu=mus,
    pedal=segments,
    throttle=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 400)), min_size=1, max_size=8),
    use_abs=st.booleans(),
)
def test_speeds_never_negative_and_outputs_finite(
    speed: float,
    mu: float,
    pedal: list[tuple[float, int]],
    throttle: list[tuple[float, int]],
    use_abs: bool,
) -> None:
    params = PARAMS if use_abs else PARAMS_NO_ABS
    for _, new, out in _run(speed, mu, pedal, throttle, params):
        assert new.speed_mps >= 0.0
        assert all(w >= 0.0 for w in new.wheel_omega_radps)
        scalars = (
            out.speed_mps,
            out.distance_m,
            out.accel_mps2,
            out.master_pressure_bar,
            out.front_pressure_bar,
            out.rear_pressure_bar,
        )
        quads = (
            *out.wheel_speed_mps,
            *out.slip,
            *out.fx_n,
            *out.fz_n,
            *out.brake_torque_nm,
            *out.wheel_pressure_bar,
        )
        assert all(math.isfinite(x) for x in (*scalars, *quads))
        assert all(-1.0 <= s <= 1.0 for s in out.slip)
        assert 0.0 <= out.master_pressure_bar <= params.brakes.max_pressure_bar
        assert all(0.0 <= p <= out.master_pressure_bar for p in out.wheel_pressure_bar)
        # The tyre force never exceeds the friction potential μ·Fz (the curve's peak) by more
        # than the step's Newton tolerance (0.2 % of μ·m·g + 1 N).
        tol_n = 2e-3 * mu * params.mass_kg * params.gravity_mps2 + 1.0 + 1e-6
        assert all(abs(f) <= mu * fz + tol_n for f, fz in zip(out.fx_n, out.fz_n, strict=True))
        # Physical bound on the body acceleration: friction plus resistances.
        assert out.accel_mps2 >= -(mu + 0.5) * params.gravity_mps2 - 1.0


@settings(max_examples=30, deadline=None)
@given(speed=speeds, mu=mus, pedal=segments, throttle=st.floats(0.0, 1.0))
def test_distance_never_decreases(
    speed: float, mu: float, pedal: list[tuple[float, int]], throttle: float
) -> None:
    for old, new, _ in _run(speed, mu, pedal, [(throttle, 4000)], PARAMS):
        assert new.distance_m >= old.distance_m
