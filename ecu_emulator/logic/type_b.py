"""Connected system Type B: exponential deceleration profile (paper eq. 6.8-6.10).

Profile (eq. 6.8): ``a(t) = A·e^{αt}`` with ``A = −max(k_min·μ·g, a_current)``; with
``b = |A|``: ``v(t) = v0 − (b/α)(e^{αt} − 1)`` (eq. 6.9) and
``s(t) = v0·t − (b/α²)(e^{αt} − 1) + (b/α)·t`` (eq. 6.10).

Trigger (paper): at every cycle solve ``v(T) = 0, s(T) = d`` for ``α`` and ``T``; start braking
when ``|a(T)| >= a_max·μ·g − a_tuned``.

Closed-form reduction used here: ``v(T) = 0`` gives ``e^{αT} = 1 + x`` with ``x = α·v0/b``;
then ``s(T) = (v0²/b)·h(x)`` with ``h(x) = ((1+x)·ln(1+x) − x)/x²``, which decreases strictly
from 1/2 (x → 0, constant deceleration b) to 0 (x → ∞). So ``s(T) = d`` has exactly one root
``x > 0`` iff ``0 < d < v0²/(2b)``; it is found with ``scipy.optimize.brentq`` on a bracket that
is grown by doubling up to ``x_max``. Then ``α = x·b/v0``, ``T = ln(1+x)/α``,
``|a(T)| = b·(1+x) = b + α·v0``. No exponential is evaluated in the solve (no overflow); the
one ``exp`` in the request is guarded. No solution → ``None``, never an exception.

Design choices (documented):

* ``d`` = distance from the ego front to the conflict (crossing) point − ``stop_margin_m``
  (3 m ≈ half a target width 0.9 m + 2 m buffer). The conflict point is latched in the global
  frame at the trigger (updated while the same vehicle still yields a conflict), so the stop
  target survives losing the TTC during braking.
* ``a_current`` at the trigger is the measured deceleration (IMU, 0 if unavailable); during
  braking it is the last requested deceleration (the profile's own current value: the measured
  value lags the request by the actuator delay and would make the request collapse).
* During braking the profile is re-solved every cycle with the current speed, distance and μ
  (Cyber Tyre estimate when known, else map μ, else ``mu_default``); the request is the profile
  value one cycle ahead, ``b·e^{α·dt}``. It is capped at ``a_max·μ·g``; the cap is raised to
  ``decel_ceiling_mps2`` when stopping before the point needs more (the profile's final value,
  or ``v²/2d``, exceeds ``a_max·μ·g``, or no profile exists). When the re-solved profile would
  end above the friction limit ``μ·g`` (it cannot be realised), the request jumps to
  ``decel_ceiling_mps2`` at once ("the maximum possible deceleration is reached as fast as
  possible", paper, map-μ case). This is where a wrong (too high) map μ is corrected: with the
  Cyber Tyre estimate the jump comes earlier. Once the request has reached the ceiling it stays
  there until standstill (latched; without the latch the request chattered between the ceiling
  and the cap on the next re-solve, which starts from the ceiling level).
* If the current level already stops before the point (no positive α), the level is held.
* Braking continues to standstill (→ HOLD, as the radar logic) unless inputs go stale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from scipy.optimize import brentq

from ecu_emulator.logic.enums import AebStage, AebState, AebTrigger

GRAVITY_MPS2 = 9.81
_TIME_EPS_S = 1e-9
_MAX_EXP_ARG = 50.0


@dataclass(frozen=True, slots=True)
class TypeBParams:
    k_min: float = 0.3  # paper: initial request ~30 % of the maximum possible deceleration
    a_max: float = 0.8  # paper: reaches 80 % of the maximum (driver keeps steerability)
    a_tuned_mps2: float = 1.0  # paper: a_tuned = 1 m/s²
    stop_margin_m: float = 3.0  # assumption: half target width + 2 m
    mu_default: float = 0.85  # assumption: when neither estimate nor map is known
    gravity_mps2: float = GRAVITY_MPS2
    decel_ceiling_mps2: float = 10.0  # assumption: escalation cap (~1 g, below DBC max 15)
    ttc_warning_s: float = 2.5  # same warning threshold as the radar logic (assumption)
    x_max: float = 1e6  # bracket bound on x = α·v0/b (final decel = b·(1+x))
    standstill_speed_mps: float = 0.2  # same as the radar logic
    hold_time_s: float = 2.0  # same as the radar logic

    def __post_init__(self) -> None:
        for name in ("k_min", "a_max"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must be in (0, 1]")
        if self.k_min > self.a_max:
            raise ValueError("k_min must be <= a_max")
        for name in ("a_tuned_mps2", "stop_margin_m", "hold_time_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        for name in (
            "mu_default",
            "gravity_mps2",
            "decel_ceiling_mps2",
            "ttc_warning_s",
            "x_max",
            "standstill_speed_mps",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        if self.decel_ceiling_mps2 > 15.0:
            raise ValueError("decel_ceiling_mps2 must be <= 15 m/s² (DBC range)")


@dataclass(frozen=True, slots=True)
class ExpProfile:
    """Solution of v(T) = 0, s(T) = d for the exponential profile."""

    initial_decel_mps2: float  # b = |A|
    alpha_per_s: float
    stop_time_s: float  # T
    final_decel_mps2: float  # |a(T)| = b·e^{αT}


def _h(x: float) -> float:
    """h(x) = ((1+x)·ln(1+x) − x)/x², with its series near 0 (h(0) = 1/2)."""
    if x < 1e-3:
        return 0.5 - x / 6.0 + x * x / 12.0 - x * x * x / 20.0
    return ((1.0 + x) * math.log1p(x) - x) / (x * x)


def profile_stop_distance_m(
    speed_mps: float, initial_decel_mps2: float, alpha_per_s: float
) -> float:
    """s(T) of eq. 6.10 at the stop time (α > 0), via the closed form (v0²/b)·h(α·v0/b)."""
    x = alpha_per_s * speed_mps / initial_decel_mps2
    return speed_mps * speed_mps / initial_decel_mps2 * _h(x)


def solve_exp_profile(
    speed_mps: float, distance_m: float, initial_decel_mps2: float, x_max: float = 1e6
) -> ExpProfile | None:
    """Solve v(T) = 0, s(T) = d for α, T (eq. 6.8-6.10) with brentq.

    ``None`` when there is no solution with α > 0: non-positive/non-finite inputs, ``d`` at or
    beyond the constant-deceleration stop distance ``v²/(2b)`` (no exponential needed), or ``d``
    so short that ``x`` would exceed ``x_max``.
    """
    v, d, b = speed_mps, distance_m, initial_decel_mps2
    if not all(math.isfinite(q) and q > 0.0 for q in (v, d, b)):
        return None
    y = d * b / (v * v)  # target value of h(x)
    if y >= 0.5:
        return None
    hi = 1.0
    while _h(hi) >= y:
        hi *= 2.0
        if hi > x_max:
            return None
    try:
        x = float(brentq(lambda q: _h(q) - y, 0.0, hi, xtol=1e-12, rtol=1e-12, maxiter=200))
    except (ValueError, RuntimeError):
        return None
    if not x > 0.0:
        return None
    alpha = x * b / v
    return ExpProfile(
        initial_decel_mps2=b,
        alpha_per_s=alpha,
        stop_time_s=math.log1p(x) / alpha,
        final_decel_mps2=b * (1.0 + x),
    )


@dataclass(frozen=True, slots=True)
class TypeBConflict:
    """A V2X conflict (activation criteria and eq. 5.11 met), global frame."""

    vehicle_id: int
    crossing_x_m: float
    crossing_y_m: float
    distance_m: float  # ego front → crossing point along the ego path
    ttc_s: float


@dataclass(frozen=True, slots=True)
class TypeBInputs:
    available: bool  # ego speed, ego GNSS and V2X fresh and valid
    ego_speed_mps: float
    ego_front_x_m: float
    ego_front_y_m: float
    ego_heading_rad: float
    ego_decel_mps2: float | None  # measured deceleration (positive = braking), None = unknown
    mu: float | None  # friction for this cycle (estimate, else map); None → mu_default
    conflicts: tuple[TypeBConflict, ...]


@dataclass(frozen=True, slots=True)
class TypeBState:
    mode: AebState = AebState.STANDBY
    last_request_mps2: float = 0.0
    stop_x_m: float = 0.0  # latched conflict point (global)
    stop_y_m: float = 0.0
    vehicle_id: int = -1
    brake_time_s: float = 0.0
    hold_elapsed_s: float = 0.0
    max_braking: bool = False  # latched once the request reached the ceiling


@dataclass(frozen=True, slots=True)
class TypeBOutputs:
    decel_request_mps2: float
    mode: AebState  # FAULT when the inputs were unavailable
    stage: AebStage
    trigger: AebTrigger
    warning: bool
    throttle_cut: bool
    distance_m: float | None  # d used this cycle (after the margin)
    profile: ExpProfile | None


def _idle(mode: AebState, warning: bool = False) -> TypeBOutputs:
    return TypeBOutputs(0.0, mode, AebStage.NONE, AebTrigger.NONE, warning, False, None, None)


def _mu(inputs_mu: float | None, params: TypeBParams) -> float:
    if inputs_mu is None or not math.isfinite(inputs_mu) or inputs_mu <= 0.0:
        return params.mu_default
    return inputs_mu


def type_b_triggered(
    speed_mps: float, distance_m: float, initial_decel_mps2: float, mu: float, params: TypeBParams
) -> tuple[bool, ExpProfile | None]:
    """Paper trigger: |a(T)| >= a_max·μ·g − a_tuned; also when no profile can stop before d."""
    if distance_m <= 0.0:
        return True, None
    profile = solve_exp_profile(speed_mps, distance_m, initial_decel_mps2, params.x_max)
    if profile is None:
        # Either the initial level alone already stops in time (no threat yet), or the point is
        # too close for any exponential profile (emergency).
        return speed_mps * speed_mps / (2.0 * distance_m) > initial_decel_mps2, None
    threshold = params.a_max * mu * params.gravity_mps2 - params.a_tuned_mps2
    return profile.final_decel_mps2 >= threshold, profile


def braking_request_mps2(
    speed_mps: float,
    distance_m: float,
    current_level_mps2: float,
    mu: float,
    dt_s: float,
    params: TypeBParams,
) -> tuple[float, ExpProfile | None]:
    """Request during braking: re-solved profile one cycle ahead, capped (see module doc)."""
    g = params.gravity_mps2
    b = max(params.k_min * mu * g, current_level_mps2)  # eq. 6.8, A = -max(k_min mu g, a_cur)
    cap = params.a_max * mu * g
    ceiling = params.decel_ceiling_mps2
    if distance_m <= 0.0:
        return ceiling, None
    required = speed_mps * speed_mps / (2.0 * distance_m)
    profile = solve_exp_profile(speed_mps, distance_m, b, params.x_max)
    if profile is None:
        if required <= b:  # current level already stops before the point: hold it
            value, limit = b, (cap if required <= cap else ceiling)
        else:  # too close for any profile: brake as hard as allowed
            value, limit = ceiling, ceiling
    elif profile.final_decel_mps2 > mu * g:
        # The remaining profile needs more than the friction allows: maximum braking at once.
        value, limit = ceiling, ceiling
    else:
        value = b * math.exp(min(profile.alpha_per_s * dt_s, _MAX_EXP_ARG))  # eq. 6.8
        limit = cap if profile.final_decel_mps2 <= cap and required <= cap else ceiling
    return min(value, limit, ceiling), profile


def step_type_b(
    state: TypeBState, inputs: TypeBInputs, params: TypeBParams, dt_s: float
) -> tuple[TypeBState, TypeBOutputs]:
    """One cycle of the Type B connected function."""
    finite = all(
        math.isfinite(q)
        for q in (
            inputs.ego_speed_mps,
            inputs.ego_front_x_m,
            inputs.ego_front_y_m,
            inputs.ego_heading_rad,
        )
    )
    if not inputs.available or not finite:
        return TypeBState(), _idle(AebState.FAULT)
    speed = inputs.ego_speed_mps
    mu = _mu(inputs.mu, params)

    if state.mode == AebState.HOLD:
        elapsed = state.hold_elapsed_s + dt_s
        if elapsed + _TIME_EPS_S >= params.hold_time_s:
            return TypeBState(), _idle(AebState.STANDBY)
        new = replace(state, hold_elapsed_s=elapsed)
        return new, _hold_outputs()

    if state.mode == AebState.BRAKING:
        if speed < params.standstill_speed_mps:
            new = replace(state, mode=AebState.HOLD, last_request_mps2=0.0, hold_elapsed_s=0.0)
            return new, _hold_outputs()
        sx, sy = state.stop_x_m, state.stop_y_m
        for c in inputs.conflicts:
            if c.vehicle_id == state.vehicle_id:
                sx, sy = c.crossing_x_m, c.crossing_y_m
        along = latched_point_distance_m(
            sx, sy, inputs.ego_front_x_m, inputs.ego_front_y_m, inputs.ego_heading_rad
        )
        d = along - params.stop_margin_m
        request, profile = braking_request_mps2(speed, d, state.last_request_mps2, mu, dt_s, params)
        max_braking = state.max_braking or request >= params.decel_ceiling_mps2
        if max_braking:
            request = params.decel_ceiling_mps2
        new = replace(
            state,
            max_braking=max_braking,
            last_request_mps2=request,
            stop_x_m=sx,
            stop_y_m=sy,
            brake_time_s=state.brake_time_s + dt_s,
        )
        out = TypeBOutputs(
            request,
            AebState.BRAKING,
            AebStage.TYPE_B_PROFILE,
            AebTrigger.TYPE_B,
            True,
            True,
            d,
            profile,
        )
        return new, out

    # STANDBY / WARNING: evaluate the trigger for every conflict, nearest triggering one wins.
    measured = inputs.ego_decel_mps2
    a_current = measured if measured is not None and math.isfinite(measured) else 0.0
    b = max(params.k_min * mu * params.gravity_mps2, a_current)  # eq. 6.8
    best: tuple[TypeBConflict, float, ExpProfile | None] | None = None
    warning = False
    for c in inputs.conflicts:
        warning = warning or c.ttc_s < params.ttc_warning_s
        d = c.distance_m - params.stop_margin_m
        fired, profile = type_b_triggered(speed, d, b, mu, params)
        if fired and (best is None or d < best[1]):
            best = (c, d, profile)
    if best is None or speed < params.standstill_speed_mps:
        mode = AebState.WARNING if warning else AebState.STANDBY
        return TypeBState(mode=mode), _idle(mode, warning)
    conflict, d, _ = best
    # First request: the same rule as during braking, from A = -max(k_min mu g, a_measured).
    request, profile = braking_request_mps2(speed, d, a_current, mu, dt_s, params)
    new = TypeBState(
        mode=AebState.BRAKING,
        last_request_mps2=request,
        stop_x_m=conflict.crossing_x_m,
        stop_y_m=conflict.crossing_y_m,
        vehicle_id=conflict.vehicle_id,
        max_braking=request >= params.decel_ceiling_mps2,
    )
    out = TypeBOutputs(
        request,
        AebState.BRAKING,
        AebStage.TYPE_B_PROFILE,
        AebTrigger.TYPE_B,
        True,
        True,
        d,
        profile,
    )
    return new, out


def _hold_outputs() -> TypeBOutputs:
    return TypeBOutputs(
        0.0, AebState.HOLD, AebStage.NONE, AebTrigger.TYPE_B, False, True, None, None
    )


def latched_point_distance_m(
    point_x_m: float, point_y_m: float, front_x_m: float, front_y_m: float, heading_rad: float
) -> float:
    """Distance from the ego front to a global point, projected on the ego heading."""
    return (point_x_m - front_x_m) * math.cos(heading_rad) + (point_y_m - front_y_m) * math.sin(
        heading_rad
    )
