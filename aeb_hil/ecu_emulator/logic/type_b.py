"""Connected system Type B: exponential deceleration profile (paper eq. 6.8-6.10).

Profile (eq. 6.8): ``a(t) = A·e^{αt}`` with ``A = −max(k_min·μ·g, a_current)``; with
``b = |A|``: ``v(t) = v0 − (b/α)(e^{αt} − 1)`` (eq. 6.9) and
``s(t) = v0·t − (b/α²)(e^{αt} − 1) + (b/α)·t`` (eq. 6.10).

Trigger (paper): at every cycle solve ``v(T) = 0, s(T) = d`` for ``α`` and ``T``; start braking
when ``|a(T)| >= a_max·μ·g − a_tuned``.

Closed-form reduction used here: ``v(T) = 0`` gives ``e^{αT} = 1 + x`` with ``x = α·v0/b``;
then ``s(T) = (v0²/b)·h(x)`` with ``h(x) = ((1+x)·ln(1+x) − x)/x²``, which decreases strictly
from 1/2 (x → 0, constant deceleration b) to 0 (x → ∞). So ``s(T) = d`` has exactly one root
``x > 0`` iff ``0 < d < v0²/(2b)``; it is found with ``scipy.optimize.brentq`` (imported on
first use, or by :func:`warm_up`: scipy is 0.3 s of start-up the other systems do not need) on a
bracket that is grown by doubling up to ``x_max``. Then ``α = x·b/v0``, ``T = ln(1+x)/α``,
``|a(T)| = b·(1+x) = b + α·v0``. No exponential is evaluated in the solve (no overflow); the
one ``exp`` in the request is guarded. No solution → ``None``, never an exception.

Design choices (documented):

* ``d`` = distance from the ego front to the conflict (crossing) point − ``stop_margin_m``
  (calibrated, docs/calibration.md: 8 m, so that Type B stops further from the intersection
  than Type A, as in the paper at μ = 0.4; Type A's ``k·BD + margin`` trigger leaves it ~5 m
  before the conflict point there. 8 m ≈ a car length + the target's half width + 2.75 m).
  The conflict point is latched in the global frame at the trigger (updated while the same
  vehicle still yields a conflict), so the stop
  target survives losing the TTC during braking.
* ``a_current`` at the trigger is the measured deceleration (IMU, 0 if unavailable); during
  braking it is the last requested deceleration (the profile's own current value: the measured
  value lags the request by the actuator delay and would make the request collapse).
* Actuator lag in the solve (documented choice): a request issued now is only realised about
  ``actuator_lag_s`` later (plant: ~40 ms hydraulic dead time + ~60-80 ms pressure build-up;
  the same 0.12 s as Type A's actuator model). Every solve (trigger and re-solve) therefore
  starts from the state predicted ``actuator_lag_s`` ahead with the deceleration that is
  already acting (the measured one; the current level if unknown): ``v_p = v − a·L``,
  ``d_p = d − v·L + a·L²/2``. Without it the profile is planned as if the request acted at once,
  the vehicle keeps falling behind it and the required final deceleration creeps up until it
  exceeds μ·g (the request then latched at the ceiling near the end of every μ = 0.85 stop).
* During braking the profile is re-solved every cycle with the current (predicted) speed,
  distance and μ (Cyber Tyre estimate when known, else map μ, else ``mu_default``); the request
  is the profile value one cycle ahead, ``b·e^{α·dt}``. A plan made at the trigger ends at
  ``a_max·μ·g − a_tuned`` (the trigger condition; 68 % of μ·g at μ 0.85, 55 % at 0.4: this,
  not the paper's "80 %", is what its own trigger implies). The plan never ends above
  ``a_max·μ·g`` (the paper's ``a(T) <= a_max·μ·g``): a re-solve that would is re-planned to
  end exactly there (:func:`level_for_final_decel`). While the plan followed so far still stops
  within ``replan_deadband_m`` (0.1 m) of the point it is continued, not re-solved, so the
  fix-to-fix noise of the position cannot make the request wander. When the rest of the stop
  at the current level is shorter than ``stop_tolerance_m`` nothing is re-planned.
* Every change of the request is limited by ``jerk_limit_mps3`` (25 m/s³, 0.25 m/s² per 10 ms
  cycle: the onset from 0 to k_min·μ·g takes 40-100 ms, an escalation to the ceiling ~0.3 s;
  the brake itself builds at ~70 m/s³). Before this the request jumped from the plan to the
  10 m/s² ceiling with 1-3 m to go in every closed-loop stop (issue 17).
* Escalation (maximum braking, reported as stage ``TYPE_B_ESCALATION``) when the comfort plan
  cannot work any more: a constant ``a_max·μ·g`` would overshoot the point by more than
  ``stop_tolerance_m`` (0.5 m, inside the 8 m margin), or the μ in use has fallen more than
  ``mu_drop_tolerance`` below the μ the plan was made with (the paper's map-0.6-on-0.4 case:
  "the maximum possible deceleration is reached as fast as possible" once the friction is
  known). It must persist for ``escalation_debounce_s`` (50 ms; meanwhile the level is held: a
  single implausible friction sample must not latch maximum braking), then latches to
  ``decel_ceiling_mps2`` until standstill, reached within the jerk limit. At the trigger (map
  μ, no estimate yet) an infeasible stop escalates at once.
* The ego position comes from the ECU's dead-reckoned GNSS position
  (:mod:`aeb_hil.ecu_emulator.logic.ego_position`): the 10 Hz fix is propagated with the
  (Doppler-corrected) CAN speed between fixes, so a fix correction is a few centimetres, not a
  1.7 m step.
* If the current level already stops before the point (no positive α), the level is held.
* Braking continues to standstill (→ HOLD, as the radar logic) unless inputs go stale.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from aeb_hil.dbc.enums import AebStage, AebState, AebTrigger
from aeb_hil.units import GRAVITY_MPS2

_TIME_EPS_S = 1e-9
_MAX_EXP_ARG = 50.0


@dataclass(frozen=True, slots=True)
class TypeBParams:
    k_min: float = 0.3  # paper: initial request ~30 % of the maximum possible deceleration
    a_max: float = 0.8  # paper: reaches 80 % of the maximum (driver keeps steerability)
    a_tuned_mps2: float = 1.0  # paper: a_tuned = 1 m/s²
    stop_margin_m: float = 8.0  # calibrated: stops further away than Type A (module docstring)
    mu_default: float = 0.85  # assumption: when neither estimate nor map is known
    gravity_mps2: float = GRAVITY_MPS2
    decel_ceiling_mps2: float = 10.0  # assumption: escalation cap (~1 g, below DBC max 15)
    actuator_lag_s: float = 0.12  # request -> realised decel (plant brake; = Type A's 40 + 80 ms)
    escalation_debounce_s: float = 0.05  # escalation must persist this long (module docstring)
    jerk_limit_mps3: float = 25.0  # bound on the request's rate of change (module docstring)
    stop_tolerance_m: float = 0.5  # overshoot of d a constant cap may leave before escalating
    replan_deadband_m: float = 0.1  # the plan is kept while it stops this close to d
    mu_drop_tolerance: float = 0.05  # a μ this far below the plan's μ escalates (module doc)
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
        for name in (
            "a_tuned_mps2",
            "stop_margin_m",
            "hold_time_s",
            "actuator_lag_s",
            "escalation_debounce_s",
            "stop_tolerance_m",
            "replan_deadband_m",
            "mu_drop_tolerance",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        for name in (
            "mu_default",
            "gravity_mps2",
            "decel_ceiling_mps2",
            "ttc_warning_s",
            "jerk_limit_mps3",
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


def _brentq() -> Callable[..., Any]:
    from scipy.optimize import brentq

    return brentq


def warm_up() -> None:
    """Import the solver now (a realtime ECU must not pay for it in its first braking tick)."""
    _brentq()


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
        x = float(_brentq()(lambda q: _h(q) - y, 0.0, hi, xtol=1e-12, rtol=1e-12, maxiter=200))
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
    max_braking: bool = False  # latched once the plan was given up (escalation, module doc)
    plan_mu: float = math.inf  # μ the plan was made with (at the trigger)
    alpha_per_s: float = 0.0  # α of the profile followed (0 = none: re-solve)
    escalation_s: float = 0.0  # how long the re-solve has asked for the ceiling (debounce)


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


def predict_after_lag(
    speed_mps: float, distance_m: float, acting_decel_mps2: float, lag_s: float
) -> tuple[float, float]:
    """(speed, distance to the stop point) ``lag_s`` ahead at the deceleration already acting.

    Kinematics at constant deceleration, stopping at standstill (no reversing)."""
    a = max(acting_decel_mps2, 0.0)
    if lag_s <= 0.0:
        return speed_mps, distance_m
    t = min(lag_s, speed_mps / a) if a > 0.0 else lag_s
    return speed_mps - a * t, distance_m - (speed_mps * t - 0.5 * a * t * t)


def _q(x: float) -> float:
    """q(x) = h(x)·(1+x): s(T)·a(T)/v0² of a profile, strictly increasing from 1/2 (x → 0)."""
    return _h(x) * (1.0 + x)


def level_for_final_decel(
    speed_mps: float, distance_m: float, final_decel_mps2: float, x_max: float = 1e6
) -> ExpProfile | None:
    """The profile that stops in ``distance_m`` and ENDS at ``final_decel_mps2`` (eq. 6.8-6.10).

    From ``s(T) = (v0²/b)·h(x)`` and ``|a(T)| = b·(1+x)``: ``q(x) = d·a_T/v0²``. A solution
    with x > 0 exists iff ``v0²/(2d) < a_T`` (a constant ``a_T`` would stop short). ``None``
    otherwise or on invalid input."""
    v, d, a_t = speed_mps, distance_m, final_decel_mps2
    if not all(math.isfinite(q) and q > 0.0 for q in (v, d, a_t)):
        return None
    y = d * a_t / (v * v)
    if y <= 0.5:
        return None
    hi = 1.0
    while _q(hi) <= y:
        hi *= 2.0
        if hi > x_max:
            return None
    try:
        x = float(_brentq()(lambda q: _q(q) - y, 0.0, hi, xtol=1e-12, rtol=1e-12, maxiter=200))
    except (ValueError, RuntimeError):
        return None
    if not x > 0.0:
        return None
    b = a_t / (1.0 + x)
    alpha = x * b / v
    return ExpProfile(
        initial_decel_mps2=b,
        alpha_per_s=alpha,
        stop_time_s=math.log1p(x) / alpha,
        final_decel_mps2=a_t,
    )


def type_b_triggered(
    speed_mps: float,
    distance_m: float,
    initial_decel_mps2: float,
    mu: float,
    params: TypeBParams,
    acting_decel_mps2: float = 0.0,
) -> tuple[bool, ExpProfile | None]:
    """Paper trigger: |a(T)| >= a_max·μ·g − a_tuned; also when no profile can stop before d.

    The profile is solved from the state ``actuator_lag_s`` ahead (see module docstring), with
    ``acting_decel_mps2`` the deceleration already acting (0 before any braking)."""
    v, d = predict_after_lag(speed_mps, distance_m, acting_decel_mps2, params.actuator_lag_s)
    if d <= 0.0:
        return True, None
    if v <= 0.0:
        return False, None
    profile = solve_exp_profile(v, d, initial_decel_mps2, params.x_max)
    if profile is None:
        # Either the initial level alone already stops in time (no threat yet), or the point is
        # too close for any exponential profile (emergency).
        return v * v / (2.0 * d) > initial_decel_mps2, None
    threshold = params.a_max * mu * params.gravity_mps2 - params.a_tuned_mps2
    return profile.final_decel_mps2 >= threshold, profile


@dataclass(frozen=True, slots=True)
class TypeBRequest:
    """What the re-solved plan asks for this cycle, before the jerk limit."""

    decel_mps2: float
    profile: ExpProfile | None
    infeasible: bool  # a constant a_max·μ·g no longer stops within d + stop_tolerance_m


def braking_request(
    speed_mps: float,
    distance_m: float,
    current_level_mps2: float,
    mu: float,
    dt_s: float,
    params: TypeBParams,
    acting_decel_mps2: float | None = None,
    plan_alpha_per_s: float = 0.0,
) -> TypeBRequest:
    """Request during braking: the re-solved profile one cycle ahead (see the module doc).

    ``acting_decel_mps2``: the deceleration acting now (measured); ``None`` = assume the
    current level. The solve starts ``actuator_lag_s`` ahead. The plan never ends above
    ``a_max·μ·g``: a profile that would is re-planned to end exactly there; when even a
    constant ``a_max·μ·g`` would overshoot ``d`` by more than ``stop_tolerance_m`` the stop is
    infeasible for the comfort plan and the request is the ceiling (``infeasible``). With
    ``plan_alpha_per_s`` (the α followed so far) the plan is continued, not re-solved, while
    it still stops within ``replan_deadband_m`` of ``d`` and ends at or below the cap."""
    g = params.gravity_mps2
    b = max(params.k_min * mu * g, current_level_mps2)  # eq. 6.8, A = -max(k_min mu g, a_cur)
    cap = params.a_max * mu * g
    ceiling = params.decel_ceiling_mps2
    acting = current_level_mps2 if acting_decel_mps2 is None else acting_decel_mps2
    v, d = predict_after_lag(speed_mps, distance_m, acting, params.actuator_lag_s)
    if v <= 0.0 or v * v / (2.0 * b) <= params.stop_tolerance_m:
        # standstill within the lag, or the rest of the stop at the current level is shorter
        # than the tolerance: nothing a re-plan could still improve, keep the level
        return TypeBRequest(min(b, ceiling), None, False)
    if v * v / (2.0 * cap) > d + params.stop_tolerance_m:
        return TypeBRequest(ceiling, None, True)
    if d <= 0.0:  # inside the tolerance: finish at the cap
        return TypeBRequest(min(cap, ceiling), None, False)
    required = v * v / (2.0 * d)
    if plan_alpha_per_s > 0.0:
        kept = _continued(v, b, plan_alpha_per_s)
        if (
            kept.final_decel_mps2 <= cap
            and abs(profile_stop_distance_m(v, b, plan_alpha_per_s) - d) <= params.replan_deadband_m
        ):
            value = b * math.exp(min(plan_alpha_per_s * dt_s, _MAX_EXP_ARG))
            return TypeBRequest(min(value, cap, ceiling), kept, False)
    profile = solve_exp_profile(v, d, b, params.x_max)
    if profile is None:
        # The current level already stops before the point (hold it), or the point is too close
        # for any exponential (a constant deceleration, at most the cap, finishes the stop).
        value = b if required <= b else min(required, cap)
        return TypeBRequest(min(value, ceiling), None, False)
    if profile.final_decel_mps2 > cap:  # the plan fell behind: end at a_max·μ·g instead
        replanned = level_for_final_decel(v, d, cap, params.x_max)
        if replanned is None:  # a constant cap is just enough (within the tolerance)
            return TypeBRequest(min(cap, ceiling), profile, False)
        profile = replanned
    value = profile.initial_decel_mps2 * math.exp(min(profile.alpha_per_s * dt_s, _MAX_EXP_ARG))
    return TypeBRequest(min(value, cap, ceiling), profile, False)


def _continued(speed_mps: float, level_mps2: float, alpha_per_s: float) -> ExpProfile:
    """The profile a(t) = level·e^{αt} from ``speed_mps`` (eq. 6.8-6.9): v(T) = 0 gives
    e^{αT} = 1 + α·v0/b."""
    x = alpha_per_s * speed_mps / level_mps2
    return ExpProfile(level_mps2, alpha_per_s, math.log1p(x) / alpha_per_s, level_mps2 * (1 + x))


def rate_limited(previous_mps2: float, target_mps2: float, max_step_mps2: float) -> float:
    """``target`` approached from ``previous`` by at most ``max_step`` (the jerk limit x dt)."""
    return min(max(target_mps2, previous_mps2 - max_step_mps2), previous_mps2 + max_step_mps2)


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
    mu = _mu(inputs.mu, params)
    if state.mode == AebState.HOLD:
        elapsed = state.hold_elapsed_s + dt_s
        if elapsed + _TIME_EPS_S >= params.hold_time_s:
            return TypeBState(), _idle(AebState.STANDBY)
        return replace(state, hold_elapsed_s=elapsed), _hold_outputs()
    if state.mode == AebState.BRAKING:
        return _braking_step(state, inputs, params, mu, dt_s)
    return _standby_step(inputs, params, mu, dt_s)


def _braking_step(
    state: TypeBState, inputs: TypeBInputs, params: TypeBParams, mu: float, dt_s: float
) -> tuple[TypeBState, TypeBOutputs]:
    """BRAKING: follow the profile to the latched stop point, or hold at standstill."""
    speed = inputs.ego_speed_mps
    if speed < params.standstill_speed_mps:
        new = replace(state, mode=AebState.HOLD, last_request_mps2=0.0, hold_elapsed_s=0.0)
        return new, _hold_outputs()
    sx, sy = state.stop_x_m, state.stop_y_m
    for c in inputs.conflicts:
        if c.vehicle_id == state.vehicle_id:
            sx, sy = c.crossing_x_m, c.crossing_y_m
    fx, fy = inputs.ego_front_x_m, inputs.ego_front_y_m
    along = latched_point_distance_m(sx, sy, fx, fy, inputs.ego_heading_rad)
    d = along - params.stop_margin_m
    measured = inputs.ego_decel_mps2
    acting = measured if measured is not None and math.isfinite(measured) else None
    planned = braking_request(
        speed, d, state.last_request_mps2, mu, dt_s, params, acting, state.alpha_per_s
    )
    worse_road = mu < state.plan_mu - params.mu_drop_tolerance
    escalating = planned.infeasible or worse_road
    escalation_s = state.escalation_s + dt_s if escalating else 0.0
    max_braking = state.max_braking or (escalation_s + _TIME_EPS_S >= params.escalation_debounce_s)
    if max_braking:
        target = params.decel_ceiling_mps2
    elif escalation_s > 0.0:  # not confirmed yet: hold the current level
        target = state.last_request_mps2
    else:
        target = planned.decel_mps2
    request = rate_limited(state.last_request_mps2, target, params.jerk_limit_mps3 * dt_s)
    new = replace(
        state,
        max_braking=max_braking,
        escalation_s=escalation_s,
        alpha_per_s=_alpha(planned.profile),
        last_request_mps2=request,
        stop_x_m=sx,
        stop_y_m=sy,
        brake_time_s=state.brake_time_s + dt_s,
    )
    return new, _braking_outputs(request, d, planned.profile, max_braking)


def _standby_step(
    inputs: TypeBInputs, params: TypeBParams, mu: float, dt_s: float
) -> tuple[TypeBState, TypeBOutputs]:
    """STANDBY / WARNING: evaluate the trigger for every conflict, nearest triggering one wins."""
    speed = inputs.ego_speed_mps
    measured = inputs.ego_decel_mps2
    a_current = measured if measured is not None and math.isfinite(measured) else 0.0
    b = max(params.k_min * mu * params.gravity_mps2, a_current)  # eq. 6.8
    best: tuple[TypeBConflict, float, ExpProfile | None] | None = None
    warning = False
    for c in inputs.conflicts:
        warning = warning or c.ttc_s < params.ttc_warning_s
        d = c.distance_m - params.stop_margin_m
        fired, profile = type_b_triggered(speed, d, b, mu, params, a_current)
        if fired and (best is None or d < best[1]):
            best = (c, d, profile)
    if best is None or speed < params.standstill_speed_mps:
        mode = AebState.WARNING if warning else AebState.STANDBY
        return TypeBState(mode=mode), _idle(mode, warning)
    conflict, d, _ = best
    # First request: the same rule as during braking, from A = -max(k_min mu g, a_measured),
    # reached from the deceleration already acting within the jerk limit. An emergency at the
    # trigger (map μ, no estimate yet) latches maximum braking at once.
    planned = braking_request(speed, d, a_current, mu, dt_s, params, a_current)
    target = params.decel_ceiling_mps2 if planned.infeasible else planned.decel_mps2
    request = rate_limited(max(a_current, 0.0), target, params.jerk_limit_mps3 * dt_s)
    new = TypeBState(
        mode=AebState.BRAKING,
        last_request_mps2=request,
        stop_x_m=conflict.crossing_x_m,
        stop_y_m=conflict.crossing_y_m,
        vehicle_id=conflict.vehicle_id,
        max_braking=planned.infeasible,
        plan_mu=mu,
        alpha_per_s=_alpha(planned.profile),
    )
    return new, _braking_outputs(request, d, planned.profile, planned.infeasible)


def _alpha(profile: ExpProfile | None) -> float:
    return profile.alpha_per_s if profile is not None else 0.0


def _braking_outputs(
    request_mps2: float, distance_m: float, profile: ExpProfile | None, escalated: bool
) -> TypeBOutputs:
    return TypeBOutputs(
        request_mps2,
        AebState.BRAKING,
        AebStage.TYPE_B_ESCALATION if escalated else AebStage.TYPE_B_PROFILE,
        AebTrigger.TYPE_B,
        True,
        True,
        distance_m,
        profile,
    )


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
