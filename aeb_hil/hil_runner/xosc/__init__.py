"""A reader for the subset of ASAM OpenSCENARIO 1.x that Vector's Euro NCAP 2026 scenarios use.

It turns a crossing scenario (CCCscp) into pure data: two movers on straight trajectories, their
synchronisation, the static obstructions that remain, and what was read but ignored. It imports
nothing from the plant; docs/openscenario.md says what it supports and what it refuses.
"""

from __future__ import annotations

from aeb_hil.hil_runner.xosc.distribution import is_distribution, read_distribution
from aeb_hil.hil_runner.xosc.reader import read_scenario
from aeb_hil.hil_runner.xosc.spec import (
    BoxSize,
    Mover,
    Placement,
    ScenarioSpec,
    StaticObject,
    Synchronization,
)
from aeb_hil.hil_runner.xosc.tree import XoscError

__all__ = [
    "BoxSize",
    "Mover",
    "Placement",
    "ScenarioSpec",
    "StaticObject",
    "Synchronization",
    "XoscError",
    "is_distribution",
    "read_distribution",
    "read_scenario",
]
