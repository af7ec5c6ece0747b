"""An OpenSCENARIO crossing scenario on the bench: the reader's data turned into a run.

:mod:`aeb_hil.hil_runner.xosc` reads the file into a :class:`~aeb_hil.hil_runner.xosc.ScenarioSpec`
in the road network's frame, knowing nothing of the plant. Here that spec becomes the plant's
world (:class:`aeb_hil.plant.world.ScenarioParams` keys): the frame moved so that the point where
the ego's path crosses the target's path is the origin and the ego drives along +x, the side the
target comes from and the crossing angle from the headings, the vehicles' bounding boxes placed
by their centres, the contact point on the target's side from the synchronisation, the lead
time from the ego's start, the target's synchronised speed profile, the obstructions as boxes.

What the plant cannot run is refused with one error naming the element, never approximated:
an ego without a start speed, paths that do not cross, an ego that moves sideways off its path,
a synchronisation that does not bring the ego's front to the target's side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.xosc import (
    BoxSize,
    Mover,
    ScenarioSpec,
    StaticObject,
    XoscError,
    is_distribution,
    read_distribution,
    read_scenario,
)
from aeb_hil.plant.geometry import wrap_angle
from aeb_hil.units import mps_to_kph

SYNC_TOLERANCE_M = 0.01  # the ego's front must meet the target's side to within this


@dataclass(frozen=True, slots=True)
class Run:
    """One scenario of a file: the bench's run of it and what was read around it."""

    scenario: Scenario
    source: str
    parameters: Mapping[str, str]  # the overrides that made this run
    ignored: tuple[str, ...]
    triggers: tuple[str, ...]
    deleted: tuple[str, ...]

    def record(self) -> dict[str, Any]:
        """The result JSON's ``openscenario`` entry."""
        return {
            "file": self.source,
            "parameters": dict(self.parameters),
            "ignored": list(self.ignored),
            "triggers": list(self.triggers),
            "deleted": list(self.deleted),
        }


def _centre(x_m: float, y_m: float, heading_rad: float, size: BoxSize) -> tuple[float, float]:
    """Global bounding-box centre of an entity whose reference point is at (x, y, heading)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    bx, by = size.center_x_m, size.center_y_m
    return x_m + bx * c - by * s, y_m + bx * s + by * c


def _box_centre(mover_s_m: float, mover: Mover) -> tuple[float, float]:
    """Global bounding-box centre of ``mover`` at ``mover_s_m`` along its path."""
    o = mover.path_origin
    c, s = math.cos(o.heading_rad), math.sin(o.heading_rad)
    return _centre(o.x_m + mover_s_m * c, o.y_m + mover_s_m * s, o.heading_rad, mover.size)


def world_of(spec: ScenarioSpec, base: Scenario | None = None) -> Scenario:
    """The bench's run of ``spec`` (the system, friction and mode from ``base``)."""
    base = base or Scenario()
    ego, target, sync = spec.ego, spec.target, spec.sync
    where = spec.source
    if ego.initial_speed_mps is None or ego.initial_speed_mps <= 0.0:
        raise HilError(f"{where}: Ego: no SpeedAction gives the ego a start speed > 0")
    v_ego = ego.initial_speed_mps
    h_ego = ego.path_origin.heading_rad
    theta = wrap_angle(target.path_origin.heading_rad - h_ego)  # target heading, ego frame
    if not math.radians(30.0) <= abs(theta) <= math.radians(150.0):
        raise HilError(
            f"{where}: the target's trajectory crosses the ego's at {math.degrees(theta):.1f} deg:"
            " the bench runs crossings of 30-150 deg"
        )
    # the lines the two box centres move on, and where they cross (the plant's origin)
    e0 = _box_centre(0.0, ego)
    t0 = _box_centre(0.0, target)
    ue = (math.cos(h_ego), math.sin(h_ego))
    ht = target.path_origin.heading_rad
    ut = (math.cos(ht), math.sin(ht))
    det = ue[0] * ut[1] - ue[1] * ut[0]
    dx, dy = t0[0] - e0[0], t0[1] - e0[1]
    a = (dx * ut[1] - dy * ut[0]) / det  # along the ego's line to the crossing
    origin = (e0[0] + a * ue[0], e0[1] + a * ue[1])

    def local(x: float, y: float) -> tuple[float, float]:
        """The plant's frame: the crossing at the origin, the ego along +x."""
        px, py = x - origin[0], y - origin[1]
        return px * ue[0] + py * ue[1], -px * ue[1] + py * ue[0]

    if sync is None:
        raise HilError(
            f"{where}: no SynchronizeAction: the bench needs the target synchronised with the ego"
        )
    ego_sync_x, _ = local(*_box_centre(sync.master_sync_s_m, ego))
    ego_start_x, _ = local(*_box_centre(ego.initial_s_m, ego))
    # to the nanosecond: the file's TTC of 4 s must not become 3.9999999999999987 s
    lead_s = round((ego_sync_x - ego_start_x) / v_ego, 9)
    front_x = ego_sync_x + 0.5 * ego.size.length_m
    tx, ty = local(*_box_centre(sync.entity_sync_s_m, target))
    # where the ego's centre line (y = 0) meets the target's near side at the sync point
    side = "right" if theta > 0.0 else "left"
    c, s = math.cos(theta), math.sin(theta)
    normal = (-s, c) if theta > 0.0 else (s, -c)  # the side facing the ego
    half_w = 0.5 * target.size.width_m
    sx, sy = tx + half_w * normal[0], ty + half_w * normal[1]
    along = -sy / s  # along the target's heading from (sx, sy) to y = 0
    contact_x = sx + along * c
    if abs(contact_x - front_x) > SYNC_TOLERANCE_M:
        raise HilError(
            f"{where}: SynchronizeAction: at the synchronisation point the ego's front is at "
            f"{front_x:.3f} m, the target's side at {contact_x:.3f} m along the ego's path: the "
            "bench runs courses where the ego's front meets the target's side"
        )
    fraction = 0.5 - along / target.size.length_m
    v_target = sync.final_speed_mps
    t_start = local(*_box_centre(target.initial_s_m, target))
    travel = math.hypot(tx - t_start[0], ty - t_start[1])
    steady = sync.steady_state_s
    share = travel / (v_target * lead_s)
    world: dict[str, Any] = {
        "target_from": side,
        "impact_fraction": fraction,
        "ego_length_m": ego.size.length_m,
        "ego_width_m": ego.size.width_m,
        "target_length_m": target.size.length_m,
        "target_width_m": target.size.width_m,
        "obstructions": [_obstruction(obj, local, h_ego) for obj in spec.obstructions],
        "target_steady_s": steady if steady is not None else 0.0,
        "target_start_share": share,
        "crossing_angle_rad": abs(theta),
    }
    if spec.lane_width_m is not None:
        world["lane_width_m"] = spec.lane_width_m
    try:
        return Scenario(
            **{
                **base.to_dict(),
                "field": "open",
                "layout": "openscenario",
                "impact_side": None,
                "world": world,
                # km/h as the file states them (40, not 40.000000000000004 after m/s and back)
                "ego_kph": round(mps_to_kph(v_ego), 9),
                "target_kph": round(mps_to_kph(v_target), 9),
                "lead_s": lead_s,
            }
        )
    except ValueError as exc:
        raise HilError(f"{where}: the scenario does not fit the bench: {exc}") from None


def _obstruction(obj: StaticObject, local: Any, h_ego: float) -> list[float]:
    """[x, y, heading, length, width] of a static object's box in the plant's frame."""
    p, size = obj.placement, obj.size
    x, y = local(*_centre(p.x_m, p.y_m, p.heading_rad, size))
    return [x, y, wrap_angle(p.heading_rad - h_ego), size.length_m, size.width_m]


def load(path: Path, overrides: Mapping[str, str], base: Scenario | None = None) -> list[Run]:
    """Every run of ``path``: one for a scenario file, one per parameter set of a
    ParameterValueDistribution (its overrides, then ``overrides`` on top)."""
    try:
        if is_distribution(path):
            scenario_file, sets = read_distribution(path)
            items = [(scenario_file, {**cell, **overrides}) for cell in sets]
        else:
            items = [(path, dict(overrides))]
        runs = []
        for file, params in items:
            spec = read_scenario(file, params)
            runs.append(
                Run(
                    scenario=world_of(spec, base),
                    source=str(file),
                    parameters=params,
                    ignored=spec.ignored,
                    triggers=spec.triggers,
                    deleted=spec.deleted,
                )
            )
        return runs
    except XoscError as exc:
        raise HilError(str(exc)) from None
    except OSError as exc:
        raise HilError(f"{exc.filename or path}: {exc.strerror}") from None
