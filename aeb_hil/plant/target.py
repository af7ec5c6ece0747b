"""The target vehicle: where it starts for each scenario variant, and how it moves (pure).

The target keeps its heading. On a collision course (and in the nuisance variants ``ahead``,
``behind``, ``parallel``, ``away``) it drives at constant speed, or on the scenario's speed
profile (:func:`aeb_hil.plant.world.target_profile`: a uniform change of speed, then steady,
as Euro NCAP's synchronisation drives it); in ``stops`` it brakes uniformly from the start to
stand 3 m before the ego's lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aeb_hil.plant.config import Variant
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.world import LANE_WIDTH_M, ScenarioParams, target_profile

STOP_BEFORE_LANE_M = 3.0  # "stops": the target's front stands this far before the ego's lane
PARALLEL_MEET_S = 5.0  # "parallel": the two meet side by side after about this long
MIN_STOP_GAP_M = 1.0


@dataclass(frozen=True, slots=True)
class TargetState:
    """Centre position (global frame), speed and velocity; the speed changes by ``accel_mps2``
    (< 0: it brakes) until it reaches ``goal_speed_mps``, then stays."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    vx_mps: float
    vy_mps: float
    accel_mps2: float = 0.0
    goal_speed_mps: float = 0.0


def start_pose(
    nominal: Pose, variant: str, offset_s: float, speed_mps: float, scenario: ScenarioParams
) -> Pose:
    """The target's start pose for the scenario variant (nuisance cases leave the course).

    - collision: the nominal centre-of-side collision course;
    - ahead / behind: the same path, clearing the conflict zone ``offset_s`` (post-encroachment
      time) before the ego enters it / entering it ``offset_s`` after the ego has left it;
    - parallel: oncoming on the ego road's other lane (one lane to the left), passing side by
      side;
    - stops: the nominal start (it then brakes, :func:`initial_state`);
    - away: on the crossing road beyond the conflict point, driving away from it.
    """
    th = nominal.heading_rad
    v = speed_mps
    ux, uy = math.cos(th), math.sin(th)
    if variant in (Variant.COLLISION, Variant.STOPS):
        return nominal
    if variant in (Variant.AHEAD, Variant.BEHIND):
        # post-encroachment time (PET) = offset_s: "ahead", the target's rear leaves the ego's
        # lane offset_s before the ego's front enters the target's path; "behind", its front
        # enters the ego's lane offset_s after the ego's rear has left the target's path
        target_in_lane_s = (0.5 * scenario.ego_width_m + 0.5 * nominal.length_m) / v
        ego_in_path_s = (scenario.ego_length_m + scenario.target_width_m) / scenario.ego_speed_mps
        if variant == Variant.AHEAD:
            lead_s = offset_s + target_in_lane_s
        else:
            lead_s = -(offset_s + ego_in_path_s + target_in_lane_s)
        shift = v * lead_s
        return replace(nominal, x_m=nominal.x_m + shift * ux, y_m=nominal.y_m + shift * uy)
    if variant == Variant.PARALLEL:
        x0 = scenario.ego_speed_mps * PARALLEL_MEET_S + v * PARALLEL_MEET_S
        return replace(nominal, x_m=x0, y_m=LANE_WIDTH_M, heading_rad=math.pi)
    if variant == Variant.AWAY:
        back = th + math.pi  # from the conflict point outwards, on the target's side
        start = 0.5 * scenario.ego_width_m + nominal.length_m
        return replace(
            nominal, x_m=start * math.cos(back), y_m=start * math.sin(back), heading_rad=back
        )
    raise ValueError(f"variant: unknown {variant!r}")


def distance_to_stop_m(target: Pose, lane_width_m: float = LANE_WIDTH_M) -> float:
    """Along the target's path, from its centre to where it stands 3 m before the ego lane."""
    th = target.heading_rad
    # the ego lane's near edge (|y| = W_lane/2) along the target path, front 3 m short of it
    along = -(target.x_m * math.cos(th) + target.y_m * math.sin(th))
    edge = 0.5 * lane_width_m / abs(math.sin(th))
    return max(MIN_STOP_GAP_M, along - edge - STOP_BEFORE_LANE_M - 0.5 * target.length_m)


def initial_state(
    start: Pose, variant: str, speed_mps: float, scenario: ScenarioParams | None = None
) -> TargetState:
    """The target at the start: ``stops`` brakes to stand before the ego's lane; a collision
    course follows the scenario's speed profile; the rest drive at ``speed_mps``."""
    th = start.heading_rad
    v0, accel, goal = speed_mps, 0.0, speed_mps
    if variant == Variant.STOPS:
        lane = scenario.lane_width_m if scenario is not None else LANE_WIDTH_M
        accel, goal = -(speed_mps**2) / (2.0 * distance_to_stop_m(start, lane)), 0.0
    elif variant == Variant.COLLISION and scenario is not None:
        profile = target_profile(scenario)
        v0, accel = profile.start_speed_mps, profile.accel_mps2
    return TargetState(
        start.x_m, start.y_m, th, v0, v0 * math.cos(th), v0 * math.sin(th), accel, goal
    )


def step(state: TargetState, dt_s: float) -> TargetState:
    """One integration step: constant velocity, or a uniform change of speed up to the goal
    speed (trapezoidal position)."""
    v = state.speed_mps
    if not state.accel_mps2 or v == state.goal_speed_mps:
        return TargetState(
            state.x_m + state.vx_mps * dt_s,
            state.y_m + state.vy_mps * dt_s,
            state.heading_rad,
            v,
            state.vx_mps,
            state.vy_mps,
            0.0,
            v,
        )
    v_new = v + state.accel_mps2 * dt_s
    if (state.accel_mps2 > 0.0) == (v_new >= state.goal_speed_mps):
        v_new = state.goal_speed_mps  # reached the goal within this step
    th = state.heading_rad
    c, s = math.cos(th), math.sin(th)
    along = 0.5 * (v + v_new) * dt_s
    return TargetState(
        state.x_m + along * c,
        state.y_m + along * s,
        th,
        v_new,
        v_new * c,
        v_new * s,
        state.accel_mps2,
        state.goal_speed_mps,
    )
