"""Start and stop triggers: described for the report, and ParameterConditions decided at load.

A trigger is an OR of ConditionGroups, each an AND of Conditions. The reader does not run a
simulation, so it only describes run-time conditions (simulation time, collision, standstill,
travelled distance, speed, variables). A trigger made only of ParameterConditions, however,
depends on nothing but the parameters: it is decided when the scenario is read.
"""

from __future__ import annotations

from dataclasses import dataclass

from aeb_hil.hil_runner.xosc.expressions import ExpressionError
from aeb_hil.hil_runner.xosc.parameters import Scope, compare, format_value
from aeb_hil.hil_runner.xosc.tree import Node

_VALUE_CONDITIONS = frozenset(
    {"ParameterCondition", "SimulationTimeCondition", "VariableCondition"}
)
_ENTITY_CONDITIONS = frozenset(
    {"CollisionCondition", "StandStillCondition", "TraveledDistanceCondition", "SpeedCondition"}
)


@dataclass(frozen=True, slots=True)
class Trigger:
    """A trigger read: its description and, when it only tests parameters, its outcome."""

    description: str
    decided: bool | None  # None when it depends on the run (any non-parameter condition)


def read_trigger(node: Node, scope: Scope, owner: str) -> Trigger:
    """Read a StartTrigger/StopTrigger element belonging to ``owner`` (e.g. ``Event X``)."""
    node.check_children({"ConditionGroup"})
    groups: list[str] = []
    outcomes: list[bool | None] = []
    for group in node.children:
        group.check_children({"Condition"})
        if not group.children:
            raise group.error("empty ConditionGroup")
        texts, results = zip(*(_condition(c, scope) for c in group.children), strict=True)
        groups.append(" AND ".join(texts))
        outcomes.append(None if None in results else all(results))
    decided = None if not outcomes or None in outcomes else any(outcomes)
    body = " OR ".join(f"({g})" if len(node.children) > 1 else g for g in groups) or "never"
    verdict = "" if decided is None else f" -> {format_value(decided)}"
    return Trigger(f"{owner} {node.tag}: {body}{verdict}", decided)


def _condition(node: Node, scope: Scope) -> tuple[str, bool | None]:
    kind = node.only_child({"ByValueCondition", "ByEntityCondition"})
    if kind.tag == "ByValueCondition":
        text, result = _value_condition(kind.only_child(_VALUE_CONDITIONS), scope)
    else:
        text, result = _entity_condition(kind, scope), None
    extras = []
    delay = scope.number(node, "delay", 0.0)
    if delay:
        extras.append(f"delay {delay:g} s")
    edge = node.attrib.get("conditionEdge", "none")
    if edge != "none":
        extras.append(f"edge {edge}")
    name = node.attrib.get("name", "?")
    return f"{name}: {text}" + (f" [{', '.join(extras)}]" if extras else ""), result


def _value_condition(node: Node, scope: Scope) -> tuple[str, bool | None]:
    rule = scope.text(node, "rule")
    if node.tag == "SimulationTimeCondition":
        return f"simulation time {rule} {scope.number(node, 'value'):g} s", None
    if node.tag == "VariableCondition":
        variable = scope.text(node, "variableRef")
        return f"variable {variable} {rule} {scope.text(node, 'value')}", None
    name = scope.text(node, "parameterRef")
    try:
        actual = scope.lookup(name)
        result = compare(actual, rule, scope.value(node, "value"))
    except ExpressionError as exc:
        raise node.error(str(exc), f"ParameterCondition {name}") from exc
    bound = scope.text(node, "value")
    return f"parameter {name} {rule} {bound} ({name} = {format_value(actual)})", result


def _entity_condition(node: Node, scope: Scope) -> str:
    node.check_children({"TriggeringEntities", "EntityCondition"})
    triggering = node.require("TriggeringEntities")
    triggering.check_children({"EntityRef"})
    names = [scope.text(e, "entityRef") for e in triggering.children]
    rule = triggering.attrib.get("triggeringEntitiesRule", "any")
    who = names[0] if len(names) == 1 else f"{rule} of {', '.join(names)}"
    condition = node.require("EntityCondition").only_child(_ENTITY_CONDITIONS)
    if condition.tag == "CollisionCondition":
        other = condition.only_child({"EntityRef"})
        return f"{who} collides with {scope.text(other, 'entityRef')}"
    if condition.tag == "StandStillCondition":
        return f"{who} at standstill for {scope.number(condition, 'duration'):g} s"
    if condition.tag == "TraveledDistanceCondition":
        return f"{who} travelled {scope.number(condition, 'value'):.3f} m"
    rule = scope.text(condition, "rule")
    return f"{who} speed {rule} {scope.number(condition, 'value'):.3f} m/s"
