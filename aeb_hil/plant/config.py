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
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.world import DEFAULT_LEAD_TIME_S, LANE_WIDTH_M, Field, ScenarioParams, Side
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
    # --- the world beyond the paper's intersection (aeb_hil.plant.world.ScenarioParams) ------
    target_from: str = "right"  # the side of the ego the target arrives from
    impact_fraction: float = 0.5  # contact point on the target's side, share of its length
    lane_width_m: float = LANE_WIDTH_M
    ego_length_m: float | None = None  # None: vehicle.length_m / width_m
    ego_width_m: float | None = None
    target_length_m: float | None = None  # None: the same size as the ego
    target_width_m: float | None = None
    # static boxes, global frame: (centre x, centre y, heading, length, width) in m, m, rad, m, m
    obstructions: tuple[tuple[float, float, float, float, float], ...] = ()
    target_steady_s: float | None = None  # the target's speed profile (world.target_profile)
    target_start_share: float = 1.0
    crossing_angle_rad: float = 0.5 * math.pi  # the target's heading (from the right)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and 0.0 < self.mu <= MU_MAX):
            raise ValueError(f"mu: {self.mu!r} outside (0, {MU_MAX:g}]")
        if not (math.isfinite(self.mu_map) and 0.0 <= self.mu_map <= MU_MAX):
            raise ValueError(f"mu_map: {self.mu_map!r} outside [0, {MU_MAX:g}]")
        _choice("field", self.field, ("open", "obstructed"))
        _choice("target_from", self.target_from, tuple(Side))
        boxes = tuple(_box_tuple(i, box) for i, box in enumerate(self.obstructions))
        object.__setattr__(self, "obstructions", boxes)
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
        if self.variant != Variant.COLLISION and self.target_steady_s is not None:
            raise ValueError(
                f"target_steady_s: the nuisance variant {self.variant!r} drives at constant "
                "speed; a target speed profile is only for the collision course"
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
        ego_length = vp.length_m if self.ego_length_m is None else self.ego_length_m
        ego_width = vp.width_m if self.ego_width_m is None else self.ego_width_m
        return ScenarioParams(
            ego_speed_mps=self.ego_speed_mps,
            target_speed_mps=self.target_speed_mps,
            field=Field(self.field),
            lead_time_s=self.lead_time_s,
            ego_length_m=ego_length,
            ego_width_m=ego_width,
            target_length_m=ego_length if self.target_length_m is None else self.target_length_m,
            target_width_m=ego_width if self.target_width_m is None else self.target_width_m,
            target_from=Side(self.target_from),
            impact_fraction=self.impact_fraction,
            lane_width_m=self.lane_width_m,
            obstructions=tuple(Pose(*box) for box in self.obstructions),
            target_steady_s=self.target_steady_s,
            target_start_share=self.target_start_share,
            crossing_angle_rad=self.crossing_angle_rad,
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


def _box_tuple(index: int, box: object) -> tuple[float, float, float, float, float]:
    """One obstruction as (x, y, heading, length, width); JSON gives it as a list."""
    try:
        values = tuple(float(v) for v in box)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        values = ()
    if len(values) != 5:
        raise ValueError(
            f"obstructions[{index}]: must be [x_m, y_m, heading_rad, length_m, width_m], "
            f"got {box!r}"
        )
    return values  # type: ignore[return-value]


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(allowed)}")
