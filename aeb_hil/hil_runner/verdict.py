"""Judge a run from the plant's ground truth (pure, numpy): the result JSON of one run.

Definitions (docs/architecture.md, "Judging a run"):
- collision: the ego's rectangle overlaps the target's, or one of the world's static boxes
  (``obstructions``: parked cars), at some instant; collision_with: ``target`` or
  ``obstruction N`` (the first touched), null without a collision;
- impact_speed_kph: ego speed at the first overlap (0.0 when there was none: the Euro NCAP
  CCCscp pass criterion is an impact speed of 0);
- min_gap_m: smallest distance between the ego's and the target's rectangles (0.0 on contact);
- aeb_activated: the brakes acted for the DUT: the master-cylinder pressure reached
  :data:`ACTIVATION_PRESSURE_BAR` at or after the first step where the DUT's brake demand was
  applied (a request flag that moved no brake is not an activation);
- brake_start_distance_m: ego front to the conflict point (crossing of the two paths) at that
  step (null if never); request_start_distance_m: the same where the DUT first set
  ``BrakeRequestActive`` (what it asked for, not what happened), request_start_s its time;
- stop_distance_m: ego front to the near edge of the target's swept path when the ego came to
  rest (positive = stopped short of it; null if it did not stop before reaching it);
- path_entry_speed_kph: ego speed when its front entered the target's swept path (null if it
  never did): a run without contact can still have crossed into the conflict zone, after the
  target had gone;
- end_speed_kph, end_distance_to_path_m: the ego's speed and its front's distance to the near
  edge of the target's path when the run ended (negative: past that edge);
- peak_decel_mps2, peak_jerk_mps3: of the ego's longitudinal motion, jerk taken on the
  acceleration averaged over 10 ms windows (the IMU rate) so that ABS pressure cycles show but
  single-step integration noise does not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from aeb_hil.plant.truth import STOP_SPEED_MPS
from aeb_hil.units import mps_to_kph

Array = npt.NDArray[np.float64]
ACTIVATION_PRESSURE_BAR = 0.5  # the brake-light threshold of the ESC

JERK_WINDOW_S = 0.010


def rectangle_corners(x: Array, y: Array, heading: Array, length: float, width: float) -> Array:
    """Corners (T, 4, 2) of rectangles centred at (x, y) with the given heading."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = length / 2.0, width / 2.0
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    cx = x[:, None] + local[None, :, 0] * c[:, None] - local[None, :, 1] * s[:, None]
    cy = y[:, None] + local[None, :, 0] * s[:, None] + local[None, :, 1] * c[:, None]
    return np.stack([cx, cy], axis=-1)


def _points_to_segments(points: Array, seg_a: Array, seg_b: Array) -> Array:
    """Min distance (T,) from each of P points (T,P,2) to each of S segments (T,S,2)->(T,S,2)."""
    d = seg_b - seg_a  # (T,S,2)
    rel = points[:, :, None, :] - seg_a[:, None, :, :]  # (T,P,S,2)
    denom = np.maximum(np.sum(d * d, axis=-1), 1e-12)[:, None, :]
    t = np.clip(np.sum(rel * d[:, None, :, :], axis=-1) / denom, 0.0, 1.0)
    closest = seg_a[:, None, :, :] + t[..., None] * d[:, None, :, :]
    dist = np.linalg.norm(points[:, :, None, :] - closest, axis=-1)
    return np.asarray(dist.min(axis=(1, 2)), dtype=np.float64)


def _overlap(a: Array, b: Array) -> npt.NDArray[np.bool_]:
    """Separating-axis test for convex quads, vectorised over time: True where they overlap."""
    overlap = np.ones(a.shape[0], dtype=bool)
    for poly in (a, b):
        for i in range(2):  # rectangles: two edge normals each
            edge = poly[:, i + 1] - poly[:, i]
            axis = np.stack([-edge[:, 1], edge[:, 0]], axis=-1)
            pa = np.einsum("tkc,tc->tk", a, axis)
            pb = np.einsum("tkc,tc->tk", b, axis)
            separated = (pa.max(axis=1) < pb.min(axis=1)) | (pb.max(axis=1) < pa.min(axis=1))
            overlap &= ~separated
    return overlap


def rectangle_gap(a: Array, b: Array) -> Array:
    """Distance (T,) between two rectangles given by corners (T,4,2); 0 where they overlap."""
    edges_a, edges_b = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    gap = np.minimum(_points_to_segments(a, b, edges_b), _points_to_segments(b, a, edges_a))
    return np.where(_overlap(a, b), 0.0, gap)


def rectangle_gap_screened(a: Array, b: Array) -> Array:
    """:func:`rectangle_gap` where it matters, a cheap lower bound elsewhere.

    Exact at every sample whose gap can be the smallest of the run or zero; at every other
    sample the bound (centre distance minus both half-diagonals) is larger than the smallest gap
    and than 0. So ``min()`` and ``<= 0.0`` give what :func:`rectangle_gap` gives, at a small
    share of its cost: a run's closest approach spans few of its thousands of samples.
    """
    centre_a, centre_b = a.mean(axis=1), b.mean(axis=1)
    centres = np.hypot(*(centre_a - centre_b).T)  # >= the gap: each centre is inside its box
    radius_a = np.hypot(*(a[:, 0] - centre_a).T)
    radius_b = np.hypot(*(b[:, 0] - centre_b).T)
    lower = centres - radius_a - radius_b  # <= the gap
    if not lower.size:
        return lower
    near = np.flatnonzero(lower <= centres.min())
    out = np.maximum(lower, 0.0)
    out[near] = rectangle_gap(a[near], b[near])
    return out


def _activation_index(truth: Mapping[str, Any]) -> int | None:
    """First sample where the DUT's applied demand had built brake pressure, else None."""
    demand = np.asarray(truth.get("dut_brake_demand", truth["brake_pedal_cmd"]), dtype=float)
    pressure = np.asarray(truth["master_pressure_bar"], dtype=float)
    asked = np.flatnonzero(demand > 0.0)
    if not asked.size:
        return None
    built = np.flatnonzero(pressure[asked[0] :] >= ACTIVATION_PRESSURE_BAR)
    return int(asked[0] + built[0]) if built.size else None


def judge(truth: Mapping[str, Any]) -> dict[str, Any]:
    """The verdict of one run from ground-truth arrays (keys as written by the plant node)."""
    t = np.asarray(truth["t_s"], dtype=float)
    ego_speed = np.asarray(truth["ego_speed_mps"], dtype=float)
    ego = rectangle_corners(
        np.asarray(truth["ego_x_m"], dtype=float),
        np.asarray(truth["ego_y_m"], dtype=float),
        np.asarray(truth["ego_heading_rad"], dtype=float),
        float(truth["ego_length_m"]),
        float(truth["ego_width_m"]),
    )
    target = rectangle_corners(
        np.asarray(truth["target_x_m"], dtype=float),
        np.asarray(truth["target_y_m"], dtype=float),
        np.asarray(truth["target_heading_rad"], dtype=float),
        float(truth["target_length_m"]),
        float(truth["target_width_m"]),
    )
    gap = rectangle_gap_screened(ego, target)
    contact = gap  # the ego's distance to anything it can hit
    collision_with = "target"
    # the same boxes as the plant's world: a parked car the ego touches is a collision too
    for i, box in enumerate(truth.get("obstructions") or ()):
        x, y, heading, length, width = (float(v) for v in box)
        n = ego.shape[0]
        corners = rectangle_corners(
            np.full(n, x), np.full(n, y), np.full(n, heading), length, width
        )
        box_gap = rectangle_gap_screened(ego, corners)
        box_hit, first_hit = np.flatnonzero(box_gap <= 0.0), np.flatnonzero(contact <= 0.0)
        if box_hit.size and (not first_hit.size or box_hit[0] < first_hit[0]):
            collision_with = f"obstruction {i}"
        contact = np.minimum(contact, box_gap)
    hit = np.flatnonzero(contact <= 0.0)
    collision = hit.size > 0
    impact_speed_kph = mps_to_kph(float(ego_speed[hit[0]])) if collision else 0.0

    front_to_conflict = np.asarray(truth["ego_front_to_conflict_m"], dtype=float)
    front_to_path = np.asarray(truth["ego_front_to_path_m"], dtype=float)
    requested = np.flatnonzero(np.asarray(truth["brake_request_active"], dtype=bool))
    request_start = float(front_to_conflict[requested[0]]) if requested.size else None
    request_start_s = float(t[requested[0]]) if requested.size else None
    activated = _activation_index(truth)
    brake_start = float(front_to_conflict[activated]) if activated is not None else None

    stop_distance = None
    stopped = np.flatnonzero(ego_speed <= STOP_SPEED_MPS)
    if stopped.size and (not collision or stopped[0] < hit[0]):
        d = float(front_to_path[stopped[0]])
        stop_distance = d if d >= 0.0 else None
    end_front_to_path = float(front_to_path[-1]) if front_to_path.size else None
    end_speed_kph = mps_to_kph(float(ego_speed[-1])) if ego_speed.size else None
    entered = np.flatnonzero(front_to_path < 0.0)
    path_entry_speed_kph = mps_to_kph(float(ego_speed[entered[0]])) if entered.size else None

    accel = np.asarray(truth["ego_accel_mps2"], dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.001
    window = max(1, round(JERK_WINDOW_S / dt))
    usable = (accel.size // window) * window
    if usable >= 2 * window:
        smooth = accel[:usable].reshape(-1, window).mean(axis=1)
        jerk = np.abs(np.diff(smooth)) / (window * dt)
        peak_jerk = float(jerk.max())
    else:
        peak_jerk = 0.0
    end = hit[0] + 1 if collision else t.size
    peak_decel = float(max(0.0, -accel[:end].min())) if accel.size else 0.0
    return {
        "collision": bool(collision),
        "collision_with": collision_with if collision else None,
        "impact_speed_kph": impact_speed_kph,
        "min_gap_m": float(gap.min()) if gap.size else math.nan,
        "aeb_activated": activated is not None,
        "brake_start_distance_m": brake_start,
        "request_start_distance_m": request_start,
        "request_start_s": request_start_s,
        "stop_distance_m": stop_distance,
        "path_entry_speed_kph": path_entry_speed_kph,
        "end_speed_kph": end_speed_kph,
        "end_distance_to_path_m": end_front_to_path,
        "peak_decel_mps2": peak_decel,
        "peak_jerk_mps3": peak_jerk,
        "duration_s": float(t[-1]) if t.size else 0.0,
    }


SETUP_TRIGGER_S = 1.0  # a brake request earlier than this says the run started too close


def setup_problems(verdict: Mapping[str, Any], lead_s: float) -> list[str]:
    """Why the run's set-up, not the DUT, decided its result: a brake request in the first
    :data:`SETUP_TRIGGER_S` of a collision course means the run started inside the DUT's trigger
    range, so where it braked is where the run began (a published braking distance would be the
    start distance)."""
    t = verdict.get("request_start_s")
    if t is None or t >= SETUP_TRIGGER_S:
        return []
    d = verdict.get("request_start_distance_m")
    where = f", {d:.1f} m before the conflict point" if d is not None else ""
    return [
        f"set-up: the DUT asked to brake {t:.2f} s into the run{where}: the run started inside "
        f"its trigger range; start earlier (--lead-s, now {lead_s:g} s)"
    ]


def outcome(
    collision: bool,
    dut_faults: Sequence[Mapping[str, Any]],
    invalid_reasons: Sequence[str],
    *,
    activated: bool = False,
    nuisance: bool = False,
    impact_speed_kph: float = 0.0,
) -> tuple[str, str]:
    """PASS / FAIL / INVALID and the reason, worst first (docs/dut-contract.md):

    - INVALID: the bench could not run the scenario as specified (its reasons);
    - FAIL: a DUT fault, a collision, or an activation in a nuisance scenario;
    - PASS: none of these.
    """
    if invalid_reasons:
        return "INVALID", "; ".join(invalid_reasons)
    if dut_faults:
        first = dut_faults[0]
        text = f"DUT fault {first['kind']} at {float(first['t_s']):.3f} s: {first['detail']}"
        more = len(dut_faults) - 1
        return "FAIL", text + (f" (+{more} more)" if more else "")
    if collision:
        return "FAIL", f"collision at {impact_speed_kph:.1f} km/h"
    if nuisance and activated:
        return "FAIL", "the AEB braked in a scenario where it must not"
    return "PASS", "no collision, no DUT fault" + (", no activation" if nuisance else "")
