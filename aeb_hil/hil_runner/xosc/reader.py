"""``read_scenario``: one OpenSCENARIO 1.x file into a :class:`~.spec.ScenarioSpec`.

The reader resolves parameters (with the caller's overrides), catalogs and the OpenDRIVE road
network, places every entity as the Init actions say, reads the Stories (synchronisation,
parameter-dependent deletions, triggers) and hands on pure data. It refuses, with the file and
line, anything it does not model rather than approximating it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from aeb_hil.hil_runner.xosc.catalogs import Catalogs
from aeb_hil.hil_runner.xosc.parameters import Scope, declare
from aeb_hil.hil_runner.xosc.positions import (
    Pose,
    PositionContext,
    StraightPath,
    position,
    straight_trajectory,
)
from aeb_hil.hil_runner.xosc.spec import BoxSize, Mover, ScenarioSpec, StaticObject
from aeb_hil.hil_runner.xosc.story import environment, read_stories
from aeb_hil.hil_runner.xosc.tree import Node, parse_file
from aeb_hil.hil_runner.xosc.xodr import RoadNetwork

_NO_OVERRIDES: Mapping[str, str] = MappingProxyType({})
_ROOT_CHILDREN = frozenset(
    {
        "FileHeader",
        "ParameterDeclarations",
        "VariableDeclarations",
        "CatalogLocations",
        "RoadNetwork",
        "Entities",
        "Storyboard",
    }
)


def open_root(path: Path) -> Node:
    """Parse an OpenSCENARIO file and check its root and FileHeader (revMajor 1)."""
    root = parse_file(path)
    if root.tag != "OpenSCENARIO":
        raise root.error("not an OpenSCENARIO file (root element is not <OpenSCENARIO>)")
    header = root.require("FileHeader")
    if header.attrib.get("revMajor") != "1":
        raise header.error(f"revMajor {header.attrib.get('revMajor')!r}: only OpenSCENARIO 1.x")
    return root


@dataclass(slots=True)
class _Init:
    """What the Init actions set up, per entity."""

    paths: dict[str, StraightPath] = field(default_factory=dict)
    initial_s: dict[str, float] = field(default_factory=dict)
    speeds: dict[str, float] = field(default_factory=dict)
    teleports: dict[str, Pose] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)


class _Reader:
    """The state of reading one scenario file."""

    def __init__(self, path: Path, overrides: Mapping[str, str]) -> None:
        self.path = path
        self.root = open_root(path)
        if self.root.find("ParameterValueDistribution") is not None:
            raise self.root.error("a ParameterValueDistribution: use read_distribution")
        self.root.check_children(_ROOT_CHILDREN)
        decls = self.root.find("ParameterDeclarations")
        self.scope = declare(decls, overrides, at=decls if decls is not None else self.root)
        self.catalogs = Catalogs(self.root.find("CatalogLocations"), self.scope, path.parent)
        self.ctx = PositionContext(self._road_network(), {}, self.trajectory)

    def _road_network(self) -> RoadNetwork | None:
        """The OpenDRIVE file of RoadNetwork/LogicFile (relative to the scenario), if any."""
        network = self.root.find("RoadNetwork")
        if network is None:
            return None
        network.check_children({"LogicFile", "SceneGraphFile"})
        logic = network.find("LogicFile")
        if logic is None:
            return None
        return RoadNetwork(self.path.parent / self.scope.text(logic, "filepath"), logic)

    def trajectory(self, ref: Node, scope: Scope) -> StraightPath:
        """A TrajectoryRef (a catalog reference or an inline Trajectory) as a straight path."""
        source = ref.only_child({"CatalogReference", "Trajectory"})
        if source.tag == "Trajectory":
            if source.find("ParameterDeclarations") is not None:
                raise source.error(
                    "ParameterDeclarations in an inline Trajectory are not supported"
                )
            return straight_trajectory(source, scope, self.ctx)
        entry = self.catalogs.entry("TrajectoryCatalog", source, scope, frozenset({"Trajectory"}))
        return straight_trajectory(entry.node, entry.scope, self.ctx)

    def entities(self) -> dict[str, tuple[BoxSize, Node]]:
        """Every ScenarioObject: its bounding box and its element."""
        entities = self.root.require("Entities")
        entities.check_children({"ScenarioObject"})
        found: dict[str, tuple[BoxSize, Node]] = {}
        for obj in entities.children:
            name = self.scope.text(obj, "name")
            if name in found:
                raise obj.error(f"entity {name!r} declared twice")
            source = obj.only_child({"CatalogReference", "Vehicle"})
            if source.tag == "Vehicle":
                found[name] = (_bounding_box(source, self.scope), obj)
            else:
                entry = self.catalogs.entry(
                    "VehicleCatalog", source, self.scope, frozenset({"Vehicle"})
                )
                found[name] = (_bounding_box(entry.node, entry.scope), obj)
        return found

    def init(self, storyboard: Node, entities: Mapping[str, object]) -> _Init:
        """Apply the Init actions in document order (a relative position needs its reference)."""
        result = _Init()
        actions = storyboard.require("Init").require("Actions")
        actions.check_children({"GlobalAction", "Private"})
        for node in actions.children:
            if node.tag == "GlobalAction":
                action = node.only_child({"EnvironmentAction"})
                result.ignored.append(environment(action, self.scope, self.catalogs, "Init"))
                continue
            name = self.scope.text(node, "entityRef")
            if name not in entities:
                raise node.error(f"unknown entity {name!r} (entities: {', '.join(entities)})")
            node.check_children({"PrivateAction"})
            for private in node.children:
                self.private_action(name, private, result)
        return result

    def private_action(self, name: str, node: Node, result: _Init) -> None:
        """A speed (step), a trajectory to follow, or a teleport: the only Init actions modelled."""
        action = node.only_child({"LongitudinalAction", "RoutingAction", "TeleportAction"})
        if action.tag == "LongitudinalAction":
            result.speeds[name] = self.speed_action(action.only_child({"SpeedAction"}))
            return
        if name in result.paths or name in result.teleports:
            raise action.error(f"entity {name!r} is already placed")
        if action.tag == "TeleportAction":
            action.check_children({"Position"})
            pose = position(action.require("Position"), self.scope, self.ctx)
            result.teleports[name] = self.ctx.entity_poses[name] = pose
            return
        follow = action.only_child({"FollowTrajectoryAction"})
        follow.check_children({"TimeReference", "TrajectoryFollowingMode", "TrajectoryRef"})
        time_reference = follow.find("TimeReference")
        if time_reference is not None:
            time_reference.only_child({"None"})
        path = self.trajectory(follow.require("TrajectoryRef"), self.scope)
        s = self.scope.number(follow, "initialDistanceOffset", 0.0)
        if not 0.0 <= s <= path.length_m:
            raise follow.error(
                f"initialDistanceOffset {s:g} m is outside the trajectory"
                f" (0 .. {path.length_m:g} m)"
            )
        result.paths[name], result.initial_s[name] = path, s
        self.ctx.entity_poses[name] = path.at(s)

    def speed_action(self, node: Node) -> float:
        """The absolute target speed of an Init SpeedAction, which must jump there (step)."""
        node.check_children({"SpeedActionDynamics", "SpeedActionTarget"})
        dynamics = node.require("SpeedActionDynamics")
        shape = self.scope.text(dynamics, "dynamicsShape")
        if shape != "step":
            raise dynamics.error(f"dynamicsShape {shape!r}: only step is supported in Init")
        target = node.require("SpeedActionTarget").only_child({"AbsoluteTargetSpeed"})
        return self.scope.number(target, "value")

    def read(self) -> ScenarioSpec:
        """Entities, Init, Stories, then the ego/target/obstruction split of the result."""
        entities = self.entities()
        storyboard = self.root.require("Storyboard")
        storyboard.check_children({"Init", "Story", "StopTrigger"})
        init = self.init(storyboard, entities)
        story = read_stories(storyboard, self.scope, self.catalogs, self.ctx, init.paths)
        ego_name, target_name = self._movers(init, story.sync.master if story.sync else None)
        if story.sync is not None and story.sync.entity != target_name:
            raise entities[story.sync.entity][1].error("the synchronised entity must be the target")
        for name in (ego_name, target_name):
            if name in story.deleted:
                raise entities[name][1].error(f"{name} is deleted by a DeleteEntityAction")
        obstructions = []
        for name, (size, obj) in entities.items():
            if name in init.paths:
                continue
            if name not in init.teleports:
                raise obj.error(f"entity {name!r} has no TeleportAction or trajectory in Init")
            if name not in story.deleted:
                obstructions.append(StaticObject(name, size, init.teleports[name].placement()))
        ignored = init.ignored + story.ignored
        network = self.root.find("RoadNetwork")
        if network is not None and network.find("SceneGraphFile") is not None:
            ignored.insert(0, "SceneGraphFile (visual only)")
        variables = self.root.find("VariableDeclarations")
        if variables is not None:
            names = ", ".join(v.attrib.get("name", "?") for v in variables.children)
            ignored.insert(0, f"VariableDeclarations ({names})")
        return ScenarioSpec(
            source=str(self.path),
            parameters=self.scope.values,
            ego=self._mover(ego_name, entities[ego_name][0], init),
            target=self._mover(target_name, entities[target_name][0], init),
            sync=story.sync,
            obstructions=tuple(obstructions),
            deleted=tuple(story.deleted),
            lane_width_m=init.paths[ego_name].origin.lane_width_m,
            triggers=tuple(story.triggers),
            ignored=tuple(ignored),
        )

    def _movers(self, init: _Init, sync_master: str | None) -> tuple[str, str]:
        """(ego, target): the ego is "Ego" (else the sync master), the target the other mover."""
        movers = list(init.paths)
        storyboard = self.root.require("Storyboard")
        if len(movers) != 2:
            raise storyboard.error(
                f"expected exactly two entities following trajectories, got {len(movers)}"
                f" ({', '.join(movers) or 'none'})"
            )
        ego = "Ego" if "Ego" in movers else sync_master
        if ego not in movers:
            raise storyboard.error(
                f"no ego: no entity 'Ego' and no SynchronizeAction master among {movers}"
            )
        target = movers[1] if movers[0] == ego else movers[0]
        return ego, target

    @staticmethod
    def _mover(name: str, size: BoxSize, init: _Init) -> Mover:
        return Mover(
            name=name,
            size=size,
            path_origin=init.paths[name].origin.placement(),
            initial_s_m=init.initial_s[name],
            initial_speed_mps=init.speeds.get(name),
        )


def _bounding_box(vehicle: Node, scope: Scope) -> BoxSize:
    """A Vehicle's BoundingBox (its name and vehicleCategory must be present)."""
    scope.text(vehicle, "name")
    scope.text(vehicle, "vehicleCategory")
    box = vehicle.require("BoundingBox")
    center, dimensions = box.require("Center"), box.require("Dimensions")
    return BoxSize(
        length_m=scope.number(dimensions, "length"),
        width_m=scope.number(dimensions, "width"),
        height_m=scope.number(dimensions, "height"),
        center_x_m=scope.number(center, "x"),
        center_y_m=scope.number(center, "y"),
    )


def read_scenario(path: str | Path, overrides: Mapping[str, str] = _NO_OVERRIDES) -> ScenarioSpec:
    """Read the OpenSCENARIO file ``path`` with parameter ``overrides`` (name -> value text).

    Raises :class:`~.tree.XoscError` (``FILE:LINE: element: problem``) for anything outside the
    supported subset, an unknown override, or a violated parameter constraint.
    """
    return _Reader(Path(path), overrides).read()
