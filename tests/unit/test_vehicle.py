"""Unit tests of plant.vehicle: ABS stops, coast-down, standstill, stiffness/stability,
load transfer, wheel/vehicle speed agreement and parameter validation.

Mean deceleration is measured two ways (both asserted):

* MFDD, the "mean fully developed deceleration" of UN ECE R13-H: ``(v_b² − v_e²) / (2 (s_e − s_b))``
  between ``v_b = 0.8 v0`` and ``v_e = 0.1 v0`` (excludes the hydraulic build-up and the last
  metre);
* ``v0² / (2 d)`` with the stopping distance ``d`` measured from the first instant of full pedal
  (t = 0, dead time and pressure build-up included) to standstill.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from dataclasses import dataclass
from typing import Any

import pytest

from aeb_hil.plant import driver, tyre, vehicle
from aeb_hil.plant.brakes import ABS_DUMP
from aeb_hil.plant.vehicle import VehicleInputs, VehicleParams, VehicleState

DT_S = 0.001
PARAMS = VehicleParams()
PARAMS_NO_ABS = dataclasses.replace(
    PARAMS, brakes=dataclasses.replace(PARAMS.brakes, abs_enabled=False)
)
V60_MPS = 60.0 / 3.6


@dataclass(frozen=True)
class StopRun:
    time_s: list[float]
    speed_mps: list[float]
    distance_m: list[float]
    slip: list[tuple[float, float, float, float]]
    abs_mode: list[tuple[int, int, int, int]]
    omega: list[tuple[float, float, float, float]]
    accel_mps2: list[float]
    final: VehicleState

    @property
    def stop_distance_m(self) -> float:
        return self.final.distance_m

    def mfdd_mps2(self, v0: float) -> float:
        """UN ECE R13-H MFDD between 0.8 v0 and 0.1 v0 (crossings linearly interpolated)."""

        def distance_at(v_cross: float) -> float:
            prev_v, prev_d = v0, 0.0
            for v, d in zip(self.speed_mps, self.distance_m, strict=True):
                if v <= v_cross:
                    return prev_d + (d - prev_d) * (prev_v - v_cross) / (prev_v - v)
                prev_v, prev_d = v, d
            raise AssertionError("speed never fell to the crossing")

        vb, ve = 0.8 * v0, 0.1 * v0
        return (vb * vb - ve * ve) / (2.0 * (distance_at(ve) - distance_at(vb)))


def _stop(mu: float, v0: float = V60_MPS, params: VehicleParams = PARAMS, extra_s: float = 0.5):
    state = vehicle.initial_state(v0, params)
    inputs = VehicleInputs(throttle=0.0, brake_pedal=1.0, road_mu=mu)
    run = StopRun([], [], [], [], [], [], [], state)
    t = 0.0
    rest_steps = 0
    while rest_steps < round(extra_s / DT_S):
        state, out = vehicle.step(state, inputs, params, DT_S)
        t += DT_S
        run.time_s.append(t)
        run.speed_mps.append(out.speed_mps)
        run.distance_m.append(out.distance_m)
        run.slip.append(out.slip)
        run.abs_mode.append(out.abs_mode)
        run.omega.append(state.wheel_omega_radps)
        run.accel_mps2.append(out.accel_mps2)
        if state.speed_mps == 0.0:
            rest_steps += 1
        assert t < 30.0, "vehicle did not stop"
    return dataclasses.replace(run, final=state)


@pytest.fixture(scope="module")
def abs_stops() -> dict[float, StopRun]:
    return {mu: _stop(mu) for mu in (0.85, 0.4)}


# (μ, MFDD band in m/s²) from the project issue; the paper saw ≈ 8.3 m/s² at μ = 0.85.
ABS_TARGETS = [(0.85, 8.0, 8.5), (0.4, 3.7, 4.0)]


@pytest.mark.parametrize(("mu", "a_lo", "a_hi"), ABS_TARGETS)
def test_abs_stop_mean_deceleration(
    abs_stops: dict[float, StopRun], mu: float, a_lo: float, a_hi: float
) -> None:
    run = abs_stops[mu]
    mfdd = run.mfdd_mps2(V60_MPS)
    assert a_lo <= mfdd <= a_hi
    # Physical ceiling: friction potential plus rolling resistance and drag at 60 km/h.
    ceiling = mu * 9.81 + vehicle.resistance_force_n(V60_MPS, PARAMS) / PARAMS.mass_kg
    assert mfdd < ceiling


@pytest.mark.parametrize(("mu", "a_lo", "a_hi"), ABS_TARGETS)
def test_abs_stop_distance_from_first_instant_of_full_pedal(
    abs_stops: dict[float, StopRun], mu: float, a_lo: float, a_hi: float
) -> None:
    run = abs_stops[mu]
    d = run.stop_distance_m
    v2 = V60_MPS * V60_MPS
    # Within 10 % of v0² / (2 a_mean) for a_mean in the band ...
    assert 0.9 * v2 / (2.0 * a_hi) <= d <= 1.1 * v2 / (2.0 * a_lo)
    # ... and within 10 % of v0² / (2 MFDD) of this very stop (dead time and build-up included).
    assert d == pytest.approx(v2 / (2.0 * run.mfdd_mps2(V60_MPS)), rel=0.10)
    # The dead time and build-up cost distance: v0²/(2d) is below the MFDD.
    assert v2 / (2.0 * d) < run.mfdd_mps2(V60_MPS)


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_abs_keeps_slip_near_peak(abs_stops: dict[float, StopRun], mu: float) -> None:
    run = abs_stops[mu]
    peak = tyre.peak_slip()
    # From the first ABS intervention down to 3 m/s (the ABS cuts off at 1 m/s; in the last
    # metres the wheel dynamics are faster than the 5 ms control cycle).
    first = next(k for k, m in enumerate(run.abs_mode) if any(m))
    regulated = [k for k in range(first, len(run.speed_mps)) if run.speed_mps[k] > 3.0]
    assert len(regulated) > 1000
    slips = [run.slip[k][i] for k in regulated for i in range(4)]
    assert sum(abs(s - peak) for s in slips) / len(slips) < 0.09
    assert statistics.median(slips) == pytest.approx(peak, abs=0.03)
    utilisation = [tyre.burckhardt_normalised(s) for s in slips]
    assert sum(utilisation) / len(utilisation) > 0.94
    assert sum(u >= 0.9 for u in utilisation) / len(utilisation) > 0.8
    # No wheel locks while the ABS regulates.
    assert max(slips) < 0.5
    # The ABS cycles (dump phases recur) on every wheel.
    for i in range(4):
        dumps = sum(
            1
            for k in range(first + 1, regulated[-1])
            if run.abs_mode[k][i] == ABS_DUMP and run.abs_mode[k - 1][i] != ABS_DUMP
        )
        assert dumps >= 5


def test_without_abs_the_wheels_lock() -> None:
    run = _stop(0.85, params=PARAMS_NO_ABS)
    with_abs = _stop(0.85)
    locked_from = next(k for k, w in enumerate(run.omega) if w == (0.0, 0.0, 0.0, 0.0))
    assert run.time_s[locked_from] < 0.3
    # Once locked the wheels stay locked to standstill (slip = 1 above v_min).
    assert all(w == (0.0, 0.0, 0.0, 0.0) for w in run.omega[locked_from:])
    assert all(
        s == (1.0, 1.0, 1.0, 1.0)
        for s, v in zip(run.slip[locked_from:], run.speed_mps[locked_from:], strict=True)
        if v > PARAMS.tyre.v_min_mps
    )
    # Sliding friction μ f(1)/f_max ≈ 0.65 μ: a much longer stop than with ABS.
    assert run.stop_distance_m > 1.3 * with_abs.stop_distance_m
    assert all(m == (0, 0, 0, 0) for m in run.abs_mode)


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_full_braking_to_rest_is_monotone_and_stays_at_rest(
    abs_stops: dict[float, StopRun], mu: float
) -> None:
    run = abs_stops[mu]
    assert all(b <= a for a, b in zip(run.speed_mps, run.speed_mps[1:], strict=False))
    assert min(run.speed_mps) == 0.0
    assert run.final.speed_mps == 0.0
    assert run.final.wheel_omega_radps == (0.0, 0.0, 0.0, 0.0)
    assert all(d2 >= d1 for d1, d2 in zip(run.distance_m, run.distance_m[1:], strict=False))
    # Deceleration never beyond what friction and resistances allow (no solver spikes).
    assert min(run.accel_mps2) > -(mu * 9.81 + 0.3)


def _hold(state: VehicleState, inputs: VehicleInputs, seconds: float, params=PARAMS):
    outs = []
    for _ in range(round(seconds / DT_S)):
        state, out = vehicle.step(state, inputs, params, DT_S)
        outs.append(out)
    return state, outs


@pytest.mark.parametrize("pedal", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("mu", [0.1, 0.85, 1.5])
def test_vehicle_at_rest_stays_at_rest(pedal: float, mu: float) -> None:
    state = vehicle.initial_state(0.0, PARAMS)
    state, outs = _hold(state, VehicleInputs(0.0, pedal, mu), 3.0)
    assert state.speed_mps == 0.0
    assert state.distance_m == 0.0
    assert state.wheel_omega_radps == (0.0, 0.0, 0.0, 0.0)
    assert all(o.accel_mps2 == 0.0 for o in outs)
    assert all(o.fx_n == (0.0, 0.0, 0.0, 0.0) for o in outs)


def test_stopped_vehicle_stays_at_rest_after_brake_release(abs_stops: dict[float, StopRun]) -> None:
    state = abs_stops[0.85].final
    distance = state.distance_m
    state, _ = _hold(state, VehicleInputs(0.0, 0.0, 0.85), 2.0)
    assert state.speed_mps == 0.0
    assert state.distance_m == distance
    assert state.wheel_omega_radps == (0.0, 0.0, 0.0, 0.0)


def _stiffness_times_dt(speed_mps: float) -> float:
    """Explicit-Euler figure ``dt · r² ∂Fx/∂(ωr)/ I`` of the free-rolling front wheel."""
    p = PARAMS
    fz = 0.5 * p.mass_kg * p.gravity_mps2 * p.cg_to_rear_axle_m / p.wheelbase_m
    k_slip = fz * 0.85 * tyre.burckhardt_normalised_slope(0.0)  # N per unit slip, ≈ 1e5
    denom = max(speed_mps, p.tyre.v_min_mps)
    return DT_S * p.wheel_radius_m**2 * k_slip / (p.wheel_inertia_front_kgm2 * denom)


def test_wheel_dynamics_really_are_stiff_at_low_speed() -> None:
    # The claim: tyre stiffness ~1e5 N/unit slip and r²k/(I v) > 2/dt near standstill,
    # i.e. explicit Euler would diverge in the stability tests below.
    p = PARAMS
    fz = 0.5 * p.mass_kg * p.gravity_mps2 * p.cg_to_rear_axle_m / p.wheelbase_m
    assert fz * 0.85 * tyre.burckhardt_normalised_slope(0.0) == pytest.approx(9.0e4, rel=0.1)
    assert _stiffness_times_dt(0.5) > 2.0
    assert _stiffness_times_dt(0.0) > 2.0


@pytest.mark.parametrize("speed_mps", [0.05, 0.5, 2.0])
def test_coasting_at_low_speed_is_stable(speed_mps: float) -> None:
    state = vehicle.initial_state(speed_mps, PARAMS)
    state, outs = _hold(state, VehicleInputs(0.0, 0.0, 0.85), 0.5 + speed_mps / 0.1)
    speeds = [o.speed_mps for o in outs]
    assert all(b <= a for a, b in itertools.pairwise(speeds))
    # Free-rolling wheels track the vehicle: no oscillation of the stiff wheel mode.
    for o in outs:
        for w in o.wheel_speed_mps:
            assert abs(w - o.speed_mps) < 1e-3
    assert state.speed_mps == 0.0


@pytest.mark.parametrize("speed_mps", [0.5, 3.0])
def test_locked_wheel_without_abs_at_low_speed_is_stable(speed_mps: float) -> None:
    state = vehicle.initial_state(speed_mps, PARAMS_NO_ABS)
    state, outs = _hold(state, VehicleInputs(0.0, 1.0, 0.85), 2.0, PARAMS_NO_ABS)
    speeds = [o.speed_mps for o in outs]
    assert all(b <= a for a, b in itertools.pairwise(speeds))
    omegas = [w for o in outs for w in o.wheel_speed_mps]
    assert min(omegas) >= 0.0
    # Once a wheel is locked it stays locked (no chatter between lock and spin).
    for i in range(4):
        trace = [o.wheel_speed_mps[i] for o in outs]
        first_zero = trace.index(0.0)
        assert all(x == 0.0 for x in trace[first_zero:])
    assert state.speed_mps == 0.0
    assert all(o.accel_mps2 > -(0.85 * 9.81 + 0.3) for o in outs)


def test_pedal_step_at_walking_speed_with_abs_is_stable() -> None:
    state = vehicle.initial_state(0.5, PARAMS)
    state, outs = _hold(state, VehicleInputs(0.0, 1.0, 0.85), 1.0)
    speeds = [o.speed_mps for o in outs]
    assert all(b <= a for a, b in itertools.pairwise(speeds))
    assert state.speed_mps == 0.0
    assert state.wheel_omega_radps == (0.0, 0.0, 0.0, 0.0)


def _coast_closed_form(v0: float, t: float, m_eff: float) -> float:
    # m_eff dv/dt = −(c v² + b): v(t) = √(b/c) tan(atan(v0 √(c/b)) − √(bc) t / m_eff)
    p = PARAMS
    c = 0.5 * p.air_density_kgpm3 * p.drag_coefficient * p.frontal_area_m2
    b = p.rolling_resistance_coefficient * p.mass_kg * p.gravity_mps2
    return math.sqrt(b / c) * math.tan(
        math.atan(v0 * math.sqrt(c / b)) - math.sqrt(b * c) * t / m_eff
    )


def test_coast_down_matches_closed_form() -> None:
    p = PARAMS
    # Free-rolling wheels add their rotational inertia: m_eff = m + Σ I / r² (+3 %).
    m_eff = p.mass_kg + 2 * (p.wheel_inertia_front_kgm2 + p.wheel_inertia_rear_kgm2) / (
        p.wheel_radius_m**2
    )
    v0 = 30.0
    state = vehicle.initial_state(v0, p)
    inputs = VehicleInputs(0.0, 0.0, 0.85)
    for k in range(1, 20001):
        state, _out = vehicle.step(state, inputs, p, DT_S)
        if k % 5000 == 0:
            assert state.speed_mps == pytest.approx(
                _coast_closed_form(v0, k * DT_S, m_eff), rel=2e-3
            )
    # 20 s of coasting from 108 km/h lose about 6 m/s.
    assert 22.5 < state.speed_mps < 25.0


@pytest.mark.parametrize("speed_mps", [5.0, 15.0, 30.0])
def test_coast_down_deceleration_is_drag_plus_rolling_over_mass(speed_mps: float) -> None:
    p = PARAMS
    state = vehicle.initial_state(speed_mps, p)
    state, outs = _hold(state, VehicleInputs(0.0, 0.0, 0.85), 0.2)
    out = outs[-1]
    resistance = vehicle.resistance_force_n(speed_mps, p)
    m_eff = p.mass_kg + 2 * (p.wheel_inertia_front_kgm2 + p.wheel_inertia_rear_kgm2) / (
        p.wheel_radius_m**2
    )
    assert -out.accel_mps2 == pytest.approx(resistance / m_eff, rel=5e-3)
    assert -out.accel_mps2 == pytest.approx(resistance / p.mass_kg, rel=0.04)
    # Closed form of the two terms at 30 m/s: ½ ρ c_d A v² = 363.8 N, c_rr m g = 164.8 N.
    assert vehicle.resistance_force_n(30.0, p) == pytest.approx(363.83 + 164.81, abs=0.01)


def test_wheel_speed_equals_vehicle_speed_at_constant_speed() -> None:
    dparams = driver.DriverParams(set_speed_mps=V60_MPS)
    dstate = driver.initial_state(dparams, vehicle.equilibrium_throttle(V60_MPS, PARAMS))
    state = vehicle.initial_state(V60_MPS, PARAMS)
    for _ in range(10000):
        dstate, dout = driver.step(dstate, driver.DriverInputs(state.speed_mps), dparams, DT_S)
        state, out = vehicle.step(
            state, VehicleInputs(dout.throttle, dout.brake_pedal, 0.85), PARAMS, DT_S
        )
        assert abs(out.speed_mps - V60_MPS) < 0.05
        # Driven front wheels: tiny traction slip; undriven rear wheels roll freely.
        for w in out.wheel_speed_mps[:2]:
            assert 0.0 <= w - out.speed_mps < 0.05
        for w in out.wheel_speed_mps[2:]:
            assert abs(w - out.speed_mps) < 1e-3
    assert out.master_pressure_bar == 0.0


def test_load_transfer_under_braking(abs_stops: dict[float, StopRun]) -> None:
    p = PARAMS
    state = vehicle.initial_state(V60_MPS, p)
    state, outs = _hold(state, VehicleInputs(0.0, 1.0, 0.85), 0.6)
    out = outs[-1]
    static_front = p.mass_kg * p.gravity_mps2 * p.cg_to_rear_axle_m / p.wheelbase_m
    prev_accel = outs[-2].accel_mps2
    expected_front = (
        p.mass_kg
        * (p.gravity_mps2 * p.cg_to_rear_axle_m - prev_accel * p.cg_height_m)
        / p.wheelbase_m
    )
    fz = out.fz_n
    assert fz[0] == fz[1] and fz[2] == fz[3]
    assert fz[0] + fz[1] == pytest.approx(expected_front)
    assert sum(fz) == pytest.approx(p.mass_kg * p.gravity_mps2)
    # About 8 m/s² moves ≈ 2.3 kN from the rear to the front axle.
    assert fz[0] + fz[1] - static_front == pytest.approx(2300.0, rel=0.1)


def test_newton_balance_of_outputs() -> None:
    p = PARAMS
    state = vehicle.initial_state(V60_MPS, p)
    for k in range(800):
        v_old = state.speed_mps
        state, out = vehicle.step(state, VehicleInputs(0.0, 1.0 if k > 50 else 0.0, 0.85), p, DT_S)
        force = sum(out.fx_n) - vehicle.resistance_force_n(v_old, p)
        assert p.mass_kg * out.accel_mps2 == pytest.approx(force, rel=1e-9, abs=1e-6)


def test_accelerating_from_rest_moves_forward() -> None:
    state = vehicle.initial_state(0.0, PARAMS)
    state, outs = _hold(state, VehicleInputs(0.5, 0.0, 0.85), 3.0)
    speeds = [o.speed_mps for o in outs]
    assert all(b >= a for a, b in itertools.pairwise(speeds))
    # Half throttle: 750 N·m at the wheels → 2.4 kN, minus rolling resistance, over m_eff.
    assert outs[-1].accel_mps2 == pytest.approx(1.55, rel=0.05)
    assert all(s < 0.0 for s in outs[-1].slip[:2])  # traction slip on the driven wheels
    assert all(abs(s) < 1e-3 for s in outs[-1].slip[2:])


def test_too_little_throttle_does_not_creep_from_rest() -> None:
    # Less drive torque than rolling resistance: the car stays put (no creep either way).
    throttle = 0.5 * vehicle.equilibrium_throttle(0.0, PARAMS)
    state = vehicle.initial_state(0.0, PARAMS)
    state, _ = _hold(state, VehicleInputs(throttle, 0.0, 0.85), 1.0)
    assert state.speed_mps == 0.0
    assert state.distance_m == 0.0


def test_equilibrium_throttle_holds_speed() -> None:
    throttle = vehicle.equilibrium_throttle(V60_MPS, PARAMS)
    assert throttle == pytest.approx(vehicle.resistance_force_n(V60_MPS, PARAMS) * 0.31 / 1500.0)
    state = vehicle.initial_state(V60_MPS, PARAMS)
    state, _ = _hold(state, VehicleInputs(throttle, 0.0, 0.85), 2.0)
    assert state.speed_mps == pytest.approx(V60_MPS, abs=2e-3)


def test_initial_state() -> None:
    state = vehicle.initial_state(10.0, PARAMS)
    assert state.speed_mps == 10.0
    assert state.wheel_omega_radps == (10.0 / 0.31,) * 4
    assert state.distance_m == 0.0
    assert state.brakes.master_pressure_bar == 0.0
    with pytest.raises(ValueError, match="speed_mps"):
        vehicle.initial_state(-1.0, PARAMS)
    with pytest.raises(ValueError, match="speed_mps"):
        vehicle.initial_state(math.nan, PARAMS)


def test_step_is_pure_and_deterministic() -> None:
    state = vehicle.initial_state(V60_MPS, PARAMS)
    state, _ = _hold(state, VehicleInputs(0.0, 1.0, 0.85), 0.3)
    inputs = VehicleInputs(0.0, 1.0, 0.85)
    assert vehicle.step(state, inputs, PARAMS, DT_S) == vehicle.step(state, inputs, PARAMS, DT_S)


def test_compact_car_defaults() -> None:
    p = PARAMS
    assert 1300.0 <= p.mass_kg <= 1500.0
    assert 4.3 <= p.length_m <= 4.5
    assert p.width_m == pytest.approx(1.8)
    assert p.cg_to_rear_axle_m / p.wheelbase_m == pytest.approx(0.6)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mass_kg", -1400.0),
        ("mass_kg", 0.0),
        ("mass_kg", math.nan),
        ("wheelbase_m", 0.0),
        ("cg_height_m", -0.5),
        ("wheel_radius_m", 0.0),
        ("wheel_inertia_front_kgm2", -1.0),
        ("wheel_inertia_rear_kgm2", math.inf),
        ("max_drive_torque_nm", 0.0),
        ("drag_coefficient", -0.3),
        ("frontal_area_m2", math.nan),
        ("rolling_resistance_coefficient", -0.01),
        ("rolling_resistance_coefficient", 0.5),
        ("cg_to_front_axle_m", 3.0),
        ("gravity_mps2", 0.0),
    ],
)
def test_vehicle_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        kwargs: dict[str, Any] = {field: value}
        VehicleParams(**kwargs)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("road_mu", {"road_mu": 0.0}),
        ("road_mu", {"road_mu": -0.2}),
        ("road_mu", {"road_mu": 1.51}),
        ("road_mu", {"road_mu": math.nan}),
        ("throttle", {"throttle": 1.01}),
        ("throttle", {"throttle": -0.01}),
        ("brake_pedal", {"brake_pedal": 1.2}),
        ("brake_pedal", {"brake_pedal": math.nan}),
    ],
)
def test_inputs_validation_names_the_field(field: str, kwargs: dict[str, float]) -> None:
    values = {"throttle": 0.0, "brake_pedal": 0.0, "road_mu": 0.85, **kwargs}
    with pytest.raises(ValueError, match=field):
        VehicleInputs(**values)


@pytest.mark.parametrize("mu", [1e-3, 1.5])
def test_inputs_accept_mu_boundaries(mu: float) -> None:
    assert VehicleInputs(0.0, 0.0, mu).road_mu == mu
