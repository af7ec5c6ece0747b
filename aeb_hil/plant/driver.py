"""Driver model: holds a set speed with the throttle (PI on the speed error) until AEB acts.

* Throttle (eq. D1): ``u = clip(k_p (v_set − v) + u_I, 0, 1)`` with the integral part
  ``u_I[k+1] = u_I[k] + k_i (v_set − v) dt`` (clamped to ``[0, 1]``, and frozen while the output
  saturates in the direction of the error: conditional-integration anti-windup, Åström & Murray,
  *Feedback Systems*, 2008, sec. 10.4).
* ``throttle_cut`` (from the ECU) forces the throttle to 0 and latches: once AEB acts the driver can
  no longer press the gas (paper, sec. "Acceleration controller": "the driver can no longer press
  the gas when the AEB takes into action").
* The driver does not brake on its own; ``brake_pedal`` is an input a scenario may script, passed
  through (clipped to ``[0, 1]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DriverInputs", "DriverOutputs", "DriverParams", "DriverState", "initial_state", "step"]


@dataclass(frozen=True, slots=True)
class DriverParams:
    """Speed-keeping driver.

    Defaults: ``set_speed_mps`` 60 km/h (the paper's test speed). The gains give, with the default
    vehicle (``T_max / (r m)`` ≈ 3.46 m/s² per unit throttle), a closed loop
    ``s² + 3.46 k_p s + 3.46 k_i`` with natural frequency ≈ 0.59 rad/s and damping ≈ 0.88: a calm
    human-like speed keeper that settles in ~10 s and holds the speed within a few cm/s.
    """

    set_speed_mps: float = 60.0 / 3.6
    kp_per_mps: float = 0.30
    ki_per_m: float = 0.10

    def __post_init__(self) -> None:
        if not math.isfinite(self.set_speed_mps) or self.set_speed_mps < 0.0:
            raise ValueError(f"set_speed_mps must be finite and >= 0, got {self.set_speed_mps!r}")
        for name in ("kp_per_mps", "ki_per_m"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class DriverState:
    """Integral part of the throttle (0..1) and the latched throttle cut."""

    integral_throttle: float
    throttle_cut_latched: bool


@dataclass(frozen=True, slots=True)
class DriverInputs:
    """Measured speed, the ECU's throttle cut request and the scripted brake pedal (0..1)."""

    speed_mps: float
    throttle_cut: bool = False
    brake_pedal: float = 0.0


@dataclass(frozen=True, slots=True)
class DriverOutputs:
    """Pedal positions (0..1) and whether the throttle cut has latched."""

    throttle: float
    brake_pedal: float
    throttle_cut_latched: bool


def initial_state(params: DriverParams, throttle: float = 0.0) -> DriverState:
    """Start with the integral part at ``throttle`` (e.g. the vehicle's equilibrium throttle)."""
    del params
    if not 0.0 <= throttle <= 1.0:
        raise ValueError(f"throttle must be within [0, 1], got {throttle!r}")
    return DriverState(integral_throttle=throttle, throttle_cut_latched=False)


def step(
    state: DriverState, inputs: DriverInputs, params: DriverParams, dt_s: float
) -> tuple[DriverState, DriverOutputs]:
    """One driver step (eq. D1)."""
    brake = inputs.brake_pedal
    brake = 0.0 if brake < 0.0 else (1.0 if brake > 1.0 else brake)
    latched = state.throttle_cut_latched or inputs.throttle_cut
    if latched:
        return (
            DriverState(integral_throttle=0.0, throttle_cut_latched=True),
            DriverOutputs(throttle=0.0, brake_pedal=brake, throttle_cut_latched=True),
        )
    error = params.set_speed_mps - inputs.speed_mps
    integral = state.integral_throttle
    raw = params.kp_per_mps * error + integral
    throttle = 0.0 if raw < 0.0 else (1.0 if raw > 1.0 else raw)
    # Conditional integration: do not wind up while saturated in the error's direction.
    if not ((raw >= 1.0 and error > 0.0) or (raw <= 0.0 and error < 0.0)):
        integral += params.ki_per_m * error * dt_s
        integral = 0.0 if integral < 0.0 else (1.0 if integral > 1.0 else integral)
    return (
        DriverState(integral_throttle=integral, throttle_cut_latched=False),
        DriverOutputs(throttle=throttle, brake_pedal=brake, throttle_cut_latched=False),
    )
