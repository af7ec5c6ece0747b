"""What one closed-loop run is: the scenario the runner hands to the plant and the ECU."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

SYSTEMS = ("none", "radar", "type-a", "type-b")
FIELDS = ("open", "obstructed")
MODES = ("inprocess", "lockstep", "realtime")
GNSS_MODES = ("rtk", "standalone")
# the target's motion: a collision course, or a nuisance case that must never make the AEB brake
VARIANTS = ("collision", "ahead", "behind", "parallel", "stops", "away")
RADARS = ("front", "left", "right")
MAX_KPH = 200.0


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run. Speeds in km/h as the CLI and the result JSON give them; SI inside the nodes."""

    system: str = "radar"
    field: str = "open"
    mu: float = 0.85
    mu_map: float | None = None  # active-map friction; None = the true mu
    ego_kph: float = 60.0
    target_kph: float = 60.0
    latency_ms: float = 10.0
    loss: float = 0.0
    seed: int = 0
    mode: str = "inprocess"
    gnss_mode: str = "rtk"
    max_duration_s: float = 30.0
    variant: str = "collision"
    offset_s: float = 1.5  # ahead/behind: how much earlier/later the target crosses
    gnss_outage_s: float | None = None  # GNSS (ego and V2V) silent from this time on
    radar_dropout: str | None = None  # this radar sends nothing
    label: str = ""  # free text carried into the result (e.g. the fault of a faults sweep)

    def __post_init__(self) -> None:
        _choice("system", self.system, SYSTEMS)
        _choice("field", self.field, FIELDS)
        _choice("mode", self.mode, MODES)
        _choice("gnss_mode", self.gnss_mode, GNSS_MODES)
        _choice("variant", self.variant, VARIANTS)
        _in_range("offset_s", self.offset_s, 0.0, 10.0)
        if self.gnss_outage_s is not None:
            _in_range("gnss_outage_s", self.gnss_outage_s, 0.0, 600.0)
        if self.radar_dropout is not None:
            _choice("radar_dropout", self.radar_dropout, RADARS)
        _in_range("mu", self.mu, 0.0, 1.5, low_open=True)
        if self.mu_map is not None:
            _in_range("mu_map", self.mu_map, 0.0, 1.5, low_open=True)
        _in_range("ego_kph", self.ego_kph, 0.0, MAX_KPH, low_open=True)
        _in_range("target_kph", self.target_kph, 0.0, MAX_KPH, low_open=True)
        _in_range("latency_ms", self.latency_ms, 0.0, 1000.0)
        _in_range("loss", self.loss, 0.0, 1.0)
        _in_range("max_duration_s", self.max_duration_s, 0.0, 600.0, low_open=True)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be a non-negative integer, got {self.seed!r}")

    @property
    def effective_mu_map(self) -> float:
        return self.mu if self.mu_map is None else self.mu_map

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"scenario: unknown keys {sorted(unknown)}")
        return cls(**data)


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(allowed)}")


def _in_range(name: str, value: float, lo: float, hi: float, *, low_open: bool = False) -> None:
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (value > lo if low_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}: {value!r} outside {bracket}{lo:g}, {hi:g}]")
