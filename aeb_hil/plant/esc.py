"""The ESC's external deceleration request (pure): what a production AEB ECU usually commands.

Instead of a brake pedal, the DUT may send ``AEB_BrakeRequest.ActuationMode = Decel`` with
``BrakeRequestActive = 1`` and ``DecelRequest``: the brake ECU (ESC) then closes the loop itself
and turns the request into a hydraulic demand for its pump, here a fraction of the brake
system's maximum pressure that goes through the same hydraulics as a pedal (dead time, lag,
rate limit, ABS: :mod:`aeb_hil.plant.brakes`).

Controller (two degrees of freedom, as ESC deceleration controllers are built):

- the request is capped to ``[0, max_decel_mps2]`` (a controlled-deceleration interface does
  not give the DUT more authority than full AEB braking);
- feed-forward ``u_ff = a_req / decel_per_unit_demand`` from the vehicle's brake gain (the
  deceleration one unit of demand gives on a high-friction road);
- an integral on ``a_ref - a_measured``, where ``a_ref`` is the request through the expected
  brake response (first-order lag ``reference_time_constant_s``: dead time plus lag), so the
  integrator does not wind up while the pressure builds; clamped to ``+-integral_limit`` and
  not integrated while the demand saturates in the direction of the error;
- the measured deceleration is the ESC's own vehicle reference (the plant's true longitudinal
  acceleration).

An inactive or stale request resets the controller: the demand is zero at once (the pressure
then decays through the hydraulics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class EscParams:
    max_decel_mps2: float = 10.0  # cap of the external request (full AEB braking)
    decel_per_unit_demand_mps2: float = 16.6  # 60 N·m/bar x 120 bar / (0.31 m x 1,400 kg)
    ki_per_mps2_s: float = 0.5  # integral gain: demand per (m/s^2 s); 8 m/s^2 step: t90 0.19 s
    integral_limit: float = 0.3  # |integral| <= this (a 30 % error in the brake gain)
    reference_time_constant_s: float = 0.12  # expected brake response: 40 ms dead + 80 ms lag

    def __post_init__(self) -> None:
        for name in (
            "max_decel_mps2",
            "decel_per_unit_demand_mps2",
            "reference_time_constant_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("ki_per_mps2_s", "integral_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class EscState:
    integral: float = 0.0
    reference_mps2: float = 0.0


IDLE = EscState()


def step(
    state: EscState,
    request_mps2: float | None,
    measured_decel_mps2: float,
    params: EscParams,
    dt_s: float,
) -> tuple[EscState, float]:
    """One controller step; returns the new state and the hydraulic demand in [0, 1].

    ``request_mps2`` None (no fresh active request) or <= 0 releases at once.
    """
    if request_mps2 is None or not math.isfinite(request_mps2) or request_mps2 <= 0.0:
        return IDLE, 0.0
    target = min(request_mps2, params.max_decel_mps2)
    ff = target / params.decel_per_unit_demand_mps2
    alpha = 1.0 - math.exp(-dt_s / params.reference_time_constant_s)
    reference = state.reference_mps2 + (target - state.reference_mps2) * alpha
    error = reference - measured_decel_mps2
    limit = params.integral_limit
    integral = min(max(state.integral + params.ki_per_mps2_s * error * dt_s, -limit), limit)
    unsat = ff + integral
    if (unsat > 1.0 and error > 0.0) or (unsat < 0.0 and error < 0.0):
        integral = state.integral  # conditional integration: no wind-up into saturation
    demand = min(max(ff + integral, 0.0), 1.0)
    return EscState(integral, reference), demand
