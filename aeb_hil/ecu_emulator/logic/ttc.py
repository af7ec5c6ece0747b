"""Crossing-point time-to-collision (paper eq. 5.7-5.11).

The paper intersects the two straight paths with slopes ``tan θ`` (eq. 5.7-5.8), which divides
by zero for paths along the axes and for parallel headings. We use the equivalent parametric
form ``p_a + t_a·v_a = p_b + t_b·v_b``, solved with the cross-product determinant
``det = v_a × v_b``: the parameters ``t_a``, ``t_b`` are directly the times to reach the
crossing point, i.e. eq. 5.9-5.10 (distance / speed), and ``det ≈ 0`` (parallel paths or a
standing vehicle) returns ``None`` instead of dividing by zero.

Only a crossing point AHEAD of both vehicles (``t >= 0``) is a conflict. The TTC is
``min(TTR_target, TTR_ego)`` when ``|TTR_target − TTR_ego| <= δ(v_ego)`` (eq. 5.11), otherwise
there is no TTC (the paper's NaN; here ``None``).

Two callers share the :class:`Track` core:

* radar objects, ego frame (origin at the ego front-bumper centre, x forward, y left): the ego
  path is the +x axis from the origin with speed ``v_ego``; the target is its nearest point with
  absolute velocity = relative velocity + (v_ego, 0);
* V2V states, global frame (vehicle centres, speed, heading, message age): each is extrapolated
  by its age at constant velocity, the ego reference is its front (centre + length/2 along the
  heading).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from itertools import pairwise

from aeb_hil.units import MPS_PER_KPH as KMH_TO_MPS


@dataclass(frozen=True, slots=True)
class Track:
    """A point moving at constant velocity in some planar frame."""

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vx_mps, self.vy_mps)


@dataclass(frozen=True, slots=True)
class Crossing:
    """Intersection of two straight paths; ``ttr_*_s`` are the times to reach it (eq. 5.9-5.10).

    A negative time means the point lies behind that vehicle.
    """

    x_m: float
    y_m: float
    ttr_a_s: float
    ttr_b_s: float


@dataclass(frozen=True, slots=True)
class TtcParams:
    """Parameters of the TTC block.

    ``δ(v_ego, v_target) = table(v_ego) + e_t / v_target + e_e / v_ego``: a piecewise-linear
    table over ego speed, clamped at its ends, plus the time the two vehicles' extents take to
    pass the crossing point. The paper tuned δ as a function of speed against its partner's
    reference maps but does not publish it. The maps bound δ from below: on the paper's
    collision course the radar reports the target's front corner, which reaches the ego path
    ``(L_t/2)/v_t`` before the ego does (``ΔTTR = 2.175 m / v_t`` = 1.57 s for a 5 km/h
    target, a column avoided at every ego speed in the open field). A flat 1.8 s satisfied the
    maps but braked for targets crossing 1.5 s (post-encroachment time) ahead of or behind the
    ego at 20-60 km/h, which must never brake (nuisance grid); the extent terms give the large
    δ only to slow vehicles, where the geometry needs it (1.88 s at 5 km/h, about 0.9 s at
    20/20 km/h, 0.5 s at 60/60 km/h). docs/calibration.md.
    """

    delta_speed_points_mps: tuple[float, ...] = (
        0.0,
        20.0 * KMH_TO_MPS,
        40.0 * KMH_TO_MPS,
        60.0 * KMH_TO_MPS,
    )
    delta_values_s: tuple[float, ...] = (0.3, 0.3, 0.3, 0.3)
    #: δ also covers the time the vehicles' extents take to pass (the conflict is a zone, not
    #: a point): half a vehicle length over the target's speed (the radar reports its nearest
    #: corner), half a vehicle width over the ego's speed (V2V reports the target's centre).
    delta_target_extent_m: float = 2.2
    delta_ego_extent_m: float = 0.9
    #: |sin| of the angle between the two paths below which they count as parallel.
    parallel_sin_tol: float = 1e-6
    #: A vehicle slower than this never reaches the crossing point (no TTR, no TTC).
    min_speed_mps: float = 0.1

    def __post_init__(self) -> None:
        pts, vals = self.delta_speed_points_mps, self.delta_values_s
        if len(pts) == 0 or len(pts) != len(vals):
            raise ValueError(
                "delta_speed_points_mps and delta_values_s must be non-empty, same length"
            )
        if any(not math.isfinite(p) for p in pts) or any(b <= a for a, b in pairwise(pts)):
            raise ValueError("delta_speed_points_mps must be finite and strictly increasing")
        if any(not (math.isfinite(v) and v >= 0.0) for v in vals):
            raise ValueError("delta_values_s must be finite and >= 0")
        if not 0.0 <= self.parallel_sin_tol < 1.0:
            raise ValueError("parallel_sin_tol must be in [0, 1)")
        if not (math.isfinite(self.min_speed_mps) and self.min_speed_mps > 0.0):
            raise ValueError("min_speed_mps must be finite and > 0")


@dataclass(frozen=True, slots=True)
class TtcResult:
    """A conflict: TTC and the geometry behind it (frame of the caller's tracks)."""

    ttc_s: float
    ttr_ego_s: float
    ttr_target_s: float
    crossing_x_m: float
    crossing_y_m: float
    #: Distance from the ego reference point (its front) to the crossing point along its path.
    ego_distance_m: float


def delta_s(ego_speed_mps: float, params: TtcParams) -> float:
    """δ(v): piecewise-linear interpolation of the table, clamped outside it (eq. 5.11 margin)."""
    pts, vals = params.delta_speed_points_mps, params.delta_values_s
    if ego_speed_mps <= pts[0]:
        return vals[0]
    if ego_speed_mps >= pts[-1]:
        return vals[-1]
    i = bisect_right(pts, ego_speed_mps) - 1
    frac = (ego_speed_mps - pts[i]) / (pts[i + 1] - pts[i])
    return vals[i] + frac * (vals[i + 1] - vals[i])


def conflict_delta_s(ego_speed_mps: float, target_speed_mps: float, params: TtcParams) -> float:
    """The δ of eq. 5.11: the ego-speed table plus the extent terms (see :class:`TtcParams`)."""
    return (
        delta_s(ego_speed_mps, params)
        + params.delta_target_extent_m / target_speed_mps
        + params.delta_ego_extent_m / ego_speed_mps
    )


def crossing_point(a: Track, b: Track, parallel_sin_tol: float = 1e-6) -> Crossing | None:
    """Intersection of the straight paths of ``a`` and ``b`` (eq. 5.7-5.8, parametric form).

    Solves ``p_a + t_a·v_a = p_b + t_b·v_b``. Returns ``None`` when the paths are parallel
    (``|v_a × v_b| <= tol·|v_a|·|v_b|``), when either vehicle stands still, or on non-finite input.
    """
    vals = (a.x_m, a.y_m, a.vx_mps, a.vy_mps, b.x_m, b.y_m, b.vx_mps, b.vy_mps)
    if not all(math.isfinite(v) for v in vals):
        return None
    det = a.vx_mps * b.vy_mps - a.vy_mps * b.vx_mps  # v_a × v_b
    norm = a.speed_mps * b.speed_mps
    if norm == 0.0 or abs(det) <= parallel_sin_tol * norm:
        return None
    dx = b.x_m - a.x_m
    dy = b.y_m - a.y_m
    t_a = (dx * b.vy_mps - dy * b.vx_mps) / det  # (p_b - p_a) × v_b / det
    t_b = (dx * a.vy_mps - dy * a.vx_mps) / det  # (p_b - p_a) × v_a / det
    x = a.x_m + t_a * a.vx_mps
    y = a.y_m + t_a * a.vy_mps
    if not all(math.isfinite(v) for v in (t_a, t_b, x, y)):
        return None
    return Crossing(x_m=x, y_m=y, ttr_a_s=t_a, ttr_b_s=t_b)


def ttc_from_ttr(ttr_target_s: float, ttr_ego_s: float, delta: float) -> float | None:
    """eq. 5.11, TTC with safety margin δ: min of the TTRs if they differ by at most δ."""
    if abs(ttr_target_s - ttr_ego_s) <= delta:
        return min(ttr_target_s, ttr_ego_s)
    return None


def ttc_between(ego: Track, target: Track, params: TtcParams) -> TtcResult | None:
    """TTC of ``target`` against ``ego`` (both in the same frame); ``None`` = no conflict.

    δ from the ego speed table plus the extent terms. A crossing point behind either vehicle is
    no conflict.
    """
    ego_speed = ego.speed_mps
    if ego_speed < params.min_speed_mps or target.speed_mps < params.min_speed_mps:
        return None
    cross = crossing_point(ego, target, params.parallel_sin_tol)
    if cross is None:
        return None
    ttr_ego, ttr_target = cross.ttr_a_s, cross.ttr_b_s  # eq. 5.10, 5.9
    if ttr_ego < 0.0 or ttr_target < 0.0:
        return None
    delta = conflict_delta_s(ego_speed, target.speed_mps, params)
    ttc = ttc_from_ttr(ttr_target, ttr_ego, delta)  # eq. 5.11 (δ with the extent terms)
    if ttc is None:
        return None
    return TtcResult(
        ttc_s=ttc,
        ttr_ego_s=ttr_ego,
        ttr_target_s=ttr_target,
        crossing_x_m=cross.x_m,
        crossing_y_m=cross.y_m,
        ego_distance_m=ttr_ego * ego_speed,
    )


# --- radar (ego frame) -----------------------------------------------------------------------


def radar_tracks(
    dx_m: float, dy_m: float, vx_rel_mps: float, vy_rel_mps: float, ego_speed_mps: float
) -> tuple[Track, Track]:
    """Ego and target tracks in the ego frame from one radar object.

    Ego: origin (front-bumper centre), velocity (v_ego, 0). Target: nearest point, absolute
    velocity = relative velocity + ego velocity (the ego frame's rotation is neglected).
    """
    ego = Track(0.0, 0.0, ego_speed_mps, 0.0)
    target = Track(dx_m, dy_m, vx_rel_mps + ego_speed_mps, vy_rel_mps)
    return ego, target


def radar_ttc(
    dx_m: float,
    dy_m: float,
    vx_rel_mps: float,
    vy_rel_mps: float,
    ego_speed_mps: float,
    params: TtcParams,
) -> TtcResult | None:
    """TTC of one radar object (ego frame)."""
    ego, target = radar_tracks(dx_m, dy_m, vx_rel_mps, vy_rel_mps, ego_speed_mps)
    return ttc_between(ego, target, params)


# --- V2V (global frame) ----------------------------------------------------------------------


def extrapolate_global(
    x_m: float, y_m: float, speed_mps: float, heading_rad: float, age_s: float
) -> Track:
    """Track of a vehicle centre, moved forward by its message age at constant velocity."""
    vx = speed_mps * math.cos(heading_rad)
    vy = speed_mps * math.sin(heading_rad)
    return Track(x_m + vx * age_s, y_m + vy * age_s, vx, vy)


def ego_front_track(
    x_m: float,
    y_m: float,
    speed_mps: float,
    heading_rad: float,
    length_m: float,
    age_s: float = 0.0,
) -> Track:
    """Track of the ego front-bumper centre: centre (extrapolated by age) + L/2 along heading."""
    centre = extrapolate_global(x_m, y_m, speed_mps, heading_rad, age_s)
    half = 0.5 * length_m
    return Track(
        centre.x_m + half * math.cos(heading_rad),
        centre.y_m + half * math.sin(heading_rad),
        centre.vx_mps,
        centre.vy_mps,
    )


def velocity_in_frame(
    speed_mps: float, heading_rad: float, frame_heading_rad: float
) -> tuple[float, float]:
    """A velocity given by speed/heading, expressed in a frame rotated by ``frame_heading_rad``."""
    rel = heading_rad - frame_heading_rad
    return speed_mps * math.cos(rel), speed_mps * math.sin(rel)
