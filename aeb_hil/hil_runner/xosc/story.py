"""The Storyboard's Stories: the SynchronizeAction, DeleteEntityActions, and what is ignored.

The reader keeps what fixes the geometry and timing of a crossing scenario: one
SynchronizeAction (converted into distances along the two movers' paths) and the
DeleteEntityActions whose start trigger tests only parameters (decided at load). Triggers of
every Act and Event are described; VariableActions and EnvironmentActions, which only feed an
assessment tool or the rendering, are listed as ignored. Any other action is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from aeb_hil.hil_runner.xosc.catalogs import Catalogs
from aeb_hil.hil_runner.xosc.parameters import Scope
from aeb_hil.hil_runner.xosc.positions import (
    STRAIGHT_TOLERANCE_M,
    PositionContext,
    StraightPath,
    position,
)
from aeb_hil.hil_runner.xosc.spec import Synchronization
from aeb_hil.hil_runner.xosc.tree import Node
from aeb_hil.hil_runner.xosc.triggers import read_trigger


@dataclass(slots=True)
class StoryResult:
    """What the Stories contribute to the scenario."""

    triggers: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    deleted: list[str] = field(default_factory=list)
    sync: Synchronization | None = None


def environment(node: Node, scope: Scope, catalogs: Catalogs, where: str) -> str:
    """Check an EnvironmentAction (resolving its catalog entry) and say what is ignored."""
    source = node.only_child({"CatalogReference", "Environment"})
    if source.tag == "CatalogReference":
        entry = catalogs.entry("EnvironmentCatalog", source, scope, frozenset({"Environment"}))
        return f"EnvironmentAction {entry.label} ({where})"
    return f"EnvironmentAction {source.attrib.get('name', '?')} ({where})"


@dataclass(slots=True)
class _Story:
    catalogs: Catalogs
    ctx: PositionContext
    paths: Mapping[str, StraightPath]
    result: StoryResult = field(default_factory=StoryResult)

    def act(self, act: Node, scope: Scope) -> None:
        act.check_children({"ManeuverGroup", "StartTrigger", "StopTrigger"})
        name = f"Act {act.attrib.get('name', '?')}"
        enabled = True
        for trigger_node in act.findall("StartTrigger") + act.findall("StopTrigger"):
            trigger = read_trigger(trigger_node, scope, name)
            self.result.triggers.append(trigger.description)
            if trigger_node.tag == "StartTrigger" and trigger.decided is False:
                enabled = False
        for group in act.findall("ManeuverGroup"):
            self.maneuver_group(group, scope, enabled)

    def maneuver_group(self, group: Node, scope: Scope, enabled: bool) -> None:
        group.check_children({"Actors", "CatalogReference", "Maneuver"})
        actors = group.require("Actors")
        actors.check_children({"EntityRef"})
        names = [scope.text(e, "entityRef") for e in actors.children]
        for child in group.children:
            if child.tag == "CatalogReference":
                kinds = frozenset({"Maneuver"})
                entry = self.catalogs.entry("ManeuverCatalog", child, scope, kinds)
                self.maneuver(entry.node, entry.scope, names, enabled)
            elif child.tag == "Maneuver":
                if child.find("ParameterDeclarations") is not None:
                    raise child.error(
                        "ParameterDeclarations in an inline Maneuver are not supported"
                    )
                self.maneuver(child, scope, names, enabled)

    def maneuver(self, maneuver: Node, scope: Scope, actors: list[str], enabled: bool) -> None:
        maneuver.check_children({"ParameterDeclarations", "Event"})
        for event in maneuver.findall("Event"):
            event.check_children({"Action", "StartTrigger"})
            owner = f"Event {event.attrib.get('name', '?')}"
            start = event.find("StartTrigger")
            decided: bool | None = None  # without a StartTrigger an Event starts with its Act
            if start is not None:
                trigger = read_trigger(start, scope, owner)
                self.result.triggers.append(trigger.description)
                decided = trigger.decided
            fires = enabled and decided is not False
            for action in event.findall("Action"):
                kind = action.only_child({"GlobalAction", "PrivateAction"})
                if kind.tag == "GlobalAction":
                    self.global_action(kind, scope, owner, decided, fires)
                elif fires:
                    sync = kind.only_child({"SynchronizeAction"})
                    self.synchronize(sync, scope, actors)

    def global_action(
        self, node: Node, scope: Scope, owner: str, decided: bool | None, fires: bool
    ) -> None:
        action = node.only_child({"EnvironmentAction", "EntityAction", "VariableAction"})
        if action.tag == "EnvironmentAction":
            self.result.ignored.append(environment(action, scope, self.catalogs, owner))
        elif action.tag == "VariableAction":
            variable = scope.text(action, "variableRef")
            self.result.ignored.append(f"VariableAction {variable} ({owner})")
        else:
            action.only_child({"DeleteEntityAction"})
            entity = scope.text(action, "entityRef")
            if decided is None:
                raise action.error(
                    "DeleteEntityAction is supported only under a start trigger made of "
                    "ParameterConditions (decided when the scenario is read)"
                )
            if fires and entity not in self.result.deleted:
                self.result.deleted.append(entity)

    def synchronize(self, node: Node, scope: Scope, actors: list[str]) -> None:
        node.check_children({"TargetPositionMaster", "TargetPosition", "FinalSpeed"})
        if self.result.sync is not None:
            raise node.error("only one SynchronizeAction is supported")
        if len(actors) != 1:
            raise node.error(f"SynchronizeAction needs exactly one actor, got {len(actors)}")
        entity, master = actors[0], scope.text(node, "masterEntityRef")
        master_s = self.along(master, node.require("TargetPositionMaster"), scope)
        entity_s = self.along(entity, node.require("TargetPosition"), scope)
        final = node.find("FinalSpeed")
        if final is None:
            raise node.error("a SynchronizeAction without FinalSpeed is not supported")
        speed = final.only_child({"AbsoluteSpeed"})
        speed.check_children({"TargetTimeSteadyState"})
        steady = speed.find("TargetTimeSteadyState")
        self.result.sync = Synchronization(
            entity=entity,
            master=master,
            entity_sync_s_m=entity_s,
            master_sync_s_m=master_s,
            final_speed_mps=scope.number(speed, "value"),
            steady_state_s=None if steady is None else scope.number(steady, "time"),
        )

    def along(self, entity: str, container: Node, scope: Scope) -> float:
        """The distance along ``entity``'s own path of the position inside ``container``."""
        path = self.paths.get(entity)
        if path is None:
            raise container.error(f"entity {entity!r} does not follow a trajectory")
        s, lateral = path.project(position(container, scope, self.ctx))
        if abs(lateral) > STRAIGHT_TOLERANCE_M:
            raise container.error(f"position is {abs(lateral):.3f} m off the path of {entity}")
        return s


def read_stories(
    storyboard: Node,
    scope: Scope,
    catalogs: Catalogs,
    ctx: PositionContext,
    paths: Mapping[str, StraightPath],
) -> StoryResult:
    """Read every Story and the Storyboard's StopTrigger (Init is read by the caller)."""
    story = _Story(catalogs, ctx, paths)
    for node in storyboard.findall("Story"):
        node.check_children({"Act"})
        for act in node.children:
            story.act(act, scope)
    stop = storyboard.find("StopTrigger")
    if stop is not None:
        story.result.triggers.append(read_trigger(stop, scope, "Storyboard").description)
    return story.result
