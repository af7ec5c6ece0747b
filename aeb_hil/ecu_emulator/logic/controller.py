"""Acceleration controller: discrete PI with integral anti-windup (paper eq. 5.30-5.321).

``u(k) = sat(p·Δa + sat(i·Ts·z/(z−1)·Δa, A, B), A, B)``, ``sat(x, A, B) = min(max(x, A), B)``,
backward-Euler integrator ``I(k) = I(k−1) + i·Ts·Δa(k)``. ``Δa`` = desired − measured
deceleration (positive = braking), output ``u`` = brake pedal in [0, 1].

Deviations from the paper (documented):

* ``Ts`` = 10 ms, the ECU tick (the paper's 1 ms was the CarMaker rate).
* Gains in pedal per m/s² for this plant (the paper's 0.001 are for its units): tuned on a model
  pedal → deceleration with 40 ms dead time, 80 ms first-order lag, 12 m/s² per unit pedal
  (see ``tests/unit/test_controller.py``); to be re-tuned on the real plant.
* Feed-forward ``u_ff = a_desired / decel_per_unit_pedal`` (optional, on by default): the PI
  only corrects the gain error, which makes the step fast without a large P gain.
* Reference model (two-degree-of-freedom PI): the feedback error is taken against the desired
  deceleration passed through the expected brake response (dead time
  ``reference_dead_time_s`` + first-order lag ``reference_time_constant_s``), not against the
  raw step: ``Δa = a_ref − a_measured``. Without it the integral winds up during the ~120 ms
  the brakes need to respond to any step, and the feed-forward + PI overshoots by 10-20 % on
  the model plant. Setting both reference parameters to 0 gives the paper's
  ``Δa = a_desired − a_measured`` exactly.
* Anti-windup: the integral state is clamped to [integral_min, integral_max] (the inner
  ``sat`` of eq. 5.30, stored in the memory block) and, in addition, not integrated while the
  output is saturated in the direction of the error (conditional integration).
* Without a measured deceleration (IMU stale) the controller falls back to the feed-forward
  alone with the integral held.

The controller is active only while the AEB requests braking; the caller resets it otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ControllerParams:
    p_gain: float = 0.08  # pedal per m/s² (tuned on the model plant, see module doc)
    i_gain: float = 1.0  # pedal per m/s² per s
    ts_s: float = 0.01  # ECU tick (paper: 1 ms CarMaker rate)
    integral_min: float = -0.5  # inner sat of eq. 5.30 (negative: corrects an optimistic ff)
    integral_max: float = 0.5
    output_min: float = 0.0  # pedal range
    output_max: float = 1.0
    feedforward: bool = True  # deviation from the paper: pedal_ff = a_desired / gain
    decel_per_unit_pedal_mps2: float = 12.0  # plant brake gain (model plant: ~12 m/s²)
    reference_dead_time_s: float = 0.04  # expected brake dead time (plant: ~40 ms)
    reference_time_constant_s: float = 0.08  # expected brake lag (plant: 60-100 ms)

    def __post_init__(self) -> None:
        for name in ("p_gain", "i_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        for name in ("ts_s", "decel_per_unit_pedal_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        for name in ("reference_dead_time_s", "reference_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be in [0, 1] s")
        if not self.integral_min <= self.integral_max:
            raise ValueError("integral_min must be <= integral_max")
        if not 0.0 <= self.output_min < self.output_max <= 1.0:
            raise ValueError("output_min/output_max must satisfy 0 <= min < max <= 1")


@dataclass(frozen=True, slots=True)
class PiState:
    integral: float = 0.0  # integrator output I(k-1), already saturated
    reference_mps2: float = 0.0  # reference-model output a_ref(k-1)
    delay_line: tuple[float, ...] = ()  # last desired values, newest last (reference dead time)


def _reference(
    state: PiState, desired_mps2: float, params: ControllerParams
) -> tuple[float, tuple[float, ...]]:
    """Desired deceleration through the expected brake response (dead time + first-order lag)."""
    n_delay = round(params.reference_dead_time_s / params.ts_s)
    line = (*state.delay_line, desired_mps2)
    if len(line) > n_delay + 1:
        line = line[-(n_delay + 1) :]
    delayed = line[0] if len(line) == n_delay + 1 else 0.0
    tau = params.reference_time_constant_s
    if tau <= 0.0:
        return delayed, line
    decay = math.exp(-params.ts_s / tau)
    return delayed + (state.reference_mps2 - delayed) * decay, line


def _sat(x: float, lo: float, hi: float) -> float:
    """eq. 5.321, sat(x, A, B) = min(max(x, A), B)."""
    return min(max(x, lo), hi)


def pi_step(
    state: PiState,
    desired_decel_mps2: float,
    measured_decel_mps2: float | None,
    params: ControllerParams,
) -> tuple[PiState, float]:
    """One controller cycle; returns the new state and the brake pedal command in [0, 1]."""
    lo, hi = params.output_min, params.output_max
    if not math.isfinite(desired_decel_mps2) or desired_decel_mps2 <= 0.0:
        return PiState(), lo
    ff = desired_decel_mps2 / params.decel_per_unit_pedal_mps2 if params.feedforward else 0.0
    reference, line = _reference(state, desired_decel_mps2, params)
    if measured_decel_mps2 is None or not math.isfinite(measured_decel_mps2):
        return PiState(state.integral, reference, line), _sat(ff, lo, hi)
    error = reference - measured_decel_mps2  # Δa_x (against the reference model, see doc)
    # eq. 5.30, backward Euler i·Ts·z/(z-1), inner saturation (clamped integral state)
    candidate = _sat(
        state.integral + params.i_gain * params.ts_s * error,
        params.integral_min,
        params.integral_max,
    )
    unsat = params.p_gain * error + candidate + ff
    if (unsat > hi and error > 0.0) or (unsat < lo and error < 0.0):
        candidate = state.integral  # conditional integration: do not wind up into saturation
    pedal = _sat(params.p_gain * error + candidate + ff, lo, hi)  # eq. 5.30, outer saturation
    return PiState(candidate, reference, line), pedal
