"""Sensor models of the plant: radars, wheel speeds, ESC reference speed, IMU, GNSS, the 5G
link, V2V messages, the infrastructure friction map and the Cyber Tyre.

Every model is a pure function over frozen, slotted dataclasses. Measurement noise comes only
from the injected ``numpy.random.Generator``. Cycle times are the caller's business (they come
from the DBC's ``GenMsgCycleTime``); the models take ``dt_s`` where they carry state.
Pure-Python floats throughout: these run at their cycle rates in sweeps of 1,000 runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Generic, TypeVar, cast

import numpy as np

from aeb_hil.dbc.enums import WHEELS, FixType, RadarSensor, TyreStatus
from aeb_hil.plant.geometry import (
    Polygon,
    Pose,
    Vec2,
    closest_point_on_segment,
    ego_to_global,
    global_to_ego,
    rectangle_corners,
    rotate_global_to_ego,
    segment_penetration_m,
)
from aeb_hil.plant.world import IntersectionParams

_EPS_M = 1e-9


def _require(condition: bool, name: str, message: str, value: object) -> None:
    if not condition:
        raise ValueError(f"{name} {message}, got {value!r}")


def _finite_nonneg(name: str, value: float) -> None:
    _require(math.isfinite(value) and value >= 0.0, name, "must be finite and >= 0", value)


# ============================================================================================
# Radars
# ============================================================================================


@dataclass(frozen=True, slots=True)
class RadarParams:
    """One radar: mounting (ego frame, origin front-bumper centre), coverage and noise.

    Defaults are the front long-range radar; use :func:`default_radar_params` for the three
    radars of the commercial system. Noise is Gaussian, independent per axis, in the ego frame.
    """

    sensor: RadarSensor = RadarSensor.FRONT
    mount_x_m: float = 0.0  # ego frame, forward of the front-bumper centre
    mount_y_m: float = 0.0  # ego frame, left of the front-bumper centre
    boresight_rad: float = 0.0  # ego frame, CCW from forward
    range_max_m: float = 200.0
    half_fov_rad: float = math.radians(15.0)
    sigma_pos_m: float = 0.10
    sigma_vel_mps: float = 0.10
    max_objects: int = 4  # object slots per sensor on the bus (RadarX_Obj0..3)

    def __post_init__(self) -> None:
        for name in ("mount_x_m", "mount_y_m", "boresight_rad"):
            _require(
                math.isfinite(getattr(self, name)), name, "must be finite", getattr(self, name)
            )
        _require(
            math.isfinite(self.range_max_m) and self.range_max_m > 0.0,
            "range_max_m",
            "must be > 0 and finite",
            self.range_max_m,
        )
        # < 90 deg keeps the field of view a convex wedge (the visibility construction uses it)
        _require(
            0.0 < self.half_fov_rad < 0.5 * math.pi,
            "half_fov_rad",
            "must be in (0, pi/2)",
            self.half_fov_rad,
        )
        _finite_nonneg("sigma_pos_m", self.sigma_pos_m)
        _finite_nonneg("sigma_vel_mps", self.sigma_vel_mps)
        _require(self.max_objects >= 1, "max_objects", "must be >= 1", self.max_objects)


# Front long-range radar (LRR, 77 GHz): typical series LRRs cover 160-250 m with a +-9..+-15 deg
# far-field opening; we take 200 m and +-15 deg. Corner short-range radars (SRR): ~80 m,
# +-75 deg, boresight rotated 45 deg outward (brief; the paper's sensor sketch, fig:setupsens,
# draws them about 30 deg outward, so the rotation is a parameter). Noise: position sigma
# 0.1 m (LRR) / 0.15 m (SRR) per axis, velocity sigma 0.1 m/s (brief: "a few cm-dm", "~0.1 m/s").
LRR_RANGE_M = 200.0
LRR_HALF_FOV_RAD = math.radians(15.0)
SRR_RANGE_M = 80.0
SRR_HALF_FOV_RAD = math.radians(75.0)
SRR_BORESIGHT_RAD = math.radians(45.0)


def default_radar_params(sensor: RadarSensor, ego_width_m: float = 1.8) -> RadarParams:
    """Radar parameters of the commercial system's three radars (see module constants)."""
    if sensor is RadarSensor.FRONT:
        return RadarParams(
            sensor=sensor,
            range_max_m=LRR_RANGE_M,
            half_fov_rad=LRR_HALF_FOV_RAD,
            sigma_pos_m=0.10,
            sigma_vel_mps=0.10,
        )
    side = 1.0 if sensor is RadarSensor.LEFT else -1.0
    return RadarParams(
        sensor=sensor,
        mount_x_m=0.0,
        mount_y_m=side * 0.5 * ego_width_m,
        boresight_rad=side * SRR_BORESIGHT_RAD,
        range_max_m=SRR_RANGE_M,
        half_fov_rad=SRR_HALF_FOV_RAD,
        sigma_pos_m=0.15,
        sigma_vel_mps=0.10,
    )


DEFAULT_RADARS: tuple[RadarParams, ...] = tuple(default_radar_params(s) for s in RadarSensor)


@dataclass(frozen=True, slots=True)
class RadarObject:
    """One reported object. Ego frame, origin front-bumper centre, x forward, y left."""

    sensor: RadarSensor
    object_id: int
    dx_m: float
    dy_m: float
    vx_rel_mps: float  # target velocity minus ego velocity, in the ego frame
    vy_rel_mps: float


def radar_mount_global(params: RadarParams, ego: Pose) -> tuple[Vec2, float]:
    """Global position and boresight heading of the radar on ``ego``."""
    return ego_to_global(
        (params.mount_x_m, params.mount_y_m), ego
    ), ego.heading_rad + params.boresight_rad


def _in_fov(sx: float, sy: float, px: float, py: float, bc: float, bs: float, half: float) -> bool:
    dx, dy = px - sx, py - sy
    along = dx * bc + dy * bs
    across = -dx * bs + dy * bc
    return abs(math.atan2(across, along)) <= half


def _blocked(s: Vec2, p: Vec2, obstacles: tuple[Polygon, ...]) -> bool:
    return any(segment_penetration_m(s, p, poly) > _EPS_M for poly in obstacles)


def _line_param(ox: float, oy: float, dx: float, dy: float, a: Vec2, ex: float, ey: float) -> float:
    """t where the line (ox, oy) + s (dx, dy) crosses a + t (ex, ey); NaN if parallel."""
    denom = ex * dy - ey * dx
    if abs(denom) < 1e-15:
        return math.nan
    return ((ox - a[0]) * dy - (oy - a[1]) * dx) / denom


def radar_visible_point(  # noqa: C901 - one visibility construction, case by case
    params: RadarParams, ego: Pose, target: Pose, field: IntersectionParams
) -> Vec2 | None:
    """Nearest point of the target outline the radar can see (global frame), or None.

    A point counts when it lies on a side of the target that faces the sensor (no
    self-occlusion), inside the field-of-view wedge, within range, and the segment from the
    sensor to it does not pass through an obstacle. Exact: each facing side is split at every
    place where visibility can change (the FOV edge lines, the lines from the sensor through
    each obstacle vertex, the obstacle boundary), each piece is tested once at its midpoint,
    and the nearest point of every visible piece is taken.
    """
    (sx, sy), bore = radar_mount_global(params, ego)
    bc, bs = math.cos(bore), math.sin(bore)
    half = params.half_fov_rad
    range2 = params.range_max_m * params.range_max_m
    corners = rectangle_corners(target)
    obstacles = field.obstacles
    # Quick reject: every corner far beyond range (range + half diagonal) -> nothing to see.
    reach = params.range_max_m + 0.5 * math.hypot(target.length_m, target.width_m)
    if math.hypot(target.x_m - sx, target.y_m - sy) > reach:
        return None

    fov_dirs = (
        (math.cos(bore + half), math.sin(bore + half)),
        (math.cos(bore - half), math.sin(bore - half)),
    )
    best: Vec2 | None = None
    best_d2 = math.inf
    for i in range(4):
        a = corners[i]
        b = corners[(i + 1) % 4]
        ex, ey = b[0] - a[0], b[1] - a[1]
        # outward normal (ey, -ex) of a CCW edge; the side faces the sensor if it points at it.
        # (Skipping back sides is only a shortcut: any ray to a back side crosses a facing side
        # first, at a nearer point that is equally inside the FOV and equally unobstructed.)
        if ey * (sx - a[0]) - ex * (sy - a[1]) <= 0.0:
            continue
        ts = [0.0, 1.0]
        for dx, dy in fov_dirs:
            ts.append(_line_param(sx, sy, dx, dy, a, ex, ey))
        for poly in obstacles:
            n = len(poly)
            for k in range(n):
                v = poly[k]
                ts.append(_line_param(sx, sy, v[0] - sx, v[1] - sy, a, ex, ey))
                w = poly[(k + 1) % n]
                # where this side crosses an obstacle edge (the side dips into the building)
                ts.append(_line_param(v[0], v[1], w[0] - v[0], w[1] - v[1], a, ex, ey))
        pieces = sorted(t for t in ts if 0.0 <= t <= 1.0)
        for j in range(len(pieces) - 1):
            t0, t1 = pieces[j], pieces[j + 1]
            if t1 - t0 <= 1e-12:
                continue
            tm = 0.5 * (t0 + t1)
            mid = (a[0] + tm * ex, a[1] + tm * ey)
            if not _in_fov(sx, sy, mid[0], mid[1], bc, bs, half):
                continue
            if obstacles and _blocked((sx, sy), mid, obstacles):
                continue
            p0 = (a[0] + t0 * ex, a[1] + t0 * ey)
            p1 = (a[0] + t1 * ex, a[1] + t1 * ey)
            q, _ = closest_point_on_segment((sx, sy), p0, p1)
            d2 = (q[0] - sx) ** 2 + (q[1] - sy) ** 2
            if d2 < best_d2:
                best_d2 = d2
                best = q
    if best is None or best_d2 > range2:
        return None
    return best


def radar_detect(
    params: RadarParams,
    ego: Pose,
    targets: Pose | Sequence[Pose],
    ego_velocity_mps: Vec2,
    target_velocities_mps: Vec2 | Sequence[Vec2],
    field: IntersectionParams,
    rng: np.random.Generator,
    *,
    object_ids: Sequence[int] | None = None,
    ego_yaw_rate_radps: float = 0.0,
) -> tuple[RadarObject, ...]:
    """Objects this radar reports this cycle (possibly none), nearest first, at most
    ``params.max_objects``.

    ``targets`` is one :class:`Pose` or a sequence of them, with matching global velocities
    (one ``(vx, vy)`` or a sequence). ``object_ids`` default to 1, 2, ... in target order.
    The reported point is the nearest visible point of each target outline
    (:func:`radar_visible_point`), expressed in the ego frame (origin front-bumper centre).
    Relative velocity: R(-psi) (v_target - v_origin) - omega x r, with v_origin the velocity of
    the frame origin (front-bumper centre); omega = ``ego_yaw_rate_radps`` (0 on a straight
    road). Targets are assumed not to yaw. Other targets do not occlude each other.
    """
    if isinstance(targets, Pose):
        target_list: Sequence[Pose] = (targets,)
        vel_list: Sequence[Vec2] = (cast(Vec2, target_velocities_mps),)
    else:
        target_list = targets
        vel_list = cast(Sequence[Vec2], target_velocities_mps)
    if len(vel_list) != len(target_list):
        raise ValueError("target_velocities_mps must have one velocity per target")
    ids = tuple(object_ids) if object_ids is not None else tuple(range(1, len(target_list) + 1))
    if len(ids) != len(target_list):
        raise ValueError("object_ids must have one id per target")

    psi = ego.heading_rad
    w = ego_yaw_rate_radps
    # velocity of the ego-frame origin: v_cg + omega x (L/2 forward)
    half_l = 0.5 * ego.length_m
    vox = ego_velocity_mps[0] - w * half_l * math.sin(psi)
    voy = ego_velocity_mps[1] + w * half_l * math.cos(psi)

    found: list[tuple[float, int, float, float, float, float]] = []
    for target, (vtx, vty), oid in zip(target_list, vel_list, ids, strict=True):
        point = radar_visible_point(params, ego, target, field)
        if point is None:
            continue
        dx, dy = global_to_ego(point, ego)
        rvx, rvy = rotate_global_to_ego((vtx - vox, vty - voy), psi)
        rvx += w * dy  # - omega x r, r = (dx, dy) in the ego frame
        rvy -= w * dx
        found.append((dx * dx + dy * dy, oid, dx, dy, rvx, rvy))
    found.sort(key=lambda f: f[0])
    objects = []
    for _, oid, dx, dy, rvx, rvy in found[: params.max_objects]:
        n = rng.standard_normal(4)
        objects.append(
            RadarObject(
                sensor=params.sensor,
                object_id=oid,
                dx_m=dx + params.sigma_pos_m * float(n[0]),
                dy_m=dy + params.sigma_pos_m * float(n[1]),
                vx_rel_mps=rvx + params.sigma_vel_mps * float(n[2]),
                vy_rel_mps=rvy + params.sigma_vel_mps * float(n[3]),
            )
        )
    return tuple(objects)


# ============================================================================================
# Wheel speeds, ESC reference speed, IMU
# ============================================================================================

Wheels4 = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class WheelSpeedParams:
    """Active wheel speed sensors (Hall, tone wheel) as the ESC reports them.

    Noise 0.02 m/s (0.07 km/h) and resolution 0.01 m/s are typical of ESC wheel-speed outputs
    (the DBC signal resolution is also 0.01 m/s); below ``min_speed_mps`` (about 0.2 km/h) an
    active sensor sees too few tooth edges and reports 0.
    """

    sigma_mps: float = 0.02
    quantisation_mps: float = 0.01
    min_speed_mps: float = 0.05

    def __post_init__(self) -> None:
        _finite_nonneg("sigma_mps", self.sigma_mps)
        _require(
            math.isfinite(self.quantisation_mps) and self.quantisation_mps > 0.0,
            "quantisation_mps",
            "must be > 0",
            self.quantisation_mps,
        )
        _finite_nonneg("min_speed_mps", self.min_speed_mps)


def wheel_speeds_measure(
    true_wheel_speeds_mps: Sequence[float], params: WheelSpeedParams, rng: np.random.Generator
) -> Wheels4:
    """Measured circumferential wheel speeds (FL, FR, RL, RR), m/s, >= 0, quantised."""
    if len(true_wheel_speeds_mps) != 4:
        raise ValueError("true_wheel_speeds_mps must have 4 entries (FL, FR, RL, RR)")
    noise = rng.standard_normal(4)
    q = params.quantisation_mps
    out = []
    for i in range(4):
        v = abs(true_wheel_speeds_mps[i])
        if v < params.min_speed_mps:
            out.append(0.0)
            continue
        m = max(0.0, v + params.sigma_mps * float(noise[i]))
        out.append(round(m / q) * q)
    return (out[0], out[1], out[2], out[3])


def esc_vehicle_speed_mps(wheel_speeds_mps: Sequence[float], braking: bool) -> float:
    """Vehicle reference speed as an ESC computes it from the four wheel speeds.

    Rule (documented choice): when not braking, the mean of the rear wheels (the non-driven
    axle of a front-wheel-drive car, free of drive slip); when braking (brake pressure or ABS
    active) every wheel slips backwards, so take the fastest wheel ("select-high"), the one
    with the least brake slip and thus the closest to the true speed.
    """
    if len(wheel_speeds_mps) != 4:
        raise ValueError("wheel_speeds_mps must have 4 entries (FL, FR, RL, RR)")
    if braking:
        return float(max(wheel_speeds_mps))
    return 0.5 * (wheel_speeds_mps[2] + wheel_speeds_mps[3])


@dataclass(frozen=True, slots=True)
class ImuParams:
    """Airbag-unit MEMS IMU: white noise plus a constant bias per channel.

    Typical automotive MEMS (consumer/ESC grade): accelerometer noise ~0.05 m/s^2 and offset
    ~0.05 m/s^2; gyro noise ~0.1 deg/s (0.0017 rad/s) and offset ~0.1 deg/s. The bias values
    are parameters so a caller can draw them per run from its own seeded generator.
    """

    sigma_ax_mps2: float = 0.05
    sigma_ay_mps2: float = 0.05
    sigma_yaw_rate_radps: float = math.radians(0.1)
    bias_ax_mps2: float = 0.05
    bias_ay_mps2: float = -0.03
    bias_yaw_rate_radps: float = math.radians(0.1)

    def __post_init__(self) -> None:
        for name in ("sigma_ax_mps2", "sigma_ay_mps2", "sigma_yaw_rate_radps"):
            _finite_nonneg(name, getattr(self, name))
        for name in ("bias_ax_mps2", "bias_ay_mps2", "bias_yaw_rate_radps"):
            _require(
                math.isfinite(getattr(self, name)), name, "must be finite", getattr(self, name)
            )


@dataclass(frozen=True, slots=True)
class ImuMeasurement:
    long_accel_mps2: float  # forward positive
    lat_accel_mps2: float  # left positive
    yaw_rate_radps: float  # counter-clockwise positive


def imu_measure(
    true_long_accel_mps2: float,
    true_lat_accel_mps2: float,
    true_yaw_rate_radps: float,
    params: ImuParams,
    rng: np.random.Generator,
) -> ImuMeasurement:
    """IMU reading = truth + constant bias + white Gaussian noise."""
    n = rng.standard_normal(3)
    return ImuMeasurement(
        long_accel_mps2=true_long_accel_mps2
        + params.bias_ax_mps2
        + params.sigma_ax_mps2 * float(n[0]),
        lat_accel_mps2=true_lat_accel_mps2
        + params.bias_ay_mps2
        + params.sigma_ay_mps2 * float(n[1]),
        yaw_rate_radps=true_yaw_rate_radps
        + params.bias_yaw_rate_radps
        + params.sigma_yaw_rate_radps * float(n[2]),
    )


# ============================================================================================
# GNSS
# ============================================================================================


class GnssMode(StrEnum):
    RTK = "rtk"  # u-blox ZED-F9P with RTK corrections (paper: error < 0.5 m)
    STANDALONE = "standalone"  # single-frequency standalone fix, errors correlated over minutes
    STANDALONE_PAPER = "standalone-paper"  # the paper's CarMaker terms as printed (ms)


@dataclass(frozen=True, slots=True)
class GaussMarkovTerm:
    """A first-order Gauss-Markov error (per horizontal axis): stationary sigma, correlation
    time tau."""

    name: str
    sigma_m: float
    tau_s: float
    common: bool = False  # shared by every receiver in the area (same satellites, same sky)

    def __post_init__(self) -> None:
        _finite_nonneg("sigma_m", self.sigma_m)
        _require(math.isfinite(self.tau_s) and self.tau_s > 0.0, "tau_s", "must be > 0", self.tau_s)


# Paper, "Connected System Model: Type A" (CarMaker GNSS error model), correlation times as
# printed: 3600 ms and 1800 ms. Each receiver draws its own terms (as CarMaker models each car).
PAPER_GNSS_TERMS: tuple[GaussMarkovTerm, ...] = (
    GaussMarkovTerm("receiver_clock", 5.0, 3.600),
    GaussMarkovTerm("ephemeris", 3.0, 1.800),
    GaussMarkovTerm("ionosphere", 5.0, 3.600),
    GaussMarkovTerm("troposphere", 2.0, 1.800),
)

# The default standalone model (issue 17): the paper's magnitudes, correlated as these errors
# physically are. Ephemeris, ionospheric and tropospheric errors change over tens of minutes
# (the printed 3600/1800 read as seconds: 60 and 30 min, the order of magnitude of published
# Gauss-Markov models of these terms) and are common to receivers a few hundred metres apart,
# which see the same satellites through the same sky (why DGNSS works over tens of km). A
# receiver clock error is common to all of a receiver's pseudoranges and is solved for with the
# position, so it does not bias the horizontal fix: it has no term here. What is the
# receiver's own: multipath (0.5 m, decorrelating in seconds as the car moves) and the
# pseudorange noise (white, ``receiver_noise_m``).
CORRELATED_GNSS_TERMS: tuple[GaussMarkovTerm, ...] = (
    GaussMarkovTerm("ephemeris", 3.0, 1800.0, common=True),
    GaussMarkovTerm("ionosphere", 5.0, 3600.0, common=True),
    GaussMarkovTerm("troposphere", 2.0, 1800.0, common=True),
    GaussMarkovTerm("multipath", 0.5, 10.0),
)


@dataclass(frozen=True, slots=True)
class GnssParams:
    """GNSS receiver model. The caller runs it at 10 Hz (paper: ZED-F9P at 10 Hz).

    * RTK: white position error sigma ``rtk_sigma_m`` per axis, radial error clipped to
      ``rtk_max_error_m`` (paper: error < 0.5 m). 0.1 m per axis is deliberately pessimistic
      against the ZED-F9P datasheet (RTK fixed ~0.01 m + 1 ppm CEP) and well inside the bound.
    * STANDALONE (the default standalone model): :data:`CORRELATED_GNSS_TERMS`, errors that
      change over minutes and are mostly common to every receiver in the area, plus the
      receiver noise; a run's fix is biased by a few metres but hardly moves, and the ego and
      the target are biased alike, so their relative geometry (what V2V uses) is good to
      about a metre.
    * STANDALONE_PAPER: the paper's four Gauss-Markov terms with the correlation times as
      printed (3.6 s, 1.8 s), applied independently on each position axis and each receiver,
      plus the paper's receiver noise (pseudorange 0.1 m) as white noise per axis: each fix
      jitters by ~2 m per axis.
    * ``terms`` left empty takes the mode's terms.
    * Velocity noise: the paper's range-rate receiver noise (0.05) read as m/s per axis; speed
      and heading of motion are computed from the noisy velocity.
    """

    mode: GnssMode = GnssMode.RTK
    rtk_sigma_m: float = 0.10
    rtk_max_error_m: float = 0.5
    terms: tuple[GaussMarkovTerm, ...] = ()
    receiver_noise_m: float = 0.1
    velocity_noise_mps: float = 0.05
    min_heading_speed_mps: float = 0.5  # heading of motion is flagged invalid below this

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "mode", GnssMode(self.mode))
        except ValueError:
            modes = ", ".join(repr(m.value) for m in GnssMode)
            raise ValueError(f"mode must be one of {modes}, got {self.mode!r}") from None
        if not self.terms and self.mode is not GnssMode.RTK:
            default = (
                PAPER_GNSS_TERMS
                if self.mode is GnssMode.STANDALONE_PAPER
                else CORRELATED_GNSS_TERMS
            )
            object.__setattr__(self, "terms", default)
        _finite_nonneg("rtk_sigma_m", self.rtk_sigma_m)
        _require(
            math.isfinite(self.rtk_max_error_m) and self.rtk_max_error_m > 0.0,
            "rtk_max_error_m",
            "must be > 0",
            self.rtk_max_error_m,
        )
        _finite_nonneg("receiver_noise_m", self.receiver_noise_m)
        _finite_nonneg("velocity_noise_mps", self.velocity_noise_mps)
        _finite_nonneg("min_heading_speed_mps", self.min_heading_speed_mps)

    @property
    def horizontal_accuracy_m(self) -> float:
        """1-sigma horizontal (DRMS) accuracy the receiver reports: sqrt(sx^2 + sy^2)."""
        if self.mode is GnssMode.RTK:
            return math.sqrt(2.0) * self.rtk_sigma_m
        var = sum(t.sigma_m * t.sigma_m for t in self.terms) + self.receiver_noise_m**2
        return math.sqrt(2.0 * var)


@dataclass(frozen=True, slots=True)
class GnssState:
    """Gauss-Markov error states, one (ex, ey) per term of ``GnssParams.terms`` (empty in RTK)."""

    errors_m: tuple[Vec2, ...] = ()


@dataclass(frozen=True, slots=True)
class GnssFix:
    time_s: float
    x_m: float  # position of the vehicle centre, global frame
    y_m: float
    heading_rad: float  # heading of motion, [0, 2 pi) like the DBC signal
    speed_mps: float
    h_accuracy_m: float
    heading_valid: bool
    fix_type: FixType


def _shared(n: list[float], params: GnssParams, common: Sequence[float] | None) -> list[float]:
    """``n`` with the draws of the common terms replaced by the area's shared draws."""
    if common is None:
        return n
    if len(common) != 2 * len(params.terms):
        raise ValueError("common draws must have two entries per GNSS error term")
    offset = len(n) - 2 * len(params.terms)
    for i, term in enumerate(params.terms):
        if term.common:
            n[offset + 2 * i] = float(common[2 * i])
            n[offset + 2 * i + 1] = float(common[2 * i + 1])
    return n


def common_draws(params: GnssParams, rng: np.random.Generator) -> list[float] | None:
    """The area's shared N(0, 1) draws for one fix time (or for the initial state): pass the
    same list to every receiver's :func:`gnss_initial_state` / :func:`gnss_step` so that their
    common terms stay identical. None when the mode has no common term."""
    if not any(t.common for t in params.terms) or params.mode is GnssMode.RTK:
        return None
    return rng.standard_normal(2 * len(params.terms)).tolist()


def gnss_initial_state(
    params: GnssParams, rng: np.random.Generator, common: Sequence[float] | None = None
) -> GnssState:
    """Error states drawn from their stationary distribution N(0, sigma^2) per axis (the common
    terms from ``common``, see :func:`common_draws`)."""
    if params.mode is GnssMode.RTK:
        return GnssState()
    n = _shared(rng.standard_normal(2 * len(params.terms)).tolist(), params, common)
    return GnssState(
        tuple(
            (t.sigma_m * float(n[2 * i]), t.sigma_m * float(n[2 * i + 1]))
            for i, t in enumerate(params.terms)
        )
    )


def gauss_markov_step(x: float, sigma: float, tau_s: float, dt_s: float, w: float) -> float:
    """Exact discretisation of a first-order Gauss-Markov process with white input w ~ N(0,1):
    x_k+1 = e^{-dt/tau} x_k + sigma sqrt(1 - e^{-2 dt/tau}) w_k."""
    phi = math.exp(-dt_s / tau_s)
    return phi * x + sigma * math.sqrt(max(0.0, 1.0 - phi * phi)) * w


def gnss_step(
    state: GnssState,
    true_pose: Pose,
    true_velocity_mps: Vec2,
    t_s: float,
    params: GnssParams,
    dt_s: float,
    rng: np.random.Generator,
    common: Sequence[float] | None = None,
) -> tuple[GnssState, GnssFix]:
    """Propagate the error states by ``dt_s`` (0 for the first fix), then produce the fix at
    ``t_s``. ``common``: the area's shared draws of this fix time (:func:`common_draws`)."""
    _require(math.isfinite(dt_s) and dt_s >= 0.0, "dt_s", "must be finite and >= 0", dt_s)
    nterms = 0 if params.mode is GnssMode.RTK else len(params.terms)
    if nterms and len(state.errors_m) != nterms:
        raise ValueError("state.errors_m must have one entry per GNSS error term")
    n = rng.standard_normal(2 * nterms + 4).tolist()
    if nterms:
        n = _shared(n, params, common)
    if params.mode is GnssMode.RTK:
        ex = params.rtk_sigma_m * n[0]
        ey = params.rtk_sigma_m * n[1]
        r = math.hypot(ex, ey)
        if r > params.rtk_max_error_m:
            ex *= params.rtk_max_error_m / r
            ey *= params.rtk_max_error_m / r
        new_state = state
        fix_type = FixType.RTK_FIXED
    else:
        errors = []
        ex = params.receiver_noise_m * n[0]
        ey = params.receiver_noise_m * n[1]
        for i, term in enumerate(params.terms):
            gx = gauss_markov_step(
                state.errors_m[i][0], term.sigma_m, term.tau_s, dt_s, n[4 + 2 * i]
            )
            gy = gauss_markov_step(
                state.errors_m[i][1], term.sigma_m, term.tau_s, dt_s, n[5 + 2 * i]
            )
            errors.append((gx, gy))
            ex += gx
            ey += gy
        new_state = GnssState(tuple(errors))
        fix_type = FixType.STANDALONE
    vx = true_velocity_mps[0] + params.velocity_noise_mps * n[2]
    vy = true_velocity_mps[1] + params.velocity_noise_mps * n[3]
    speed = math.hypot(vx, vy)
    heading = math.atan2(vy, vx) % (2.0 * math.pi) if speed > 0.0 else 0.0
    fix = GnssFix(
        time_s=t_s,
        x_m=true_pose.x_m + ex,
        y_m=true_pose.y_m + ey,
        heading_rad=heading,
        speed_mps=speed,
        h_accuracy_m=params.horizontal_accuracy_m,
        heading_valid=speed >= params.min_heading_speed_mps,
        fix_type=fix_type,
    )
    return new_state, fix


# ============================================================================================
# 5G link (pure FIFO queue)
# ============================================================================================

P = TypeVar("P")


@dataclass(frozen=True, slots=True)
class Link5GParams:
    """5G V2X link. Delay = max(0, latency_s + jitter_s * N(0, 1)), messages lost with
    ``loss_probability``, delivery in send order (a message never overtakes an earlier one).

    Default latency 10 ms: the paper's maximum acceptable delay for this application (the
    Vodafone network figures are confidential). Sweepable 0-200 ms.
    """

    latency_s: float = 0.010
    jitter_s: float = 0.0
    loss_probability: float = 0.0

    def __post_init__(self) -> None:
        _finite_nonneg("latency_s", self.latency_s)
        _finite_nonneg("jitter_s", self.jitter_s)
        _require(
            0.0 <= self.loss_probability <= 1.0,
            "loss_probability",
            "must be in [0, 1]",
            self.loss_probability,
        )


@dataclass(frozen=True, slots=True)
class Link5GState(Generic[P]):
    """Messages in flight, ``(deliver_time_s, payload)``, in delivery order."""

    in_flight: tuple[tuple[float, P], ...] = ()


def link_send(
    state: Link5GState[P], t_s: float, payload: P, params: Link5GParams, rng: np.random.Generator
) -> Link5GState[P]:
    """Hand a message to the link at ``t_s``; it is lost with ``params.loss_probability``."""
    if params.loss_probability > 0.0 and float(rng.random()) < params.loss_probability:
        return state
    delay = params.latency_s
    if params.jitter_s > 0.0:
        delay = max(0.0, delay + params.jitter_s * float(rng.standard_normal()))
    deliver = t_s + delay
    if state.in_flight and state.in_flight[-1][0] > deliver:
        deliver = state.in_flight[-1][0]  # FIFO: wait behind the previous message
    return Link5GState((*state.in_flight, (deliver, payload)))


def link_deliver(state: Link5GState[P], t_s: float) -> tuple[Link5GState[P], tuple[P, ...]]:
    """Remove and return (in send order) every message due at or before ``t_s``."""
    flight = state.in_flight
    k = 0
    while k < len(flight) and flight[k][0] <= t_s:
        k += 1
    if k == 0:
        return state, ()
    return Link5GState(flight[k:]), tuple(m[1] for m in flight[:k])


# ============================================================================================
# V2V message, friction map, Cyber Tyre
# ============================================================================================


@dataclass(frozen=True, slots=True)
class V2VMessage:
    """What a connected vehicle broadcasts: its GNSS position, speed, heading and identity,
    and the generation time (so the receiving gateway can report message age)."""

    vehicle_id: int
    generation_time_s: float
    x_m: float
    y_m: float
    speed_mps: float
    heading_rad: float
    h_accuracy_m: float


def v2v_message(
    vehicle_id: int, fix: GnssFix, generation_time_s: float | None = None
) -> V2VMessage:
    """Build the V2V message from a GNSS fix (generated at the fix time unless given)."""
    return V2VMessage(
        vehicle_id=vehicle_id,
        generation_time_s=fix.time_s if generation_time_s is None else generation_time_s,
        x_m=fix.x_m,
        y_m=fix.y_m,
        speed_mps=fix.speed_mps,
        heading_rad=fix.heading_rad,
        h_accuracy_m=fix.h_accuracy_m,
    )


def message_age_s(message: V2VMessage, t_s: float) -> float:
    """Age of a V2V message at reception time ``t_s``."""
    return t_s - message.generation_time_s


@dataclass(frozen=True, slots=True)
class FrictionMapEntry:
    segment_id: int
    mu_potential: float
    confidence: float  # 0..1
    age_s: float  # time since the estimate was made


@dataclass(frozen=True, slots=True)
class FrictionMapParams:
    """Infrastructure friction map (V2I): potential friction estimated by the Cyber Tyres of
    vehicles that drove the road earlier (paper, 5G virtual sensor).

    ``mu_map`` is what the map claims and may be deliberately wrong (e.g. 1.0 on a road whose
    true mu is 0.4). Default 1.0: dry asphalt. Age at start 120 s (an earlier vehicle two
    minutes before); it grows with run time. ``segment_ids``: road segments the map covers.
    """

    mu_map: float = 1.0
    confidence: float = 0.9
    age_at_start_s: float = 120.0
    segment_ids: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        _require(0.0 <= self.mu_map <= 1.5, "mu_map", "must be in [0, 1.5]", self.mu_map)
        _require(0.0 <= self.confidence <= 1.0, "confidence", "must be in [0, 1]", self.confidence)
        _finite_nonneg("age_at_start_s", self.age_at_start_s)
        _require(
            all(0 <= s <= 4095 for s in self.segment_ids),
            "segment_ids",
            "must be in [0, 4095]",
            self.segment_ids,
        )


def friction_map_entries(params: FrictionMapParams, t_s: float) -> tuple[FrictionMapEntry, ...]:
    """The map's entries as broadcast at run time ``t_s``."""
    age = params.age_at_start_s + max(0.0, t_s)
    return tuple(
        FrictionMapEntry(
            segment_id=s, mu_potential=params.mu_map, confidence=params.confidence, age_s=age
        )
        for s in params.segment_ids
    )


@dataclass(frozen=True, slots=True)
class CyberTyreParams:
    """Pirelli Cyber Tyre (in-tyre sensor) measurement model, per wheel (FL, FR, RL, RR).

    sigma = hypot(rel * |F|, floor): Fz 2 % / 20 N, Fx 3 % / 30 N, tyre longitudinal
    acceleration 0.05 m/s^2 ("a few % / tens of N", brief). ``status`` per wheel.
    """

    fz_sigma_rel: float = 0.02
    fz_sigma_floor_n: float = 20.0
    fx_sigma_rel: float = 0.03
    fx_sigma_floor_n: float = 30.0
    ax_sigma_mps2: float = 0.05
    status: tuple[TyreStatus, TyreStatus, TyreStatus, TyreStatus] = (
        TyreStatus.OK,
        TyreStatus.OK,
        TyreStatus.OK,
        TyreStatus.OK,
    )

    def __post_init__(self) -> None:
        for name in (
            "fz_sigma_rel",
            "fz_sigma_floor_n",
            "fx_sigma_rel",
            "fx_sigma_floor_n",
            "ax_sigma_mps2",
        ):
            _finite_nonneg(name, getattr(self, name))
        _require(len(self.status) == 4, "status", "must have 4 entries", self.status)


@dataclass(frozen=True, slots=True)
class CyberTyreMeasurement:
    """One wheel. Values are 0.0 when ``status`` is not OK (the consumer must check status)."""

    status: TyreStatus
    vertical_load_n: float
    long_force_n: float
    long_accel_mps2: float


def cyber_tyre_measure(
    true_fz_n: Sequence[float],
    true_fx_n: Sequence[float],
    params: CyberTyreParams,
    rng: np.random.Generator,
    true_long_accel_mps2: Sequence[float] | None = None,
) -> tuple[CyberTyreMeasurement, ...]:
    """Per-wheel Cyber Tyre readings (FL, FR, RL, RR) from the vehicle model's true Fz, Fx."""
    if len(true_fz_n) != 4 or len(true_fx_n) != 4:
        raise ValueError("true_fz_n and true_fx_n must have 4 entries (FL, FR, RL, RR)")
    ax_true = true_long_accel_mps2 if true_long_accel_mps2 is not None else (0.0, 0.0, 0.0, 0.0)
    n = rng.standard_normal(12).tolist()
    out = []
    for i in range(4):
        status = params.status[i]
        if status is not TyreStatus.OK:
            out.append(CyberTyreMeasurement(status, 0.0, 0.0, 0.0))
            continue
        fz, fx = true_fz_n[i], true_fx_n[i]
        sz = math.hypot(params.fz_sigma_rel * fz, params.fz_sigma_floor_n)
        sx = math.hypot(params.fx_sigma_rel * fx, params.fx_sigma_floor_n)
        out.append(
            CyberTyreMeasurement(
                status=status,
                vertical_load_n=max(0.0, fz + sz * n[3 * i]),
                long_force_n=fx + sx * n[3 * i + 1],
                long_accel_mps2=ax_true[i] + params.ax_sigma_mps2 * n[3 * i + 2],
            )
        )
    return tuple(out)


__all__ = [
    "CORRELATED_GNSS_TERMS",
    "DEFAULT_RADARS",
    "PAPER_GNSS_TERMS",
    "WHEELS",
    "CyberTyreMeasurement",
    "CyberTyreParams",
    "FrictionMapEntry",
    "FrictionMapParams",
    "GaussMarkovTerm",
    "GnssFix",
    "GnssMode",
    "GnssParams",
    "GnssState",
    "ImuMeasurement",
    "ImuParams",
    "Link5GParams",
    "Link5GState",
    "RadarObject",
    "RadarParams",
    "V2VMessage",
    "WheelSpeedParams",
    "common_draws",
    "cyber_tyre_measure",
    "default_radar_params",
    "esc_vehicle_speed_mps",
    "friction_map_entries",
    "gauss_markov_step",
    "gnss_initial_state",
    "gnss_step",
    "imu_measure",
    "link_deliver",
    "link_send",
    "message_age_s",
    "radar_detect",
    "radar_mount_global",
    "radar_visible_point",
    "v2v_message",
    "wheel_speeds_measure",
]
