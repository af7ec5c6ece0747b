"""The plant's configuration for one run (SI units): what ``aeb-plant --config JSON`` reads.

This is the plant's own input contract; the runner builds it from its scenario
(:meth:`aeb_hil.hil_runner.scenario.Scenario.plant_config`). Physical ranges are validated here
and in the world it builds (:class:`aeb_hil.plant.world.ScenarioParams`), once.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from dataclasses import field as dataclass_field
from enum import StrEnum
from typing import Any

from aeb_hil.plant import vehicle
from aeb_hil.plant.world import DEFAULT_LEAD_TIME_S, Field, ScenarioParams
from aeb_hil.units import kph_to_mps

RUN_ID_MAX = 0xFFFF  # HIL_Tick.RunId is 16 bits
MU_MAX = 1.5  # DBC range of V2X_FrictionMap.MuPotential; no road has more
DEFAULT_SPEED_MPS = kph_to_mps(60.0)


class Variant(StrEnum):
    """The target's motion: a collision course, or a nuisance case that must never brake."""

    COLLISION = "collision"
    AHEAD = "ahead"  # crosses offset_s (post-encroachment time) before the ego arrives
    BEHIND = "behind"  # crosses offset_s after the ego has left
    PARALLEL = "parallel"  # oncoming on the ego road's other lane
    STOPS = "stops"  # brakes to stand 3 m before the ego's lane
    AWAY = "away"  # beyond the conflict point, driving away from it


class Radar(StrEnum):
    FRONT = "front"
    LEFT = "left"
    RIGHT = "right"


class GnssModeName(StrEnum):
    RTK = "rtk"
    STANDALONE = "standalone"
    STANDALONE_PAPER = "standalone-paper"


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Everything the plant needs for one run (SI units)."""

    ego_speed_mps: float = DEFAULT_SPEED_MPS
    target_speed_mps: float = DEFAULT_SPEED_MPS
    field: str = "open"
    mu: float = 0.85  # true road friction
    mu_map: float = 0.85  # friction of the active map (V2X_FrictionMap)
    latency_s: float = 0.010  # 5G link
    jitter_s: float = 0.0
    loss: float = 0.0
    seed: int = 0
    gnss_mode: str = "rtk"
    max_duration_s: float = 30.0
    command_timeout_cycles: float = 3.0  # AEB_BrakeRequest older than this many periods: unused
    vehicle: vehicle.VehicleParams = dataclass_field(default_factory=vehicle.VehicleParams)
    building_corner_x_m: float | None = None  # None: the calibrated corner of plant.world
    building_corner_y_m: float | None = None
    v2x_key: bytes | None = dataclass_field(default=None, repr=False)  # SecOC key of the gateway
    variant: str = "collision"
    offset_s: float = 1.5  # ahead/behind: post-encroachment time
    gnss_outage_s: float | None = None  # GNSS (ego and V2V) silent from this time on
    radar_dropout: str | None = None  # this radar sends nothing
    run_id: int = 0  # HIL_Tick.RunId of this run (lockstep): answers must carry it
    lead_time_s: float = DEFAULT_LEAD_TIME_S  # time to the nominal impact at the start

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and 0.0 < self.mu <= MU_MAX):
            raise ValueError(f"mu: {self.mu!r} outside (0, {MU_MAX:g}]")
        if not (math.isfinite(self.mu_map) and 0.0 <= self.mu_map <= MU_MAX):
            raise ValueError(f"mu_map: {self.mu_map!r} outside [0, {MU_MAX:g}]")
        _choice("field", self.field, ("open", "obstructed"))
        _choice("variant", self.variant, tuple(Variant))
        _choice("gnss_mode", self.gnss_mode, tuple(GnssModeName))
        if self.radar_dropout is not None:
            _choice("radar_dropout", self.radar_dropout, tuple(Radar))
        for name in ("latency_s", "jitter_s", "offset_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: {value!r} must be finite and >= 0")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: {self.loss!r} outside [0, 1]")
        if not (math.isfinite(self.max_duration_s) and self.max_duration_s > 0.0):
            raise ValueError(f"max_duration_s: {self.max_duration_s!r} must be > 0")
        if self.gnss_outage_s is not None and not (
            math.isfinite(self.gnss_outage_s) and self.gnss_outage_s >= 0.0
        ):
            raise ValueError(f"gnss_outage_s: {self.gnss_outage_s!r} must be >= 0")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be a non-negative integer, got {self.seed!r}")
        if not (isinstance(self.run_id, int) and 0 <= self.run_id <= RUN_ID_MAX):
            raise ValueError(
                f"run_id: must be an integer in [0, {RUN_ID_MAX}], got {self.run_id!r}"
            )
        self.world()  # speeds and geometry: validated by the world they make

    def world(self) -> ScenarioParams:
        """The intersection of this run (raises ValueError naming the field that is wrong)."""
        vp = self.vehicle
        corner: dict[str, float] = {}
        if self.building_corner_x_m is not None:
            corner["building_corner_x_m"] = self.building_corner_x_m
        if self.building_corner_y_m is not None:
            corner["building_corner_y_m"] = self.building_corner_y_m
        return ScenarioParams(
            ego_speed_mps=self.ego_speed_mps,
            target_speed_mps=self.target_speed_mps,
            field=Field(self.field),
            lead_time_s=self.lead_time_s,
            ego_length_m=vp.length_m,
            ego_width_m=vp.width_m,
            target_length_m=vp.length_m,
            target_width_m=vp.width_m,
            **corner,
        )

    # --- JSON (the plant's command line) ------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields; the key never (it is configuration: $AEB_HIL_V2X_KEY)."""
        data = asdict(self)
        data.pop("v2x_key")
        if self.vehicle == vehicle.VehicleParams():
            data.pop("vehicle")
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], v2x_key: bytes | None = None) -> PlantConfig:
        names = {f.name for f in fields(cls)} - {"v2x_key"}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"plant config: unknown keys {sorted(unknown)}")
        values = dict(data)
        if "vehicle" in values:
            values["vehicle"] = vehicle.VehicleParams(**values["vehicle"])
        return cls(**values, v2x_key=v2x_key)

    @classmethod
    def from_json(cls, text: str, v2x_key: bytes | None = None) -> PlantConfig:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"plant config: not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError("plant config: a JSON object is required")
        return cls.from_dict(data, v2x_key)


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(allowed)}")
