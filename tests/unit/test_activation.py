"""Activation criteria: boundaries as in the paper (strict 45°/135°, strict |vy| threshold,
inclusive 5 and 60 km/h). The |vy| threshold is the calibrated "2 km/h" reading by default; the
literal 2 m/s reading is tested with explicit parameters."""

from __future__ import annotations

import math

import pytest

from aeb_hil.ecu_emulator.logic.activation import (
    VY_MIN_KMH_READING_MPS,
    VY_MIN_PAPER_MPS,
    ActivationParams,
    activation_criteria_met,
    ego_speed_in_range,
    path_angle_deg,
    target_lateral_speed_ok,
    target_path_orthogonal,
)

P = ActivationParams()
P_LITERAL = ActivationParams(target_vy_min_mps=VY_MIN_PAPER_MPS)
KMH = 1.0 / 3.6
VY = 2.0 * KMH  # calibrated default threshold: 2 km/h
UP = 1.0 + 1e-9  # relative nudge across a boundary


@pytest.mark.parametrize(
    ("vx", "vy", "expected"),
    [
        (3.0, 3.0, False),  # exactly 45°: strict
        (3.0, 3.0 * UP, True),  # just above 45°
        (-3.0, 3.0, False),  # exactly 135°: strict
        (-3.0, 3.0 * UP, True),  # just below 135°
        (3.0, -3.0, False),  # -45°
        (-3.0, -3.0, False),  # -135°
        (3.0, -3.0 * UP, True),
        (0.0, 4.0, True),  # 90°, vx = 0 handled by atan2
        (0.0, -4.0, True),  # -90°
        (10.0, 0.5, False),  # same direction as ego (overtaking)
        (-10.0, 0.5, False),  # oncoming
        (0.0, 0.0, False),  # standing target
    ],
)
def test_orthogonal_path_boundaries(vx: float, vy: float, expected: bool) -> None:
    assert target_path_orthogonal(vx, vy, P) is expected


def test_path_angle_is_exact_on_diagonals() -> None:
    assert path_angle_deg(7.77, 7.77) == 45.0
    assert path_angle_deg(-7.77, 7.77) == 135.0
    assert path_angle_deg(0.0, 1.0) == 90.0


def test_default_threshold_is_the_calibrated_2_kmh_reading() -> None:
    assert P.target_vy_min_mps == VY_MIN_KMH_READING_MPS == pytest.approx(0.5556, abs=1e-4)


@pytest.mark.parametrize(
    ("vy", "expected"),
    [
        (VY, False),  # strict at 2 km/h
        (-VY, False),
        (VY * UP, True),
        (-VY * UP, True),
        (5.0 * KMH, True),  # the paper's slowest target (5 km/h) activates
        (0.5, False),
        (0.0, False),
    ],
)
def test_lateral_speed_boundary(vy: float, expected: bool) -> None:
    assert target_lateral_speed_ok(vy, P) is expected


@pytest.mark.parametrize(
    ("vy", "expected"),
    [
        (2.0, False),  # strict at 2 m/s
        (-2.0, False),
        (2.0 * UP, True),
        (-2.0 * UP, True),
        (1.0, False),
        (0.0, False),
    ],
)
def test_lateral_speed_boundary_literal_reading(vy: float, expected: bool) -> None:
    assert target_lateral_speed_ok(vy, P_LITERAL) is expected


@pytest.mark.parametrize(
    ("v", "expected"),
    [
        (5.0 * KMH, True),  # inclusive
        (5.0 * KMH * (1.0 - 1e-9), False),
        (60.0 * KMH, True),  # inclusive
        (60.0 * KMH * UP, False),
        (30.0 * KMH, True),
        (0.0, False),
    ],
)
def test_ego_speed_boundaries(v: float, expected: bool) -> None:
    assert ego_speed_in_range(v, P) is expected


@pytest.mark.parametrize(
    ("ego", "vx", "vy", "expected"),
    [
        (30 * KMH, 0.0, 8.0, True),
        (30 * KMH, 0.0, VY, False),  # |vy| = 2 km/h exactly
        (30 * KMH, 0.0, 5.0 * KMH, True),  # 5 km/h target
        (4 * KMH, 0.0, 8.0, False),  # ego too slow
        (61 * KMH, 0.0, 8.0, False),  # ego too fast
        (30 * KMH, 8.0, 8.0, False),  # 45°
        (30 * KMH, math.nan, 8.0, False),
        (math.inf, 0.0, 8.0, False),
    ],
)
def test_all_criteria(ego: float, vx: float, vy: float, expected: bool) -> None:
    assert activation_criteria_met(ego, vx, vy, P) is expected


def test_five_kmh_target_depends_on_the_vy_reading() -> None:
    """A 5 km/h crossing target never activates with 2 m/s, does with the 2 km/h reading."""
    vy = 5.0 * KMH
    assert VY_MIN_PAPER_MPS == 2.0
    assert not activation_criteria_met(30 * KMH, 0.0, vy, P_LITERAL)
    assert activation_criteria_met(30 * KMH, 0.0, vy, P)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"path_angle_min_deg": -1.0}, "path_angle_min_deg"),
        ({"path_angle_max_deg": 30.0}, "path_angle_max_deg"),
        ({"target_vy_min_mps": -0.1}, "target_vy_min_mps"),
        ({"ego_speed_min_mps": math.nan}, "ego_speed_min_mps"),
        ({"ego_speed_max_mps": 1.0}, "ego_speed_max_mps"),
    ],
)
def test_params_validation_names_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ActivationParams(**kwargs)
