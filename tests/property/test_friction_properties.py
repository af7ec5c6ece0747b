"""Invariants of the friction estimator over arbitrary (even physically absurd) bus data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.ecu_emulator.friction import (
    FrictionEstimate,
    FrictionEstimator,
    FrictionEstimatorParams,
    FrictionMeasurement,
    burckhardt_mu,
)

PARAMS = FrictionEstimatorParams()

speeds = st.floats(0.0, 70.0)
quad_speed = st.tuples(speeds, speeds, speeds, speeds)
fx = st.floats(-12000.0, 12000.0)
fz = st.floats(0.0, 12000.0)
step = st.fixed_dictionaries(
    {
        # 0 (repeated frame) and > max_gap_s (lost frames) included on purpose
        "dt_s": st.one_of(st.just(0.0), st.floats(1e-4, 0.05), st.floats(0.4, 1.0)),
        "wheels": quad_speed,
        "ax": st.floats(-20.0, 20.0),
        "pf": st.floats(-5.0, 250.0),
        "pr": st.floats(-5.0, 250.0),
        "fx": st.one_of(st.none(), st.tuples(fx, fx, fx, fx)),
        "fz": st.one_of(st.none(), st.tuples(fz, fz, fz, fz)),
    }
)


def check_invariants(e: FrictionEstimate) -> None:
    values = (e.vehicle_speed_mps, e.accel_bias_mps2, e.confidence, *e.slip)
    assert all(math.isfinite(v) for v in values)
    assert e.vehicle_speed_mps >= 0.0
    assert 0.0 <= e.confidence <= 1.0
    assert all(-1.0 <= s <= 1.0 for s in e.slip)
    if e.known:
        assert e.mu is not None and math.isfinite(e.mu)
        assert 0.0 < e.mu <= PARAMS.mu_max
        assert e.mu_lower_bound is not None and 0.0 <= e.mu_lower_bound <= e.mu
        assert e.reference_curve in {c.name for c in PARAMS.reference_curves}
    else:
        assert e.mu is None and e.confidence == 0.0


@settings(max_examples=150, deadline=None)
@given(st.lists(step, min_size=1, max_size=120))
def test_estimate_always_finite_and_bounded(steps: list[dict]) -> None:
    est = FrictionEstimator()
    t = 0.0
    for s in steps:
        t += s["dt_s"]
        m = FrictionMeasurement(t, s["wheels"], s["ax"], s["pf"], s["pr"], s["fx"], s["fz"])
        check_invariants(est.update(m))


@settings(max_examples=40, deadline=None)
@given(
    speed=st.floats(3.0, 60.0),
    bias=st.floats(-1.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    tyre=st.booleans(),
)
def test_constant_speed_cruise_never_reports_friction(
    speed: float, bias: float, seed: int, tyre: bool
) -> None:
    """No braking, no slip: μ is not observable, whatever the speed, IMU bias or noise."""
    rng = np.random.default_rng(seed)
    est = FrictionEstimator()
    for k in range(150):
        w = speed + rng.normal(0.0, 0.02, 4)
        m = FrictionMeasurement(
            time_s=0.01 * k,
            wheel_speed_mps=(float(w[0]), float(w[1]), float(w[2]), float(w[3])),
            ax_mps2=bias + float(rng.normal(0.0, 0.05)),
            pressure_front_bar=float(rng.normal(0.0, 0.3)),
            pressure_rear_bar=float(rng.normal(0.0, 0.3)),
            tyre_fx_n=tuple(float(x) for x in rng.normal(-40.0, 60.0, 4)) if tyre else None,  # type: ignore[arg-type]
            tyre_fz_n=tuple(float(x) for x in rng.normal(3700.0, 40.0, 4)) if tyre else None,  # type: ignore[arg-type]
        )
        e = est.update(m)
        check_invariants(e)
        assert not e.known
    assert e.vehicle_speed_mps == pytest.approx(speed, abs=0.1)


@settings(max_examples=40, deadline=None)
@given(
    mu=st.floats(0.1, 1.2),
    slip=st.floats(0.03, 0.6),
    speed=st.floats(8.0, 40.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_steady_slip_on_any_mu_gives_a_bounded_estimate(
    mu: float, slip: float, speed: float, seed: int
) -> None:
    """Steady braking at one slip point (synthetic, Cyber Tyre on): μ̂ honours the lower bound,
    which is itself consistent with the measured utilisation."""
    rng = np.random.default_rng(seed)
    est = FrictionEstimator()
    util = burckhardt_mu(slip, mu)
    e = None
    for k in range(80):
        braking = k >= 20
        lam = slip if braking else 0.0
        w = speed * (1.0 - lam) + rng.normal(0.0, 0.02, 4)
        fzs = 3700.0 + rng.normal(0.0, 40.0, 4)
        fxs = -(util if braking else 0.0) * fzs + rng.normal(0.0, 60.0, 4)
        e = est.update(
            FrictionMeasurement(
                time_s=0.01 * k,
                wheel_speed_mps=(float(w[0]), float(w[1]), float(w[2]), float(w[3])),
                ax_mps2=0.2,
                pressure_front_bar=60.0 if braking else 0.0,
                pressure_rear_bar=30.0 if braking else 0.0,
                tyre_fx_n=(float(fxs[0]), float(fxs[1]), float(fxs[2]), float(fxs[3])),
                tyre_fz_n=(float(fzs[0]), float(fzs[1]), float(fzs[2]), float(fzs[3])),
            )
        )
        check_invariants(e)
        if not braking:
            assert not e.known
    assert e is not None
    if util >= 0.1:  # enough slip and force for the gates: it must report
        assert e.known
    if e.known:
        assert e.mu is not None and e.mu_lower_bound is not None
        assert e.mu_lower_bound <= util + 0.05  # a bound on what the road delivered, noise aside
        assert e.mu >= util - 0.05
