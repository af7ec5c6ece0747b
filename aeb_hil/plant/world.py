"""The intersection as a world of boxes: scenario parameters, initial poses, the static
obstructions (the paper's building, parked cars), collision and clearance.

Global frame (fixed by the lead): the conflict point, where the two vehicle paths (lane
centrelines) cross, is the origin. The ego drives along +x (heading 0) from negative x. By
default the target arrives from the ego's RIGHT: its path passes through the origin with
heading equal to the crossing angle (default pi/2, i.e. driving along +y from negative y).
From the LEFT (``target_from``) the whole course is mirrored in the ego's road (y -> -y):
heading minus the crossing angle, and the paper's building with it, on the target's side.

Obstructions: the paper's building (``field`` obstructed) is one convex polygon; any number of
oriented boxes (``obstructions``: parked cars, a wall) are more. Radar occlusion
(:mod:`aeb_hil.plant.sensors`), the start checks here and the report's world plot all use
:attr:`IntersectionParams.obstacles`, the same polygons.

Default building corner (calibrated, tools/calibrate.py and docs/calibration.md): x = -3.0 m,
y = -2.0 m, i.e. 1.25 m from the edge of the target's lane (x in [-1.75, 1.75]) and 0.25 m
from the edge of the ego's lane (y in [-1.75, 1.75]): a blind corner of two narrow one-lane
streets with the wall (building, garden wall, hedge) right behind the ego's kerb. It was found
by fitting the obstructed-field result map together with the commercial logic's levels; the
visibility it gives at the paper's speeds is what sets the collision boundary of that map.

The paper's sketch (``fig:resultsob``, one grid unit per 3.5 m lane, two lanes per road, a
1.75 m pavement) would put the corner at x = -(1.5 * 3.5 + 1.75) = -7.0 m,
y = -(0.5 * 3.5 + 1.75) = -3.5 m. With that corner the target is seen so early that, with any
levels that keep the open field free of collisions, at most ~119 of the 144 obstructed cells
match (the whole ego 25-40 km/h block is avoided): the sketch is schematic, not to scale.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum

from aeb_hil.plant.geometry import (
    DEFAULT_VEHICLE_LENGTH_M,
    DEFAULT_VEHICLE_WIDTH_M,
    EPS_M,
    Polygon,
    Pose,
    Vec2,
    front_center,
    rectangle_corners,
    rectangles_overlap,
    rotate_global_to_ego,
    segment_penetration_m,
)

MAX_SPEED_MPS = 200.0 / 3.6  # brief: speeds limited to 0-200 km/h
MIN_LEAD_TIME_S = 4.0  # brief: the ego starts at least 4 s before the impact point
DEFAULT_LEAD_TIME_S = 8.0  # Euro NCAP CCCscp: initial TTC 8 s (was 5 s: Type B at 60 km/h on
# a wet road then triggered at the start, so its "braking distance" was the start distance)
MIN_CROSSING_ANGLE_RAD = math.radians(30.0)
"""Beyond 30-150 deg it is a merge, not a crossing, and the centre-of-side construction (1/sin)
degenerates. The paper's activation window (45-135 deg) lies inside, so sweeps can still probe
its boundary."""
MAX_CROSSING_ANGLE_RAD = math.radians(150.0)

LANE_WIDTH_M = 3.5  # urban lane width (paper figure: one grid unit per lane)
PAVEMENT_WIDTH_M = 1.75  # pavement between kerb and building (paper figure: half a lane)
# Calibrated corner (module docstring): 1.25 m beside the target lane, 0.25 m beside the ego lane.
DEFAULT_BUILDING_CORNER_X_M = -(0.5 * LANE_WIDTH_M + 1.25)  # -3.0 m
DEFAULT_BUILDING_CORNER_Y_M = -(0.5 * LANE_WIDTH_M + 0.25)  # -2.0 m
DEFAULT_BUILDING_EXTENT_M = 2000.0  # "extending far away": beyond every sensor range

_SWEPT_BAND_LENGTH_M = 1.0e5  # length of the rectangle standing for a vehicle's swept path


class Field(StrEnum):
    """Test field of the paper: open, or obstructed by a building on the near-right corner."""

    OPEN = "open"
    OBSTRUCTED = "obstructed"


class Side(StrEnum):
    """The side of the ego the target arrives from."""

    RIGHT = "right"
    LEFT = "left"


def _check_finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class IntersectionParams:
    """Static geometry of the intersection: field type, crossing angle, building, boxes.

    ``obstacles`` is derived: the convex occluding polygons, counter-clockwise (none for the
    open field without boxes). The building occupies the near-right quadrant (near-left for a
    target from the left, mirrored): behind the line through the corner parallel to the ego
    road (y <= by) and behind the line through the corner parallel to the target road (for
    90 deg: x <= bx), extending ``building_extent_m`` away. Each of ``obstructions`` (global
    frame, as given) adds its rectangle.
    """

    field: Field = Field.OPEN  # plain "open"/"obstructed" strings are accepted and converted
    crossing_angle_rad: float = 0.5 * math.pi
    building_corner_x_m: float = DEFAULT_BUILDING_CORNER_X_M
    building_corner_y_m: float = DEFAULT_BUILDING_CORNER_Y_M
    building_extent_m: float = DEFAULT_BUILDING_EXTENT_M
    target_from: Side = Side.RIGHT
    obstructions: tuple[Pose, ...] = ()
    obstacles: tuple[Polygon, ...] = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "field", Field(self.field))
        except ValueError:
            raise ValueError(f"field must be 'open' or 'obstructed', got {self.field!r}") from None
        try:
            object.__setattr__(self, "target_from", Side(self.target_from))
        except ValueError:
            raise ValueError(
                f"target_from must be 'right' or 'left', got {self.target_from!r}"
            ) from None
        if not all(isinstance(box, Pose) for box in self.obstructions):
            raise ValueError("obstructions must be Pose boxes (centre, heading, length, width)")
        object.__setattr__(self, "obstructions", tuple(self.obstructions))
        _check_finite(
            self,
            "crossing_angle_rad",
            "building_corner_x_m",
            "building_corner_y_m",
            "building_extent_m",
        )
        if not MIN_CROSSING_ANGLE_RAD <= self.crossing_angle_rad <= MAX_CROSSING_ANGLE_RAD:
            raise ValueError(
                "crossing_angle_rad must be within "
                f"[{MIN_CROSSING_ANGLE_RAD:.4f}, {MAX_CROSSING_ANGLE_RAD:.4f}] rad "
                f"(30-150 deg, target from the right), got {self.crossing_angle_rad!r}"
            )
        if self.building_corner_x_m >= 0.0:
            raise ValueError(f"building_corner_x_m must be < 0, got {self.building_corner_x_m!r}")
        if self.building_corner_y_m >= 0.0:
            raise ValueError(f"building_corner_y_m must be < 0, got {self.building_corner_y_m!r}")
        if self.building_extent_m <= 0.0:
            raise ValueError(f"building_extent_m must be > 0, got {self.building_extent_m!r}")
        obstacles: tuple[Polygon, ...] = ()
        if self.field is Field.OBSTRUCTED:
            building = self._building_polygon()
            if self.target_from is Side.LEFT:  # mirrored: y -> -y, and back to CCW order
                building = tuple((x, -y) for x, y in reversed(building))
            obstacles = (building,)
        obstacles += tuple(rectangle_corners(box) for box in self.obstructions)
        object.__setattr__(self, "obstacles", obstacles)

    def _building_polygon(self) -> Polygon:
        cx, cy = self.building_corner_x_m, self.building_corner_y_m
        e = self.building_extent_m
        back_x, back_y = -math.cos(self.crossing_angle_rad), -math.sin(self.crossing_angle_rad)
        along_target = (cx + e * back_x, cy + e * back_y)  # back along the target road
        along_ego = (cx - e, cy)  # back along the ego road
        far = (along_target[0] - e, along_target[1])
        return ((cx, cy), along_ego, far, along_target)  # counter-clockwise


@dataclass(frozen=True, slots=True)
class ScenarioParams:
    """One intersection run at constant approach speeds (flat, so sweeps can ``replace`` any
    field). ``intersection`` is derived from the field/angle/building fields.

    Validation raises ``ValueError`` naming the field: speeds must be in (0, 200] km/h, the lead
    time >= 4 s, the angle within 30-150 deg, and the scenario must be a proper collision
    course whose vehicles start clear of each other's swept path.
    """

    ego_speed_mps: float
    target_speed_mps: float
    field: Field = Field.OPEN
    crossing_angle_rad: float = 0.5 * math.pi
    lead_time_s: float = DEFAULT_LEAD_TIME_S
    building_corner_x_m: float = DEFAULT_BUILDING_CORNER_X_M
    building_corner_y_m: float = DEFAULT_BUILDING_CORNER_Y_M
    ego_length_m: float = DEFAULT_VEHICLE_LENGTH_M
    ego_width_m: float = DEFAULT_VEHICLE_WIDTH_M
    target_length_m: float = DEFAULT_VEHICLE_LENGTH_M
    target_width_m: float = DEFAULT_VEHICLE_WIDTH_M
    target_from: Side = Side.RIGHT
    # where the ego's front-bumper centre meets the target's near side at the nominal impact,
    # as a share of the target's length from its front: 0.5 the paper's centre of side, 0.25
    # Euro NCAP CCCscp's synchronisation point
    impact_fraction: float = 0.5
    lane_width_m: float = LANE_WIDTH_M
    obstructions: tuple[Pose, ...] = ()  # static boxes (parked cars), global frame
    # the target's speed profile (Euro NCAP's SynchronizeAction): None, constant speed from the
    # start; else it starts target_start_share of the constant-speed distance away, changes
    # speed uniformly, and holds target_speed_mps for the last target_steady_s to the impact
    target_steady_s: float | None = None
    target_start_share: float = 1.0
    intersection: IntersectionParams = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self, "ego_speed_mps", "target_speed_mps", "lead_time_s")
        for name in ("ego_speed_mps", "target_speed_mps"):
            v = getattr(self, name)
            if not 0.0 < v <= MAX_SPEED_MPS + 1e-12:
                raise ValueError(
                    f"{name} must be in (0, {MAX_SPEED_MPS:.3f}] m/s (0-200 km/h), got {v!r}"
                )
        if self.lead_time_s < MIN_LEAD_TIME_S:
            raise ValueError(
                f"lead_time_s must be >= {MIN_LEAD_TIME_S} s, got {self.lead_time_s!r}"
            )
        for name in ("ego_length_m", "ego_width_m", "target_length_m", "target_width_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        if not (math.isfinite(self.impact_fraction) and 0.0 < self.impact_fraction < 1.0):
            raise ValueError(f"impact_fraction must be in (0, 1), got {self.impact_fraction!r}")
        widest = max(self.ego_width_m, self.target_width_m)
        if not (math.isfinite(self.lane_width_m) and widest <= self.lane_width_m <= 10.0):
            raise ValueError(
                f"lane_width_m must be in [{widest:g}, 10] m (the widest vehicle fits), "
                f"got {self.lane_width_m!r}"
            )
        self._check_target_profile()
        inter = IntersectionParams(
            field=self.field,
            crossing_angle_rad=self.crossing_angle_rad,
            building_corner_x_m=self.building_corner_x_m,
            building_corner_y_m=self.building_corner_y_m,
            target_from=self.target_from,
            obstructions=self.obstructions,
        )
        object.__setattr__(self, "field", inter.field)
        object.__setattr__(self, "target_from", inter.target_from)
        object.__setattr__(self, "obstructions", inter.obstructions)
        object.__setattr__(self, "intersection", inter)
        self._check_building_clear_of_paths()
        self._check_obstructions_clear_of_paths()
        self._check_collision_course()

    @property
    def target_heading_rad(self) -> float:
        """The target's heading: the crossing angle from the right, mirrored from the left."""
        th = self.crossing_angle_rad
        return th if self.target_from is Side.RIGHT else -th

    def _check_target_profile(self) -> None:
        if self.target_steady_s is None:
            if self.target_start_share != 1.0:
                raise ValueError(
                    "target_start_share: only with target_steady_s (a constant-speed target "
                    f"starts at the full distance), got {self.target_start_share!r}"
                )
            return
        steady = self.target_steady_s
        if not (math.isfinite(steady) and 0.0 <= steady < self.lead_time_s):
            raise ValueError(
                f"target_steady_s must be in [0, lead_time_s = {self.lead_time_s:g}) s, "
                f"got {steady!r}"
            )
        if not (math.isfinite(self.target_start_share) and self.target_start_share > 0.0):
            raise ValueError(f"target_start_share must be > 0, got {self.target_start_share!r}")
        start = target_profile(self).start_speed_mps
        if start < 0.0:
            raise ValueError(
                f"target_start_share: {self.target_start_share!r} is too small: the target "
                f"would have to start at {start:.2f} m/s to make its synchronisation point"
            )

    def _check_building_clear_of_paths(self) -> None:
        if self.field is not Field.OBSTRUCTED:
            return
        if self.building_corner_y_m > -0.5 * self.ego_width_m:
            raise ValueError(
                "building_corner_y_m must leave the ego's swept path free "
                f"(< {-0.5 * self.ego_width_m} m), got {self.building_corner_y_m!r}"
            )
        nx, ny = _target_left_normal(self.crossing_angle_rad)  # in the unmirrored frame
        if (
            nx * self.building_corner_x_m + ny * self.building_corner_y_m
            < 0.5 * self.target_width_m
        ):
            raise ValueError(
                "building_corner_x_m must leave the target's swept path free, got "
                f"{self.building_corner_x_m!r}"
            )

    def _check_obstructions_clear_of_paths(self) -> None:
        """A parked box must not stand in either vehicle's swept path (it would be hit)."""
        ego_band, target_band = _swept_bands(self)
        for i, box in enumerate(self.obstructions):
            for who, band in (("ego", ego_band), ("target", target_band)):
                if rectangles_overlap(box, band):
                    raise ValueError(
                        f"obstructions[{i}]: the box at ({box.x_m:.2f}, {box.y_m:.2f}) m stands "
                        f"in the {who}'s swept path"
                    )

    def _check_collision_course(self) -> None:
        ego, target = initial_poses(self)
        ego_band, target_band = _swept_bands(self)
        if rectangles_overlap(ego, target_band):
            raise ValueError(
                "ego_speed_mps: not a proper collision course, the ego would start inside the "
                "target's path (ego_speed_mps * lead_time_s = "
                f"{self.ego_speed_mps * self.lead_time_s:.2f} m is too short)"
            )
        if rectangles_overlap(target, ego_band):
            raise ValueError(
                "target_speed_mps: not a proper collision course, the target would start inside "
                "the ego's path (target_speed_mps * lead_time_s = "
                f"{self.target_speed_mps * self.lead_time_s:.2f} m is too short)"
            )
        # The constructed course must close: at impact the ego front centre touches the
        # middle of the target's near side (checked with the exact construction below).
        ego_t, target_t = constant_speed_poses(self, self.lead_time_s)
        fx, fy = front_center(ego_t)
        nx, ny = target_near_normal(self)
        th = self.target_heading_rad
        ahead = (0.5 - self.impact_fraction) * self.target_length_m  # contact point, from centre
        side_x = target_t.x_m + 0.5 * self.target_width_m * nx + ahead * math.cos(th)
        side_y = target_t.y_m + 0.5 * self.target_width_m * ny + ahead * math.sin(th)
        if math.hypot(fx - side_x, fy - side_y) > 1e-6 * (1.0 + abs(ego.x_m)):
            raise ValueError("crossing_angle_rad: the scenario is not a collision course")


def _swept_bands(scenario: ScenarioParams) -> tuple[Pose, Pose]:
    """Long rectangles standing for the ego's and the target's swept paths."""
    ego_band = Pose(0.0, 0.0, 0.0, _SWEPT_BAND_LENGTH_M, scenario.ego_width_m)
    target_band = Pose(
        0.0, 0.0, scenario.target_heading_rad, _SWEPT_BAND_LENGTH_M, scenario.target_width_m
    )
    return ego_band, target_band


def _target_left_normal(crossing_angle_rad: float) -> Vec2:
    """Unit normal to the left of a target driving at ``crossing_angle_rad`` (from the right:
    towards the approaching ego)."""
    return (-math.sin(crossing_angle_rad), math.cos(crossing_angle_rad))


def target_near_normal(scenario: ScenarioParams) -> Vec2:
    """Unit normal of the target's side that faces the approaching ego: its left when it comes
    from the ego's right, its right when it comes from the left."""
    nx, ny = _target_left_normal(scenario.crossing_angle_rad)
    return (nx, ny) if scenario.target_from is Side.RIGHT else (nx, -ny)


@dataclass(frozen=True, slots=True)
class TargetProfile:
    """The target's speed over the lead: ``start_speed_mps`` changing uniformly by
    ``accel_mps2`` for ``ramp_s``, then the scenario's target speed (constant: ramp_s = 0)."""

    start_speed_mps: float
    accel_mps2: float
    ramp_s: float

    def travel_m(self, final_speed_mps: float, t_s: float) -> float:
        """Distance covered after ``t_s`` (no braking)."""
        ramp = min(t_s, self.ramp_s)
        along = self.start_speed_mps * ramp + 0.5 * self.accel_mps2 * ramp * ramp
        return along + final_speed_mps * max(0.0, t_s - self.ramp_s)


def target_profile(scenario: ScenarioParams) -> TargetProfile:
    """The target's speed profile of a scenario (see ``ScenarioParams.target_steady_s``).

    From ``target_start_share * v * T`` away it must arrive at the impact after the lead T,
    the last ``target_steady_s`` = T_s at v: over the ramp (T - T_s) it covers
    v (share T - T_s), so it starts at v0 = 2 v (share T - T_s) / (T - T_s) - v.
    """
    v = scenario.target_speed_mps
    if scenario.target_steady_s is None:
        return TargetProfile(v, 0.0, 0.0)
    ramp = scenario.lead_time_s - scenario.target_steady_s
    distance = v * (scenario.target_start_share * scenario.lead_time_s - scenario.target_steady_s)
    v0 = 2.0 * distance / ramp - v
    return TargetProfile(v0, (v - v0) / ramp, ramp)


def impact_front_x_m(scenario: ScenarioParams) -> float:
    """x of the ego front-bumper centre at the nominal impact: where the ego path meets the
    near edge of the target's swept path, x = -W_t / (2 sin(theta)) (= -W_t/2 at 90 deg)."""
    return -0.5 * scenario.target_width_m / math.sin(scenario.crossing_angle_rad)  # sin > 0


def initial_poses(scenario: ScenarioParams) -> tuple[Pose, Pose]:
    """Start poses (ego, target) of a side-impact collision course (Euro NCAP CCCscp).

    Construction (target from the right; from the left the target is mirrored, y -> -y): at
    t = ``lead_time_s`` the ego's front-bumper centre reaches the target's path exactly where
    the target's near (left) side has its contact point, ``impact_fraction`` of its length
    behind its front (0.5: the middle of the side, the paper):

    * target path: centre = s * (cos th, sin th); its contact point is centre +
      (W_t/2) * (-sin th, cos th) + (1/2 - f) L_t * (cos th, sin th).
    * impact (ego path y = 0): s* = -(W_t/2) cot th - (1/2 - f) L_t, ego front
      x* = -W_t / (2 sin th); for 90 deg the ego front is at x = -W_t/2.
    * start: ego front at x* - v_ego * lead_time_s (ego centre L_e/2 further back), target
      centre at s* minus its travel over the lead along its path (v_target * lead_time_s at
      constant speed; :func:`target_profile` otherwise).

    At 90 deg the first contact is exactly at ``lead_time_s`` (bumper flat against the side).
    At oblique angles one front corner of the ego touches the target's side slightly before
    the bumper centre does, so the rectangles first touch a little earlier.
    """
    th = scenario.crossing_angle_rad
    t = scenario.lead_time_s
    front_x = impact_front_x_m(scenario) - scenario.ego_speed_mps * t
    ego = Pose(
        front_x - 0.5 * scenario.ego_length_m,
        0.0,
        0.0,
        scenario.ego_length_m,
        scenario.ego_width_m,
    )
    s_impact = (
        -0.5 * scenario.target_width_m * math.cos(th) / math.sin(th)
        - (0.5 - scenario.impact_fraction) * scenario.target_length_m
    )
    s0 = s_impact - target_profile(scenario).travel_m(scenario.target_speed_mps, t)
    mirror = 1.0 if scenario.target_from is Side.RIGHT else -1.0
    target = Pose(
        s0 * math.cos(th),
        mirror * s0 * math.sin(th),
        scenario.target_heading_rad,
        scenario.target_length_m,
        scenario.target_width_m,
    )
    return ego, target


def initial_velocities(scenario: ScenarioParams) -> tuple[Vec2, Vec2]:
    """Global velocities (ego, target) at the start, m/s."""
    th = scenario.target_heading_rad
    v = target_profile(scenario).start_speed_mps
    return (scenario.ego_speed_mps, 0.0), (v * math.cos(th), v * math.sin(th))


def constant_speed_poses(scenario: ScenarioParams, t_s: float) -> tuple[Pose, Pose]:
    """Poses (ego, target) at time ``t_s`` if neither vehicle brakes (reference trajectory:
    the ego at constant speed, the target on its speed profile)."""
    ego0, target0 = initial_poses(scenario)
    th = scenario.target_heading_rad
    along = target_profile(scenario).travel_m(scenario.target_speed_mps, t_s)
    ego = dataclasses.replace(ego0, x_m=ego0.x_m + scenario.ego_speed_mps * t_s)
    target = dataclasses.replace(
        target0, x_m=target0.x_m + along * math.cos(th), y_m=target0.y_m + along * math.sin(th)
    )
    return ego, target


@dataclass(frozen=True, slots=True)
class EgoFrontDistances:
    """Signed distances along the ego heading from its front-bumper centre (positive = ahead)."""

    to_conflict_point_m: float
    to_target_path_edge_m: float  # to the near edge of the target's swept path (inf if parallel)


def ego_front_distances(ego: Pose, scenario: ScenarioParams) -> EgoFrontDistances:
    """Distances of the ego front-bumper centre to the conflict point (origin) and to the near
    edge of the target's swept path (band of width W_t around the target path), measured along
    the ego heading. Negative once the ego front has passed the point / edge."""
    fx, fy = front_center(ego)
    dx, dy = math.cos(ego.heading_rad), math.sin(ego.heading_rad)
    to_conflict = -(fx * dx + fy * dy)
    nx, ny = target_near_normal(scenario)
    rate = nx * dx + ny * dy  # d(n.F)/ds along the ego heading
    offset = nx * fx + ny * fy - 0.5 * scenario.target_width_m  # n.F - W_t/2 (> 0 before)
    to_edge = offset / -rate if abs(rate) > 1e-12 else math.inf
    return EgoFrontDistances(to_conflict_point_m=to_conflict, to_target_path_edge_m=to_edge)


def collided(ego: Pose, target: Pose) -> bool:
    """The two vehicle rectangles touch or overlap (separating axis theorem)."""
    return rectangles_overlap(ego, target)


def _lateral_direction(mover: Pose, reference: Pose) -> float:
    """+1 when ``mover`` drives towards the left of ``reference``'s heading, else -1."""
    return 1.0 if math.sin(mover.heading_rad - reference.heading_rad) >= 0.0 else -1.0


def target_cleared(ego: Pose, target: Pose, margin_m: float = 0.0) -> bool:
    """The target is entirely beyond the ego's swept path: every target corner lies more than
    W_e/2 + ``margin_m`` to the side of the ego it drives towards (the left for a target from
    the right). From then on the two can no longer collide while the ego keeps its lane."""
    limit = 0.5 * ego.width_m + margin_m
    towards = _lateral_direction(target, ego)
    for cx, cy in rectangle_corners(target):
        _, lateral = rotate_global_to_ego((cx - ego.x_m, cy - ego.y_m), ego.heading_rad)
        if towards * lateral <= limit:
            return False
    return True


def ego_cleared(ego: Pose, target: Pose, margin_m: float = 0.0) -> bool:
    """The ego is entirely beyond the target's swept path (past its far edge)."""
    limit = 0.5 * target.width_m + margin_m
    towards = _lateral_direction(ego, target)
    for cx, cy in rectangle_corners(ego):
        _, lateral = rotate_global_to_ego((cx - target.x_m, cy - target.y_m), target.heading_rad)
        if towards * lateral <= limit:
            return False
    return True


def line_of_sight(p_from: Vec2, p_to: Vec2, field: IntersectionParams) -> bool:
    """True when the straight segment p_from-p_to does not pass through the building interior
    (grazing its corner or running along a face does not block). Always True for ``open``."""
    return all(segment_penetration_m(p_from, p_to, poly) <= EPS_M for poly in field.obstacles)
