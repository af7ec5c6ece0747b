"""Connected system Type A: commercial logic + V2X TTC + braking-distance trigger.

Paper, "Connected System Model: Type A": the braking logic and its parameters are unchanged
(the commercial ECU is not modified); the TTC is also computed from the 5G (V2V) states, and a
second trigger compares the braking distance with the distance to the collision point. The
braking distance follows the staged scheme (figure "Scheme of Commercial AEB Logic"), each
stage's deceleration capped by ``μ_map·g`` from the active friction map (figure "Modification
of Braking Scheme"), and is computed by numerical integration.

Our integration (documented additions):

* the brake actuator is modelled as a dead time ``T_d`` followed by a first-order lag ``τ`` on
  the deceleration (``T_d`` = 40 ms, ``τ`` = 80 ms: the plant's brake hydraulics have ~40 ms
  dead time and a 60-100 ms time constant; we take the middle), starting from zero
  deceleration;
* it includes the 300 ms Level A phase of stage B and follows the same stage selection as the
  radar state machine (``RadarAebParams.stage_from_start_speed``);
* fixed step ``integration_step_s`` = 5 ms, the lag discretised exactly (zero-order hold on the
  delayed command), trapezoidal speed/position update, the stop instant interpolated inside the
  last step.

Trigger: ``k·braking_distance + margin >= distance from the ego front to the collision point``
(calibrated, tools/calibrate.py and docs/calibration.md): a safety factor ``k`` = 1.1 on the
braking distance (covers the error of the friction value and of the actuator model, growing
with the distance) plus a fixed ``margin`` = 0.5 m (the RTK position error bound).
Fitted to the paper's two Type A brake starts at 60/60 km/h in the obstructed field, 34 m at
μ = 0.85 and 44 m at μ = 0.4: the calibrated stepped scheme gives braking distances of 32.4 m
and 39.9 m (ratio 1.23; paper 1.29), ``k·BD + margin`` = 36.2 m and 44.4 m, and in the closed
loop braking starts ~1 m later (the ego position comes from the 10 Hz GNSS fix, the V2X state
is 10 ms old). A plain additive margin cannot fit both (the paper's brake starts differ by
10 m, the braking distances by 7.5 m).
Only a V2X conflict (eq. 5.11 satisfied, activation criteria
met) has a collision point, so a vehicle that passes more than δ before/after the ego never
triggers. Either trigger (V2X TTC < 1.5 s or braking distance) starts the staged braking.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from aeb_hil.dbc.enums import AebTrigger
from aeb_hil.ecu_emulator.logic.radar_aeb import (
    RadarAebParams,
    StagedInputs,
    radar_trigger,
    staged_level,
)
from aeb_hil.units import GRAVITY_MPS2


@dataclass(frozen=True, slots=True)
class TypeAParams:
    """Type A parameters (the staged levels themselves come from :class:`RadarAebParams`)."""

    margin_m: float = 0.5  # calibrated with safety_factor (module docstring): RTK error bound
    safety_factor: float = 1.1  # calibrated: k in k*BD + margin >= distance to conflict point
    actuator_dead_time_s: float = 0.04  # plant brake hydraulics: ~40 ms dead time
    actuator_time_constant_s: float = 0.08  # plant brake hydraulics: 60-100 ms, middle value
    integration_step_s: float = 0.005  # numerical integration step
    max_integration_time_s: float = 30.0  # safety bound on the integration loop
    mu_default: float = 0.85  # used when the friction map gives no value (paper's "normal" mu)
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        for name in ("margin_m", "actuator_dead_time_s", "actuator_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        if not (math.isfinite(self.safety_factor) and self.safety_factor >= 1.0):
            raise ValueError("safety_factor must be finite and >= 1")
        for name in ("integration_step_s", "max_integration_time_s", "mu_default", "gravity_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        if self.integration_step_s > 0.05:
            raise ValueError("integration_step_s must be <= 0.05 s")


def braking_distance_m(
    speed_mps: float, mu: float, radar: RadarAebParams, params: TypeAParams
) -> float:
    """Distance to standstill of the staged scheme with μ-capped levels and the actuator model.

    Returns 0 for a non-positive speed and ``inf`` for a non-positive/non-finite μ or speed.
    """
    if not math.isfinite(speed_mps) or not math.isfinite(mu) or mu <= 0.0:
        return math.inf
    if speed_mps <= 0.0:
        return 0.0
    h = params.integration_step_s
    cap = mu * params.gravity_mps2  # figure "Modification of Braking Scheme": level <= mu*g
    n_delay = round(params.actuator_dead_time_s / h)
    tau = params.actuator_time_constant_s
    decay = math.exp(-h / tau) if tau > 0.0 else 0.0
    n_max = math.ceil(params.max_integration_time_s / h)

    history: list[float] = []  # commanded decel at each step, for the dead time
    v = speed_mps
    s = 0.0
    a = 0.0  # actual deceleration, starts from zero
    for k in range(n_max):
        t = k * h
        select = speed_mps if radar.stage_from_start_speed else v
        _, level = staged_level(select, t, radar)
        history.append(min(level, cap))
        cmd = history[k - n_delay] if k >= n_delay else 0.0
        a_next = cmd + (a - cmd) * decay  # first-order lag, exact for a held command
        a_mean = 0.5 * (a + a_next)
        v_next = v - a_mean * h
        if v_next <= 0.0:
            # Stop inside this step: constant mean deceleration over the remaining speed.
            t_stop = v / a_mean if a_mean > 0.0 else 0.0
            return s + v * t_stop - 0.5 * a_mean * t_stop * t_stop
        s += 0.5 * (v + v_next) * h
        v, a = v_next, a_next
    return math.inf


def braking_distance_upper_bound_m(
    speed_mps: float, mu: float, radar: RadarAebParams, params: TypeAParams
) -> float:
    """A cheap bound with ``braking_distance_m(...) <= bound``, to skip the integration.

    After the dead time the command is at least ``a_min`` (the smallest μ-capped level); a
    first-order lag driven by such a command decelerates at least as much as a step of
    ``a_min`` delayed by ``τ``, hence BD <= v (T_d + τ) + v² / (2 a_min). 1 % and 0.5 m cover the
    discretisation of the integration.
    """
    if not math.isfinite(speed_mps) or not math.isfinite(mu) or mu <= 0.0:
        return math.inf
    if speed_mps <= 0.0:
        return 0.0
    a_min = min(
        radar.level_a_mps2, radar.level_b_mps2, radar.level_c_mps2, mu * params.gravity_mps2
    )
    if a_min <= 0.0:
        return math.inf
    delay = params.actuator_dead_time_s + params.actuator_time_constant_s
    if delay + speed_mps / a_min >= params.max_integration_time_s:
        return math.inf  # the integration may give up (inf): never skip it then
    return 1.01 * (speed_mps * delay + speed_mps * speed_mps / (2.0 * a_min)) + 0.5


def braking_distance_triggered(
    braking_distance: float, distance_to_conflict_m: float, params: TypeAParams
) -> bool:
    """Type A braking-distance trigger: k·BD + margin >= distance from ego front to conflict."""
    if not math.isfinite(distance_to_conflict_m):
        return False
    return params.safety_factor * braking_distance + params.margin_m >= distance_to_conflict_m


def type_a_inputs(
    available: bool,
    ego_speed_mps: float,
    v2x_ttc_s: float | None,
    conflict_distances_m: Iterable[float],
    mu_map: float | None,
    radar: RadarAebParams,
    params: TypeAParams,
) -> tuple[StagedInputs, float | None]:
    """Triggers of the Type A function for this cycle, and the braking distance (if computed).

    ``conflict_distances_m``: distance from the ego front to each V2X conflict point (targets
    that meet the activation criteria and eq. 5.11).
    """
    brake_ttc, warn = radar_trigger(v2x_ttc_s, radar)
    trigger = AebTrigger.TTC_V2X if brake_ttc else AebTrigger.NONE
    distances = list(conflict_distances_m)
    bd: float | None = None
    if available and distances:
        mu = mu_map if mu_map is not None and math.isfinite(mu_map) and mu_map > 0 else None
        mu_used = params.mu_default if mu is None else mu
        bound = braking_distance_upper_bound_m(ego_speed_mps, mu_used, radar, params)
        if all(not braking_distance_triggered(bound, d, params) for d in distances):
            # even the upper bound cannot reach a conflict point: skip the integration
            return StagedInputs(available, ego_speed_mps, trigger, warn), None
        bd = braking_distance_m(ego_speed_mps, mu_used, radar, params)
        if trigger == AebTrigger.NONE and any(
            braking_distance_triggered(bd, d, params) for d in distances
        ):
            trigger = AebTrigger.BRAKING_DISTANCE
    return StagedInputs(available, ego_speed_mps, trigger, warn), bd
