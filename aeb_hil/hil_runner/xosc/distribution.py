"""ParameterValueDistribution files: a scenario file and the parameter sets to run it with.

Only the deterministic kinds Vector's NCAP variation files use are read: a
DeterministicSingleParameterDistribution with a DistributionSet (listed values) or a
DistributionRange (``lowerLimit``, ``lowerLimit + stepWidth``, ... up to ``upperLimit``), and a
DeterministicMultiParameterDistribution with a ValueSetDistribution (parameter sets that vary
together). The distributions are independent: the result is their cartesian product, the first
distribution in the file varying slowest.
"""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

from aeb_hil.hil_runner.xosc.reader import open_root
from aeb_hil.hil_runner.xosc.tree import Node

#: a value within this fraction of a step of upperLimit still belongs to a range
_RANGE_SLACK = 1e-9


def is_distribution(path: str | Path) -> bool:
    """Whether the OpenSCENARIO file ``path`` is a ParameterValueDistribution."""
    return open_root(Path(path)).find("ParameterValueDistribution") is not None


def read_distribution(path: str | Path) -> tuple[Path, list[dict[str, str]]]:
    """The scenario file (relative to ``path``) and the expanded parameter sets, in order."""
    path = Path(path)
    root = open_root(path)
    root.check_children({"FileHeader", "ParameterValueDistribution"})
    pvd = root.require("ParameterValueDistribution")
    pvd.check_children({"ScenarioFile", "Deterministic"})
    scenario_file = pvd.require("ScenarioFile")
    if "filepath" not in scenario_file.attrib:
        raise scenario_file.error("missing attribute 'filepath'")
    scenario = Path(os.path.normpath(path.parent / scenario_file.attrib["filepath"]))
    if not scenario.is_file():
        raise scenario_file.error(f"scenario file {scenario} does not exist")
    deterministic = pvd.require("Deterministic")
    deterministic.check_children(
        {"DeterministicSingleParameterDistribution", "DeterministicMultiParameterDistribution"}
    )
    axes: list[list[dict[str, str]]] = []
    seen: set[str] = set()
    for node in deterministic.children:
        axis = (
            _single(node)
            if node.tag == "DeterministicSingleParameterDistribution"
            else _multi(node)
        )
        names = set(axis[0])
        if names & seen:
            raise node.error(f"parameter(s) {', '.join(sorted(names & seen))} distributed twice")
        seen |= names
        axes.append(axis)
    cells = [
        {k: v for part in combo for k, v in part.items()} for combo in itertools.product(*axes)
    ]
    return scenario, cells


def _attr(node: Node, name: str) -> str:
    if name not in node.attrib:
        raise node.error(f"missing attribute {name!r}")
    return node.attrib[name]


def _number(node: Node, name: str) -> float:
    text = _attr(node, name)
    try:
        value = float(text)
    except ValueError:
        raise node.error(f"{name}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise node.error(f"{name}={text!r} is not finite")
    return value


def _single(node: Node) -> list[dict[str, str]]:
    name = _attr(node, "parameterName")
    kind = node.only_child({"DistributionSet", "DistributionRange"})
    if kind.tag == "DistributionSet":
        kind.check_children({"Element"})
        values = [_attr(e, "value") for e in kind.children]
    else:
        kind.check_children({"Range"})
        values = _range(kind, kind.require("Range"))
    if not values:
        raise kind.error(f"no values for parameter {name}")
    return [{name: v} for v in values]


def _range(node: Node, limits: Node) -> list[str]:
    step = _number(node, "stepWidth")
    lower, upper = _number(limits, "lowerLimit"), _number(limits, "upperLimit")
    if step <= 0:
        raise node.error(f"stepWidth {step:g} must be positive")
    if upper < lower:
        raise limits.error(f"upperLimit {upper:g} is below lowerLimit {lower:g}")
    count = math.floor((upper - lower) / step + _RANGE_SLACK) + 1
    return [f"{lower + i * step:.12g}" for i in range(count)]


def _multi(node: Node) -> list[dict[str, str]]:
    value_sets = node.only_child({"ValueSetDistribution"})
    value_sets.check_children({"ParameterValueSet"})
    cells: list[dict[str, str]] = []
    for value_set in value_sets.children:
        value_set.check_children({"ParameterAssignment"})
        cell = {_attr(a, "parameterRef"): _attr(a, "value") for a in value_set.children}
        if cells and set(cell) != set(cells[0]):
            raise value_set.error("every ParameterValueSet must assign the same parameters")
        cells.append(cell)
    if not cells:
        raise value_sets.error("no ParameterValueSet")
    return cells
