"""Friction estimator: Kalman speed/bias, force fallback and μ identification on simulated braking.

The data come from a small braking simulation inside this file (4 kHz): a quarter-car per wheel
with the plant's μ-scaled Burckhardt tyre, brake hydraulics with a first-order lag, per-axle ABS
holding slip near the peak, longitudinal load transfer, aerodynamic/rolling drag and a driven
front axle while cruising. Sensors are sampled at 10 ms (or jittered 8–20 ms) with seeded noise
and a constant IMU bias. The simulation shares only the *tyre curve family* with the estimator;
vehicle values are the estimator's defaults (the lead aligns them with the plant).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.ecu_emulator.friction import (
    DRY_ASPHALT,
    WET_ASPHALT,
    BurckhardtCurve,
    FrictionEstimate,
    FrictionEstimator,
    FrictionEstimatorParams,
    FrictionMeasurement,
    SpeedBiasKalman,
    burckhardt_mu,
)

G = 9.81
PARAMS = FrictionEstimatorParams()


# ------------------------------------------------------------------------------------------
# Braking simulation (test fixture, not production code)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    mu: float
    curve: BurckhardtCurve = DRY_ASPHALT
    seed: int = 1
    v0_mps: float = 25.0
    cruise_s: float = 1.0
    brake_s: float = 1.5
    brake: bool = True  # False: keep cruising (drive torque balances drag)
    coast: bool = False  # True: no drive torque and no brake after cruise_s
    pressure_rate_bar_per_s: float = 400.0  # AEB full-brake rise; a pedal ramp is slower
    max_pressure_bar: float = 150.0
    abs_target_slip: float = 0.12
    imu_bias_mps2: float = 0.3
    jitter: bool = False
    cyber_tyre: bool = True
    wheel_noise_mps: float = 0.02
    ax_noise_mps2: float = 0.05
    pressure_noise_bar: float = 0.3
    fx_noise_n: float = 60.0
    fz_noise_n: float = 40.0


@dataclass(frozen=True)
class SimResult:
    measurements: list[FrictionMeasurement]
    true_speed_mps: np.ndarray
    true_slip: np.ndarray  # (n, 4)
    brake_start_s: float


def simulate(sc: Scenario) -> SimResult:
    rng = np.random.default_rng(sc.seed)
    p = PARAMS
    dt = 2.5e-4
    m = p.vehicle_mass_kg
    r = p.wheel_radius_m
    inertia = p.wheel_inertia_kgm2
    gain = np.array(
        [p.brake_torque_per_bar_front_nm] * 2 + [p.brake_torque_per_bar_rear_nm] * 2, dtype=float
    )
    v = sc.v0_mps
    w = np.full(4, v)
    a = 0.0
    p_cmd = np.zeros(2)
    p_act = np.zeros(2)
    t_end = sc.cruise_s + sc.brake_s
    next_sample = 0.0
    out: list[FrictionMeasurement] = []
    speeds: list[float] = []
    slips: list[np.ndarray] = []
    steps = round(t_end / dt)
    fz = np.zeros(4)
    fx = np.zeros(4)
    for k in range(steps + 1):
        t = k * dt
        drag = 0.35 * v * v + 0.012 * m * G
        braking = sc.brake and t >= sc.cruise_s
        drive = np.zeros(4)
        if t < sc.cruise_s or not (sc.brake or sc.coast):
            drive[:2] = 0.5 * drag * r  # driven front axle balances drag
        # load transfer (a < 0 loads the front)
        transfer = m * a * p.cg_height_m / p.wheelbase_m
        front = 0.5 * (m * G * p.front_static_load_fraction - transfer)
        rear = 0.5 * (m * G * (1.0 - p.front_static_load_fraction) + transfer)
        fz = np.array([front, front, rear, rear])
        slip = (v - w) / max(v, 0.5)
        mux = np.sign(slip) * sc.mu * sc.curve.normalised(np.abs(slip))
        fx = -mux * fz
        # brake hydraulics: demand ramp, ABS per axle, first-order lag (tau 20 ms)
        if braking:
            demand = min(sc.pressure_rate_bar_per_s * (t - sc.cruise_s), sc.max_pressure_bar)
            for ax in range(2):
                axle_slip = float(slip[2 * ax : 2 * ax + 2].max())
                if axle_slip > sc.abs_target_slip:
                    p_cmd[ax] = max(p_cmd[ax] - 1500.0 * dt, 0.0)
                else:
                    p_cmd[ax] = min(p_cmd[ax] + 1000.0 * dt, demand)
        p_act += dt / 0.02 * (p_cmd - p_act)
        torque = gain * np.repeat(p_act, 2)
        # wheel dynamics: I ω' = T_drive - T_brake - r Fx, with w = ω r
        w = np.maximum(w + dt * r * (drive - torque - r * fx) / inertia, 0.0)
        a = (float(fx.sum()) - drag) / m
        v = max(v + dt * a, 0.0)
        if t >= next_sample - 1e-12:
            ax_meas = a + sc.imu_bias_mps2 + rng.normal(0.0, sc.ax_noise_mps2)
            ws = w + rng.normal(0.0, sc.wheel_noise_mps, 4)
            pf, pr = p_act + rng.normal(0.0, sc.pressure_noise_bar, 2)
            fx_m = fx + rng.normal(0.0, sc.fx_noise_n, 4)
            fz_m = fz + rng.normal(0.0, sc.fz_noise_n, 4)
            out.append(
                FrictionMeasurement(
                    time_s=t,
                    wheel_speed_mps=tuple(float(x) for x in ws),  # type: ignore[arg-type]
                    ax_mps2=float(ax_meas),
                    pressure_front_bar=float(pf),
                    pressure_rear_bar=float(pr),
                    tyre_fx_n=tuple(float(x) for x in fx_m) if sc.cyber_tyre else None,  # type: ignore[arg-type]
                    tyre_fz_n=tuple(float(x) for x in fz_m) if sc.cyber_tyre else None,  # type: ignore[arg-type]
                )
            )
            speeds.append(v)
            slips.append(slip.copy())
            next_sample += float(rng.uniform(0.008, 0.020)) if sc.jitter else 0.01
    return SimResult(out, np.array(speeds), np.array(slips), sc.cruise_s)


def run(sc: Scenario, params: FrictionEstimatorParams = PARAMS) -> tuple[SimResult, list]:
    sim = simulate(sc)
    est = FrictionEstimator(params)
    return sim, [est.update(m) for m in sim.measurements]


def times(sim: SimResult) -> np.ndarray:
    return np.array([m.time_s for m in sim.measurements])


simulate_cached = lru_cache(maxsize=None)(simulate)


def run_cached(sc: Scenario) -> tuple[SimResult, list[FrictionEstimate]]:
    sim = simulate_cached(sc)
    est = FrictionEstimator(PARAMS)
    return sim, [est.update(m) for m in sim.measurements]


def after(sim: SimResult, ests: list[FrictionEstimate], delay_s: float) -> list[FrictionEstimate]:
    t = times(sim)
    return [e for e, tk in zip(ests, t, strict=True) if tk >= sim.brake_start_s + delay_s]


def before_braking(sim: SimResult, ests: list[FrictionEstimate]) -> list[FrictionEstimate]:
    t = times(sim)
    return [e for e, tk in zip(ests, t, strict=True) if tk < sim.brake_start_s]


def cruise_tail(last: FrictionMeasurement, speed_mps: float, bias_mps2: float, n: int) -> list:
    """Noise-free constant-speed continuation of a run (brakes released, rolling resistance)."""
    return [
        FrictionMeasurement(
            time_s=last.time_s + 0.01 * (k + 1),
            wheel_speed_mps=(speed_mps,) * 4,
            ax_mps2=bias_mps2,
            pressure_front_bar=0.0,
            pressure_rear_bar=0.0,
            tyre_fx_n=(-45.0,) * 4,
            tyre_fz_n=(3700.0,) * 4,
        )
        for k in range(n)
    ]


# ------------------------------------------------------------------------------------------
# Reference curves
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("curve", PARAMS.reference_curves, ids=lambda c: c.name)
def test_normalised_reference_curve_peaks_at_one(curve: BurckhardtCurve) -> None:
    lam = np.linspace(0.0, 1.0, 20001)
    g = curve.normalised(lam)
    assert g.max() == pytest.approx(1.0, abs=1e-6)
    assert float(curve.normalised(np.array(curve.peak_slip))) == pytest.approx(1.0, abs=1e-12)
    if curve.c3 > 0.0:  # a true maximum (ice saturates monotonically: peak at λ = 1)
        assert lam[int(np.argmax(g))] == pytest.approx(curve.peak_slip, abs=1e-3)
    assert g[0] == 0.0


def test_dry_asphalt_is_the_plant_curve() -> None:
    # Burckhardt dry asphalt peaks at λ* = ln(c1 c2 / c3) / c2 ≈ 0.170 with f(λ*) ≈ 1.1700
    assert DRY_ASPHALT.peak_slip == pytest.approx(0.1700, abs=5e-4)
    assert DRY_ASPHALT.peak_value == pytest.approx(1.1700, abs=5e-4)
    for mu in (0.4, 0.85):
        assert burckhardt_mu(DRY_ASPHALT.peak_slip, mu) == pytest.approx(mu)
        assert burckhardt_mu(0.05, mu) < mu


@pytest.mark.parametrize(
    ("c1", "c2", "c3"),
    [(0.0, 20.0, 0.5), (1.0, 0.0, 0.5), (1.0, 20.0, -0.1), (0.1, 1.0, 0.2), (math.nan, 1, 0)],
)
def test_invalid_curve_rejected(c1: float, c2: float, c3: float) -> None:
    with pytest.raises(ValueError):
        BurckhardtCurve("bad", c1, c2, c3)


# ------------------------------------------------------------------------------------------
# Parameters
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field_name", "value"),
    [
        ("accel_noise_std_mps2", 0.0),
        ("wheel_speed_noise_std_mps", -0.1),
        ("wheel_radius_m", math.inf),
        ("wheel_inertia_kgm2", 0.0),
        ("brake_torque_per_bar_front_nm", -1.0),
        ("window_s", 0.0),
        ("memory_s", math.nan),
        ("max_pairs", 0),
        ("min_pairs", 1.5),
        ("wheel_accel_filter_tau_s", -0.01),
        ("bias_walk_mps2_per_sqrt_s", -1e-3),
        ("reference_curves", ()),
    ],
)
def test_invalid_params_name_the_field(field_name: str, value: Any) -> None:
    with pytest.raises(ValueError, match=field_name):
        replace(PARAMS, **{field_name: value})


@pytest.mark.parametrize(
    "changes",
    [
        {"min_pairs": 500, "max_pairs": 400},
        {"front_static_load_fraction": 1.0},
        {"excitation_low": 0.9, "excitation_full": 0.9},
        {"mu_min": 1.5, "mu_max": 1.5},
    ],
)
def test_inconsistent_params_rejected(changes: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        replace(PARAMS, **changes)


def test_zero_tau_and_zero_bias_walk_are_allowed() -> None:
    p = replace(PARAMS, wheel_accel_filter_tau_s=0.0, bias_walk_mps2_per_sqrt_s=0.0)
    assert p.wheel_accel_filter_tau_s == 0.0


# ------------------------------------------------------------------------------------------
# Identification on simulated braking
# ------------------------------------------------------------------------------------------
ABS_CASES = [
    Scenario(mu=0.85, seed=1),
    Scenario(mu=0.4, seed=1),
    Scenario(mu=0.85, seed=2, jitter=True, imu_bias_mps2=-0.4),
    Scenario(mu=0.4, seed=3, jitter=True, imu_bias_mps2=0.5),
]


@pytest.mark.parametrize("sc", ABS_CASES, ids=lambda s: f"mu{s.mu}-seed{s.seed}-jit{s.jitter}")
def test_converges_within_10_percent_half_a_second_after_braking(sc: Scenario) -> None:
    sim, ests = run_cached(sc)
    late = after(sim, ests, 0.5)
    assert late, "simulation too short"
    for e in late:
        assert e.known
        assert e.mu is not None
        assert abs(e.mu - sc.mu) <= 0.10 * sc.mu
        assert e.confidence >= 0.8
        assert e.force_source == "tyre"
        assert e.reference_curve == DRY_ASPHALT.name


@pytest.mark.parametrize("sc", ABS_CASES[:2], ids=lambda s: f"mu{s.mu}")
def test_unknown_until_braking_excites_slip(sc: Scenario) -> None:
    sim, ests = run_cached(sc)
    pre = before_braking(sim, ests)
    assert len(pre) >= 90
    assert all(not e.known and e.mu is None and e.confidence == 0.0 for e in pre)
    # it takes some slip before anything is reported, but not long with full braking
    first = next(i for i, e in enumerate(ests) if e.known)
    assert sim.brake_start_s < times(sim)[first] <= sim.brake_start_s + 0.2
    assert max(sim.true_slip[first]) >= PARAMS.min_slip_excitation


@pytest.mark.parametrize("sc", ABS_CASES[:2], ids=lambda s: f"mu{s.mu}")
def test_lower_bound_is_a_valid_bound(sc: Scenario) -> None:
    _sim, ests = run_cached(sc)
    known = [e for e in ests if e.known]
    assert known
    for e in known:
        assert e.mu_lower_bound is not None and e.mu is not None
        assert e.mu_lower_bound <= e.mu
        assert e.mu_lower_bound <= 1.03 * sc.mu


@pytest.mark.parametrize(
    "sc",
    [
        Scenario(mu=0.4, brake=False, brake_s=3.0),
        Scenario(mu=0.85, brake=False, brake_s=3.0, cyber_tyre=False),
        Scenario(mu=0.4, brake=False, coast=True, brake_s=3.0),
        Scenario(mu=0.4, brake=False, coast=True, brake_s=3.0, cyber_tyre=False),
        Scenario(mu=0.4, brake=False, coast=True, brake_s=3.0, imu_bias_mps2=-0.6, seed=4),
    ],
    ids=["cruise-tyre", "cruise-pressure", "coast-tyre", "coast-pressure", "coast-bias"],
)
def test_unknown_without_braking(sc: Scenario) -> None:
    _sim, ests = run_cached(sc)
    assert all(not e.known and e.mu is None and e.confidence == 0.0 for e in ests)
    assert max(abs(s) for e in ests for s in e.slip) < PARAMS.min_slip_excitation


@pytest.mark.parametrize("mu", [0.4, 0.85])
def test_pressure_fallback_without_cyber_tyre(mu: float) -> None:
    sc = Scenario(mu=mu, cyber_tyre=False, seed=6)
    sim, ests = run_cached(sc)
    assert all(not e.known for e in before_braking(sim, ests))
    late = after(sim, ests, 0.5)
    assert all(e.force_source == "pressure" for e in ests)
    for e in late:
        assert e.known and e.mu is not None
        assert abs(e.mu - mu) <= 0.10 * mu


def test_pressure_fallback_scales_with_brake_gain_error() -> None:
    """Documented sensitivity: a brake-gain error maps 1:1 onto μ (the force is T/r)."""
    sim = simulate_cached(Scenario(mu=0.85, cyber_tyre=False, seed=6))
    gain = 1.1
    params = replace(
        PARAMS,
        brake_torque_per_bar_front_nm=gain * PARAMS.brake_torque_per_bar_front_nm,
        brake_torque_per_bar_rear_nm=gain * PARAMS.brake_torque_per_bar_rear_nm,
    )
    est = FrictionEstimator(params)
    last = [est.update(m) for m in sim.measurements][-1]
    assert last.mu is not None
    assert last.mu / 0.85 == pytest.approx(gain, abs=0.04)


def test_other_reference_shape_is_identified() -> None:
    sc = Scenario(mu=0.5, curve=WET_ASPHALT, seed=7)
    sim, ests = run_cached(sc)
    for e in after(sim, ests, 0.5):
        assert e.reference_curve == WET_ASPHALT.name
        assert e.mu is not None and abs(e.mu - 0.5) <= 0.05


def test_pedal_ramp_confidence_grows_with_excitation() -> None:
    sc = Scenario(mu=0.85, pressure_rate_bar_per_s=60.0, brake_s=1.6, seed=8)
    _sim, ests = run_cached(sc)
    known = [e for e in ests if e.known]
    first = known[0]
    assert first.mu_lower_bound is not None and first.mu_lower_bound < 0.6 * sc.mu
    assert first.confidence < 0.3  # only the low-slip part of the curve seen so far
    # past the peak: above the ECU's trust threshold (0.8); the identifiability term (a 1 %
    # slip offset still allows 0.90 on this 0.85 road) keeps it below 0.9
    assert known[-1].confidence > 0.8
    assert known[-1].mu is not None and abs(known[-1].mu - sc.mu) <= 0.1 * sc.mu


def test_linear_region_only_gives_low_confidence_and_a_lower_bound() -> None:
    # gentle braking (≈ 0.5 μ g) on a low-μ road: slip ≈ 2–3 %, far below the peak at 17 %
    sc = Scenario(mu=0.4, max_pressure_bar=12.5, brake_s=1.5, seed=9)
    sim, ests = run_cached(sc)
    late = after(sim, ests, 0.5)
    assert max(sim.true_slip[-1]) < 0.05
    assert all(e.known for e in late)
    for e in late:
        assert e.mu_lower_bound is not None and e.mu is not None
        assert e.confidence < 0.4
        assert 0.3 * sc.mu < e.mu_lower_bound < 0.7 * sc.mu
        assert e.mu >= e.mu_lower_bound
        # the data cannot tell the shapes apart: the bound stays well above the true road
        assert e.mu_upper_bound is not None and e.mu_upper_bound > 1.2 * sc.mu


@pytest.mark.parametrize("sc", ABS_CASES)
def test_the_upper_bound_never_falls_below_the_road(sc: Scenario) -> None:
    """Issue 17: the ECU caps the map with mu_upper_bound, so it must be an upper bound: a bound
    below the real road would make Type B brake as if the road were worse than it is."""
    _sim, ests = run_cached(sc)
    bounds = [e.mu_upper_bound for e in ests if e.known]
    assert bounds and all(b is not None and b >= 0.97 * sc.mu for b in bounds)


# ------------------------------------------------------------------------------------------
# Kalman filter: speed and bias
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "sc",
    [*ABS_CASES, Scenario(mu=0.85, cyber_tyre=False, seed=6)],
    ids=["abs085", "abs04", "jit085", "jit04", "pressure085"],
)
def test_speed_tracks_truth_under_braking(sc: Scenario) -> None:
    sim, ests = run_cached(sc)
    t = times(sim)
    v_est = np.array([e.vehicle_speed_mps for e in ests])
    braking = t >= sim.brake_start_s
    err = np.abs(v_est - sim.true_speed_mps)[braking]
    assert err.max() < 0.15  # ≤ 0.6 % of 25 m/s: slip error < 1 % point
    slip_err = np.abs(np.array([e.slip for e in ests]) - sim.true_slip)[braking]
    assert slip_err.max() < 0.015
    bias_at_brake = ests[int(np.searchsorted(t, sim.brake_start_s))].accel_bias_mps2
    assert bias_at_brake == pytest.approx(sc.imu_bias_mps2, abs=0.1)
    # the max-wheel reference would be badly biased under ABS; the KF is not
    wheel_ref = np.array([max(m.wheel_speed_mps) for m in sim.measurements])[braking]
    assert np.abs(wheel_ref - sim.true_speed_mps[braking]).max() > 5 * err.max()


def test_standstill_is_safe() -> None:
    est = FrictionEstimator()
    bias = 0.25
    out: list[FrictionEstimate] = []
    t = 0.0
    v = 10.0
    # brake from 10 m/s to a stop at 6 m/s² with 5 % slip, hold, with repeated time stamps
    while t < 6.0:
        v = max(v - 6.0 * 0.01, 0.0)
        moving = v > 0.0
        w = v * 0.95
        m = FrictionMeasurement(
            time_s=t,
            wheel_speed_mps=(w, w, w, w),
            ax_mps2=(-6.0 if moving else 0.0) + bias,
            pressure_front_bar=40.0,
            pressure_rear_bar=40.0,
            tyre_fx_n=None,
            tyre_fz_n=None,
        )
        out.append(est.update(m))
        out.append(est.update(m))  # duplicate frame: ignored
        t += 0.01
    for e in out:
        assert all(math.isfinite(x) for x in (e.vehicle_speed_mps, e.accel_bias_mps2, *e.slip))
        assert e.vehicle_speed_mps >= 0.0
        assert all(-1.0 <= s <= 1.0 for s in e.slip)
    assert out[-1].vehicle_speed_mps < 0.1
    assert out[-1].accel_bias_mps2 == pytest.approx(bias, abs=0.05)


def test_standstill_from_power_up_stays_unknown() -> None:
    est = FrictionEstimator()
    for k in range(300):
        e = est.update(
            FrictionMeasurement(k * 0.02, (0.0,) * 4, 0.4, 30.0, 30.0, (0.0,) * 4, (3500.0,) * 4)
        )
        assert not e.known and e.vehicle_speed_mps >= 0.0
        assert all(abs(s) < 0.05 for s in e.slip)
    assert e.accel_bias_mps2 == pytest.approx(0.4, abs=0.02)
    assert e.vehicle_speed_mps < 0.05


# ------------------------------------------------------------------------------------------
# Time handling, robustness, memory
# ------------------------------------------------------------------------------------------
def _cruise(t: float, v: float = 20.0) -> FrictionMeasurement:
    return FrictionMeasurement(t, (v,) * 4, 0.0, 0.0, 0.0, None, None)


@pytest.mark.parametrize(
    "bad",
    [
        _cruise(0.02, math.nan),
        replace(_cruise(0.02), ax_mps2=math.inf),
        replace(_cruise(0.02), tyre_fx_n=(0.0, 0.0, math.nan, 0.0), tyre_fz_n=(1.0,) * 4),
        _cruise(0.01),  # same time stamp
        _cruise(0.005),  # time going backwards
    ],
    ids=["nan-wheel", "inf-ax", "nan-fx", "repeat", "backwards"],
)
def test_unusable_measurement_returns_previous_estimate(bad: FrictionMeasurement) -> None:
    est = FrictionEstimator()
    est.update(_cruise(0.0))
    prev = est.update(_cruise(0.01))
    assert est.update(bad) is prev
    assert est.update(_cruise(0.02)).vehicle_speed_mps == pytest.approx(20.0, abs=0.1)


def test_time_gap_reinitialises_speed_from_wheels() -> None:
    est = FrictionEstimator()
    for k in range(50):
        est.update(_cruise(0.01 * k, 20.0))
    e = est.update(_cruise(0.49 + PARAMS.max_gap_s + 0.01, 12.0))
    assert e.vehicle_speed_mps == pytest.approx(12.0, abs=1e-9)


def test_reset_replays_identically() -> None:
    sim = simulate_cached(ABS_CASES[0])
    est = FrictionEstimator()
    first = [est.update(m) for m in sim.measurements[:160]]
    est.reset()
    second = [est.update(m) for m in sim.measurements[:160]]
    assert first == second
    assert any(e.known for e in first)


def test_friction_is_forgotten_after_memory() -> None:
    sc = ABS_CASES[1]
    sim, ests = run_cached(sc)
    est = FrictionEstimator()
    for m in sim.measurements:
        est.update(m)
    tail = cruise_tail(sim.measurements[-1], float(sim.true_speed_mps[-1]), sc.imu_bias_mps2, 1100)
    out = [est.update(m) for m in tail]
    dt_after = np.array([m.time_s for m in tail]) - sim.measurements[-1].time_s
    held = [e for e, d in zip(out, dt_after, strict=True) if d < 0.9 * PARAMS.memory_s]
    assert all(e.known for e in held)
    assert held[0].mu == ests[-1].mu  # no new excitation: the fit is held
    conf = [e.confidence for e in held]
    assert all(a >= b for a, b in itertools.pairwise(conf))  # decays with age
    assert conf[-1] < 0.2 * conf[0]
    assert not out[-1].known and out[-1].mu is None


# ------------------------------------------------------------------------------------------
# The 2x2 filter written out is filterpy's KalmanFilter (issue 14: same equations, floats)
# ------------------------------------------------------------------------------------------
_STEP = st.tuples(
    st.floats(1e-3, 0.2),  # dt
    st.floats(-12.0, 5.0),  # measured acceleration
    st.floats(0.0, 40.0),  # wheel-speed reference
    st.floats(1e-4, 50.0),  # its variance
)


@settings(max_examples=200, deadline=None)
@given(
    v0=st.floats(0.0, 40.0),
    p0=st.floats(1e-3, 10.0),
    steps=st.lists(_STEP, min_size=1, max_size=60),
)
def test_the_written_out_filter_is_filterpys_kalman_filter(
    v0: float, p0: float, steps: list[tuple[float, float, float, float]]
) -> None:
    from filterpy.kalman import KalmanFilter

    reference = KalmanFilter(dim_x=2, dim_z=1)
    reference.x = np.array([[v0], [0.0]])
    reference.P = np.diag([p0, 0.25])
    reference.H = np.array([[1.0, 0.0]])
    ours = SpeedBiasKalman(p0, 0.25)
    ours.v = v0
    for dt, ax, z, r in steps:
        q_v, q_b = (PARAMS.accel_noise_std_mps2 * dt) ** 2, PARAMS.bias_walk_mps2_per_sqrt_s**2 * dt
        reference.predict(
            u=np.array([[ax]]),
            B=np.array([[dt], [0.0]]),
            F=np.array([[1.0, -dt], [0.0, 1.0]]),
            Q=np.diag([q_v, q_b]),
        )
        ours.predict(dt, ax, q_v, q_b)
        reference.update(np.array([[z]]), R=np.array([[r]]))
        ours.update(z, r)
        got = np.array([[ours.v, ours.b], [ours.p00, ours.p01], [ours.p10, ours.p11]])
        want = np.array([[reference.x[0, 0], reference.x[1, 0]], reference.P[0], reference.P[1]])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
