"""What the reader hands on: the geometry and timing of one concrete scenario, as pure data.

Every length is in metres, speed in m/s, time in seconds and angle in radians (counter-clockwise
from the global x axis, normalised to [-pi, pi]), all in the road network's global frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from aeb_hil.hil_runner.xosc.expressions import ParamValue


@dataclass(frozen=True, slots=True)
class BoxSize:
    """An entity's BoundingBox; the centre is relative to its reference point, body frame."""

    length_m: float
    width_m: float
    height_m: float
    center_x_m: float  # forward of the reference point (the rear axle for Vector's vehicles)
    center_y_m: float  # to the left


@dataclass(frozen=True, slots=True)
class Placement:
    """An entity's reference point and heading in the road network's global frame."""

    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True, slots=True)
class Mover:
    """A vehicle that follows a straight trajectory: the ego or the target."""

    name: str
    size: BoxSize
    path_origin: Placement  # s = 0 of its straight trajectory (point and direction)
    initial_s_m: float  # initialDistanceOffset along the path
    initial_speed_mps: float | None  # from an Init SpeedAction, None if there is none


@dataclass(frozen=True, slots=True)
class Synchronization:
    """A SynchronizeAction: ``entity`` adapts its speed so both reach their sync points together."""

    entity: str
    master: str
    entity_sync_s_m: float  # along the entity's own path
    master_sync_s_m: float  # along the master's own path
    final_speed_mps: float  # the entity's speed on arrival
    steady_state_s: float | None  # time at final speed before arrival (TargetTimeSteadyState)


@dataclass(frozen=True, slots=True)
class StaticObject:
    """An entity that is placed once and never moves (an obstruction)."""

    name: str
    size: BoxSize
    placement: Placement


@dataclass(frozen=True, slots=True)
class ScenarioSpec:
    """One scenario with every parameter resolved."""

    source: str  # the .xosc path
    parameters: Mapping[str, ParamValue]  # every declared parameter, resolved
    ego: Mover
    target: Mover
    sync: Synchronization | None
    obstructions: tuple[StaticObject, ...]  # entities that stay after DeleteEntityActions
    deleted: tuple[str, ...]  # entities removed by a DeleteEntityAction whose condition held
    lane_width_m: float | None  # width of the ego's lane from the .xodr
    triggers: tuple[str, ...]  # human descriptions of the start/stop triggers read
    ignored: tuple[str, ...]  # elements read and deliberately ignored
