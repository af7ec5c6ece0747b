"""The target vehicle: where it starts for each scenario variant, and how it moves (pure).

The target keeps its heading. On a collision course (and in the nuisance variants ``ahead``,
``behind``, ``parallel``, ``away``) it drives at constant speed; in ``stops`` it brakes
uniformly from the start to stand 3 m before the ego's lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aeb_hil.plant.config import Variant
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.world import LANE_WIDTH_M, ScenarioParams

STOP_BEFORE_LANE_M = 3.0  # "stops": the target's front stands this far before the ego's lane
PARALLEL_MEET_S = 5.0  # "parallel": the two meet side by side after about this long
MIN_STOP_GAP_M = 1.0


@dataclass(frozen=True, slots=True)
class TargetState:
    """Centre position (global frame), speed and velocity; ``decel_mps2`` > 0 while it brakes."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    vx_mps: float
    vy_mps: float
    decel_mps2: float = 0.0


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


def distance_to_stop_m(target: Pose) -> float:
    """Along the target's path, from its centre to where it stands 3 m before the ego lane."""
    th = target.heading_rad
    # the ego lane's near edge (y = -W_lane/2) along the target path, front 3 m short of it
    along = -(target.x_m * math.cos(th) + target.y_m * math.sin(th))
    edge = 0.5 * LANE_WIDTH_M / math.sin(th)
    return max(MIN_STOP_GAP_M, along - edge - STOP_BEFORE_LANE_M - 0.5 * target.length_m)


def initial_state(start: Pose, variant: str, speed_mps: float) -> TargetState:
    th = start.heading_rad
    decel = 0.0
    if variant == Variant.STOPS:
        decel = speed_mps**2 / (2.0 * distance_to_stop_m(start))
    return TargetState(
        start.x_m,
        start.y_m,
        th,
        speed_mps,
        speed_mps * math.cos(th),
        speed_mps * math.sin(th),
        decel,
    )


def step(state: TargetState, dt_s: float) -> TargetState:
    """One integration step: constant velocity, or uniform braking (trapezoidal position)."""
    if not state.decel_mps2:
        return TargetState(
            state.x_m + state.vx_mps * dt_s,
            state.y_m + state.vy_mps * dt_s,
            state.heading_rad,
            state.speed_mps,
            state.vx_mps,
            state.vy_mps,
            0.0,
        )
    v = state.speed_mps
    v_new = max(0.0, v - state.decel_mps2 * dt_s)
    scale = 0.5 * (v + v_new) / max(v, 1e-9)
    th = state.heading_rad
    return TargetState(
        state.x_m + state.vx_mps * scale * dt_s,
        state.y_m + state.vy_mps * scale * dt_s,
        th,
        v_new,
        v_new * math.cos(th),
        v_new * math.sin(th),
        state.decel_mps2,
    )
