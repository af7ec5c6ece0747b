"""What one closed-loop run is: the scenario the runner hands to the plant and the ECU.

Speeds in km/h and latency in ms, as the CLI and the result JSON give them. The plant's
physical ranges (speeds, friction, geometry) are validated once, by the plant's own
configuration (:class:`aeb_hil.plant.config.PlantConfig` and the world it builds); a scenario
reports a violation under its own field name.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from aeb_hil.dbc.enums import SYSTEM_NAMES
from aeb_hil.hil_runner import ncap
from aeb_hil.plant.config import GnssModeName, PlantConfig, Radar, Variant
from aeb_hil.plant.world import DEFAULT_LEAD_TIME_S, Field
from aeb_hil.units import kph_to_mps

SYSTEMS = tuple(SYSTEM_NAMES)
FIELDS = tuple(Field)
MODES = ("inprocess", "lockstep", "realtime")
GNSS_MODES = tuple(GnssModeName)
# the target's motion: a collision course, or a nuisance case that must never make the AEB brake
VARIANTS = tuple(Variant)
RADARS = tuple(Radar)
# the world: the paper's intersection, Euro NCAP CCCscp per the protocol, or an OpenSCENARIO
# file's world (hil run --scenario FILE.xosc: its PlantConfig world keys in Scenario.world)
LAYOUTS = ("paper", "ncap-cccscp", "openscenario")
WORLD_KEYS = frozenset(
    {
        "target_from",
        "impact_fraction",
        "lane_width_m",
        "ego_length_m",
        "ego_width_m",
        "target_length_m",
        "target_width_m",
        "obstructions",
        "target_steady_s",
        "target_start_share",
        "crossing_angle_rad",
    }
)
MAX_LATENCY_MS = 1000.0
MAX_DURATION_S = 600.0
MAX_OFFSET_S = 10.0
SEED_LIMIT = 1 << 63

# plant config field -> the scenario field a user set it with
_SCENARIO_NAME = {
    "ego_speed_mps": "ego_kph",
    "target_speed_mps": "target_kph",
    "mu": "mu",
    "mu_map": "mu_map",
    "latency_s": "latency_ms",
    "loss": "loss",
    "gnss_outage_s": "gnss_outage_s",
    "offset_s": "offset_s",
    "lead_time_s": "lead_s",
}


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
    lead_s: float = DEFAULT_LEAD_TIME_S  # time to the nominal impact at the start
    gnss_outage_s: float | None = None  # GNSS (ego and V2V) silent from this time on
    radar_dropout: str | None = None  # this radar sends nothing
    label: str = ""  # free text carried into the result (e.g. the fault of a faults sweep)
    layout: str = "paper"  # LAYOUTS
    impact_side: str | None = None  # ncap-cccscp: farside or nearside
    world: dict[str, Any] | None = None  # openscenario: the file's world (WORLD_KEYS)

    def __post_init__(self) -> None:
        _choice("system", self.system, SYSTEMS)
        _choice("field", self.field, FIELDS)
        _choice("mode", self.mode, MODES)
        _choice("gnss_mode", self.gnss_mode, GNSS_MODES)
        _choice("variant", self.variant, VARIANTS)
        self._check_layout()
        if self.radar_dropout is not None:
            _choice("radar_dropout", self.radar_dropout, RADARS)
        _in_range("latency_ms", self.latency_ms, 0.0, MAX_LATENCY_MS)
        _in_range("max_duration_s", self.max_duration_s, 0.0, MAX_DURATION_S, low_open=True)
        _in_range("offset_s", self.offset_s, 0.0, MAX_OFFSET_S)
        if self.gnss_outage_s is not None:
            _in_range("gnss_outage_s", self.gnss_outage_s, 0.0, MAX_DURATION_S)
        for name in ("mu", "ego_kph", "target_kph", "loss"):
            _finite(name, getattr(self, name))
        if self.mu_map is not None:
            _finite("mu_map", self.mu_map)
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not 0 <= self.seed < SEED_LIMIT
        ):
            raise ValueError(f"seed: must be an integer in [0, 2^63), got {self.seed!r}")
        try:
            self.plant_config()
        except ValueError as exc:
            text = str(exc)
            plant_name = text.split(":")[0].split(" ")[0]
            name = _SCENARIO_NAME.get(plant_name, plant_name)
            value = getattr(self, name, None)
            raise ValueError(f"{name}: {value!r} is out of range ({text})") from None

    def _check_layout(self) -> None:
        _choice("layout", self.layout, LAYOUTS)
        if self.layout == "ncap-cccscp":
            _choice("impact_side", str(self.impact_side), ncap.SIDES)
        elif self.impact_side is not None:
            raise ValueError(f"impact_side: only for the ncap-cccscp layout, not {self.layout}")
        if (self.layout == "openscenario") != (self.world is not None):
            raise ValueError("world: given exactly when the layout is openscenario")
        if self.world is not None:
            unknown = set(self.world) - WORLD_KEYS
            if unknown:
                raise ValueError(f"world: unknown keys {sorted(unknown)}")
        if self.layout != "paper" and self.field != "open":
            raise ValueError(
                f"field: the {self.layout} layout brings its own obstructions; "
                f"the paper's building (field {self.field}) is not part of it"
            )

    @property
    def effective_mu_map(self) -> float:
        return self.mu if self.mu_map is None else self.mu_map

    def plant_config(self, v2x_key: bytes | None = None) -> PlantConfig:
        """The plant's configuration of this scenario (SI units)."""
        return PlantConfig(
            ego_speed_mps=kph_to_mps(self.ego_kph),
            target_speed_mps=kph_to_mps(self.target_kph),
            field=self.field,
            mu=self.mu,
            mu_map=self.effective_mu_map,
            latency_s=self.latency_ms / 1000.0,
            loss=self.loss,
            seed=self.seed,
            gnss_mode=self.gnss_mode,
            max_duration_s=self.max_duration_s,
            v2x_key=v2x_key,
            variant=self.variant,
            offset_s=self.offset_s,
            gnss_outage_s=self.gnss_outage_s,
            radar_dropout=self.radar_dropout,
            lead_time_s=self.lead_s,
            **self.world_config(),
        )

    def world_config(self) -> dict[str, Any]:
        """The world of a non-paper layout, as PlantConfig keys (empty for the paper's)."""
        if self.layout == "ncap-cccscp":
            return ncap.cccscp_world(self.ego_kph, self.target_kph, str(self.impact_side))
        if self.layout == "openscenario" and self.world is not None:
            return dict(self.world)  # PlantConfig takes the boxes as JSON lists
        return {}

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


def _finite(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not a finite number")


def _in_range(name: str, value: float, lo: float, hi: float, *, low_open: bool = False) -> None:
    _finite(name, value)
    if not ((value > lo if low_open else value >= lo) and value <= hi):
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}: {value!r} outside {bracket}{lo:g}, {hi:g}]")
