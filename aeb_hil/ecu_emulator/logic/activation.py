"""Activation criteria of the intersection AEB (paper, "Description of the Setup").

The commercial radar AEB only computes a TTC for a target that satisfies all of

* orthogonal path: ``45° < |atan(v_y / v_x)| < 135°``,
* lateral speed: ``|v_y| > v_y,min`` (paper: 2 m/s),
* ego speed: ``5 km/h <= v_ego <= 60 km/h``,

where ``(v_x, v_y)`` is the target's *absolute* velocity expressed in the ego frame (x forward,
y left). ``atan(v_y / v_x)`` only spans ±90°, so the paper's 135° bound only makes sense for the
four-quadrant angle; we use ``atan2(v_y, v_x)``, which is also defined for ``v_x = 0``. The same
criteria gate the connected (V2X) functions ("the activation criteria remains the same for both
the radar and 5G systems", Type A section).

Boundaries, exactly as written in the paper: strict at 45°/135°, strict at ``|v_y| = v_y,min``,
inclusive at 5 km/h and 60 km/h.

About ``v_y,min``: with the paper's 2 m/s a target at 5 km/h (1.39 m/s) can never activate the
function, yet the paper's open-field result map shows the whole 5 km/h target column avoided.
A plausible alternative reading is 2 km/h (0.556 m/s, :data:`VY_MIN_KMH_READING_MPS`).

Calibrated default (tools/calibrate.py, docs/calibration.md): the 2 km/h reading. Both of the
paper's result maps show the 5 km/h column avoided at (almost) every ego speed, which is only
possible if such a target activates the function; with 2 m/s the whole column collides in both
maps (24 mismatched cells). The literal value stays available as :data:`VY_MIN_PAPER_MPS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeb_hil.units import MPS_PER_KPH as KMH_TO_MPS

#: Paper value of the lateral target speed threshold, read literally as 2 m/s.
VY_MIN_PAPER_MPS = 2.0
#: Alternative reading "2 km/h" (would let the 5 km/h target column of the result maps activate).
VY_MIN_KMH_READING_MPS = 2.0 * KMH_TO_MPS


@dataclass(frozen=True, slots=True)
class ActivationParams:
    """Thresholds of the activation criteria (paper, section "Current System"; the unit of the
    |vy| threshold is calibrated, see the module docstring)."""

    path_angle_min_deg: float = 45.0  # paper: 45° < |atan(vy/vx)|
    path_angle_max_deg: float = 135.0  # paper: |atan(vy/vx)| < 135°
    target_vy_min_mps: float = VY_MIN_KMH_READING_MPS  # paper "|vy| > 2", read as 2 km/h (doc)
    ego_speed_min_mps: float = 5.0 * KMH_TO_MPS  # paper: 5 km/h <= v_ego
    ego_speed_max_mps: float = 60.0 * KMH_TO_MPS  # paper: v_ego <= 60 km/h

    def __post_init__(self) -> None:
        if not 0.0 <= self.path_angle_min_deg < 180.0:
            raise ValueError("path_angle_min_deg must be in [0, 180)")
        if not self.path_angle_min_deg < self.path_angle_max_deg <= 180.0:
            raise ValueError("path_angle_max_deg must be in (path_angle_min_deg, 180]")
        if not (math.isfinite(self.target_vy_min_mps) and self.target_vy_min_mps >= 0.0):
            raise ValueError("target_vy_min_mps must be finite and >= 0")
        if not (math.isfinite(self.ego_speed_min_mps) and self.ego_speed_min_mps >= 0.0):
            raise ValueError("ego_speed_min_mps must be finite and >= 0")
        if not (math.isfinite(self.ego_speed_max_mps) and self.ego_speed_max_mps >= 0.0):
            raise ValueError("ego_speed_max_mps must be finite and >= 0")
        if self.ego_speed_max_mps < self.ego_speed_min_mps:
            raise ValueError("ego_speed_max_mps must be >= ego_speed_min_mps")


def path_angle_deg(vx_mps: float, vy_mps: float) -> float:
    """``|atan2(vy, vx)|`` in degrees, in [0, 180]; 0 for a zero vector."""
    return abs(math.degrees(math.atan2(vy_mps, vx_mps)))


def target_path_orthogonal(vx_mps: float, vy_mps: float, params: ActivationParams) -> bool:
    """Orthogonal path criterion, strict at both bounds (paper: 45° < |atan(vy/vx)| < 135°)."""
    angle = path_angle_deg(vx_mps, vy_mps)
    return params.path_angle_min_deg < angle < params.path_angle_max_deg


def target_lateral_speed_ok(vy_mps: float, params: ActivationParams) -> bool:
    """Lateral speed criterion, strict (paper: |vy| > 2 m/s)."""
    return abs(vy_mps) > params.target_vy_min_mps


def ego_speed_in_range(ego_speed_mps: float, params: ActivationParams) -> bool:
    """Ego speed criterion, inclusive at both ends (paper: 5 km/h <= v_ego <= 60 km/h)."""
    return params.ego_speed_min_mps <= ego_speed_mps <= params.ego_speed_max_mps


def activation_criteria_met(
    ego_speed_mps: float,
    target_vx_mps: float,
    target_vy_mps: float,
    params: ActivationParams,
) -> bool:
    """All three criteria for one target.

    ``target_vx_mps``/``target_vy_mps`` are the target's ABSOLUTE velocity in the ego frame
    (x forward, y left). Non-finite inputs never activate.
    """
    if not all(math.isfinite(v) for v in (ego_speed_mps, target_vx_mps, target_vy_mps)):
        return False
    return (
        ego_speed_in_range(ego_speed_mps, params)
        and target_path_orthogonal(target_vx_mps, target_vy_mps, params)
        and target_lateral_speed_ok(target_vy_mps, params)
    )
