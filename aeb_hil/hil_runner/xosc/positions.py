"""OpenSCENARIO positions and straight trajectories, evaluated into global poses.

Supported positions: ``LanePosition`` (through the OpenDRIVE road network), ``WorldPosition``,
``RelativeObjectPosition`` (dx forward and dy left in the reference entity's frame) and
``TrajectoryPosition`` (s along a straight trajectory, t to its left). A trajectory must be a
``Polyline`` whose vertices lie on one straight line, in order: the reader models each mover as
travelling along a line, so anything that bends is refused rather than straightened.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from aeb_hil.hil_runner.xosc.parameters import Scope
from aeb_hil.hil_runner.xosc.spec import Placement
from aeb_hil.hil_runner.xosc.tree import Node
from aeb_hil.hil_runner.xosc.xodr import RoadNetwork, normalize_angle

#: largest distance of a polyline vertex (or a sync point) from the straight line, metres
STRAIGHT_TOLERANCE_M = 1e-3

POSITIONS = frozenset(
    {"LanePosition", "WorldPosition", "RelativeObjectPosition", "TrajectoryPosition"}
)


@dataclass(frozen=True, slots=True)
class Pose:
    """A global pose; ``lane_width_m`` is set when it came from a LanePosition."""

    x_m: float
    y_m: float
    heading_rad: float
    lane_width_m: float | None = None

    def placement(self) -> Placement:
        """The pose as the public :class:`Placement` (heading normalised)."""
        return Placement(self.x_m, self.y_m, normalize_angle(self.heading_rad))

    def offset(self, dx: float, dy: float) -> tuple[float, float]:
        """The global point ``dx`` ahead and ``dy`` to the left of this pose."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return self.x_m + dx * c - dy * s, self.y_m + dx * s + dy * c


@dataclass(frozen=True, slots=True)
class StraightPath:
    """A straight trajectory: its start, direction and length."""

    origin: Pose
    length_m: float

    def at(self, s: float, t: float = 0.0) -> Pose:
        """The pose ``s`` along the path and ``t`` to its left, heading along the path."""
        x, y = self.origin.offset(s, t)
        return Pose(x, y, self.origin.heading_rad)

    def project(self, pose: Pose) -> tuple[float, float]:
        """(s along the path, lateral distance to the left) of a point."""
        c, s = math.cos(self.origin.heading_rad), math.sin(self.origin.heading_rad)
        dx, dy = pose.x_m - self.origin.x_m, pose.y_m - self.origin.y_m
        return dx * c + dy * s, -dx * s + dy * c


#: resolves a TrajectoryRef element (in a scope) into its straight path
TrajectoryResolver = Callable[[Node, Scope], StraightPath]


@dataclass(slots=True)
class PositionContext:
    """What evaluating a position may need: the roads, placed entities, trajectories."""

    roads: RoadNetwork | None
    entity_poses: dict[str, Pose]
    trajectories: TrajectoryResolver

    def road_network(self, at: Node) -> RoadNetwork:
        """The road network, or an error at ``at`` when the scenario has no LogicFile."""
        if self.roads is None:
            raise at.error("a LanePosition needs RoadNetwork/LogicFile, which the scenario lacks")
        return self.roads


def position(container: Node, scope: Scope, ctx: PositionContext) -> Pose:
    """Evaluate the single position element inside ``container`` (e.g. a <Position>)."""
    node = container.only_child(POSITIONS)
    if node.tag == "LanePosition":
        return _lane_position(node, scope, ctx)
    if node.tag == "WorldPosition":
        h = scope.number(node, "h", 0.0)
        return Pose(scope.number(node, "x"), scope.number(node, "y"), h)
    if node.tag == "RelativeObjectPosition":
        return _relative_object_position(node, scope, ctx)
    return _trajectory_position(node, scope, ctx)


def _orientation(node: Node, scope: Scope, reference_heading: float) -> float:
    """The heading given by the optional <Orientation> child of ``node`` (default: relative 0)."""
    orientation = node.find("Orientation")
    if orientation is None:
        return reference_heading
    kind = orientation.attrib.get("type", "relative")
    h = scope.number(orientation, "h", 0.0)
    if kind == "relative":
        return reference_heading + h
    if kind == "absolute":
        return h
    raise orientation.error(f"unknown orientation type {kind!r} (relative, absolute)")


def _lane_position(node: Node, scope: Scope, ctx: PositionContext) -> Pose:
    node.check_children({"Orientation"})
    lane_text = scope.text(node, "laneId")
    try:
        lane_id = int(lane_text)
    except ValueError:
        raise node.error(
            f"laneId {lane_text!r} is not an integer", "LanePosition/@laneId"
        ) from None
    point = ctx.road_network(node).lane_point(
        scope.text(node, "roadId"),
        lane_id,
        scope.number(node, "s"),
        scope.number(node, "offset", 0.0),
        node,
    )
    heading = _orientation(node, scope, point.road_heading_rad)
    return Pose(point.x_m, point.y_m, heading, point.lane_width_m)


def _relative_object_position(node: Node, scope: Scope, ctx: PositionContext) -> Pose:
    node.check_children({"Orientation"})
    name = scope.text(node, "entityRef")
    reference = ctx.entity_poses.get(name)
    if reference is None:
        placed = ", ".join(ctx.entity_poses) or "none"
        raise node.error(f"entity {name!r} has no position yet (placed so far: {placed})")
    x, y = reference.offset(scope.number(node, "dx"), scope.number(node, "dy"))
    return Pose(x, y, _orientation(node, scope, reference.heading_rad))


def _trajectory_position(node: Node, scope: Scope, ctx: PositionContext) -> Pose:
    node.check_children({"TrajectoryRef", "Orientation"})
    path = ctx.trajectories(node.require("TrajectoryRef"), scope)
    s = scope.number(node, "s")
    if not -STRAIGHT_TOLERANCE_M <= s <= path.length_m + STRAIGHT_TOLERANCE_M:
        raise node.error(f"s={s:g} is outside the trajectory (length {path.length_m:g} m)")
    pose = path.at(s, scope.number(node, "t", 0.0))
    return Pose(pose.x_m, pose.y_m, _orientation(node, scope, pose.heading_rad))


def straight_trajectory(trajectory: Node, scope: Scope, ctx: PositionContext) -> StraightPath:
    """A <Trajectory> whose Shape is a straight Polyline, as a :class:`StraightPath`."""
    trajectory.check_children({"ParameterDeclarations", "Shape"})
    if scope.text(trajectory, "closed") not in ("false", "0"):
        raise trajectory.error("closed trajectories are not supported")
    shape = trajectory.require("Shape").only_child({"Polyline"})
    shape.check_children({"Vertex"})
    points = []
    for vertex in shape.children:
        vertex.check_children({"Position"})
        points.append((vertex, position(vertex.require("Position"), scope, ctx)))
    if len(points) < 2:
        raise shape.error("a Polyline needs at least two vertices")
    first, last = points[0][1], points[-1][1]
    length = math.hypot(last.x_m - first.x_m, last.y_m - first.y_m)
    if length < STRAIGHT_TOLERANCE_M:
        raise shape.error("the first and last vertices coincide")
    heading = math.atan2(last.y_m - first.y_m, last.x_m - first.x_m)
    path = StraightPath(Pose(first.x_m, first.y_m, heading, first.lane_width_m), length)
    previous = 0.0
    for vertex, pose in points[1:-1]:
        s, lateral = path.project(pose)
        if abs(lateral) > STRAIGHT_TOLERANCE_M:
            raise vertex.error(
                f"vertex is {abs(lateral):.3f} m off the line from the first to the last vertex: "
                "only straight trajectories are supported"
            )
        if not previous <= s <= length:
            raise vertex.error("vertex goes backwards along the line: only straight paths")
        previous = s
    return path
