"""Euro NCAP CCCscp per the protocol (hil_runner.ncap): the world the grid runs in, its cells,
and the verdict's contact test on the world's boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aeb_hil.hil_runner import ncap
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sweep import grid_scenarios, summarise
from aeb_hil.hil_runner.verdict import judge
from aeb_hil.plant.geometry import front_center, rectangle_gap_m
from aeb_hil.plant.world import Side, constant_speed_poses, initial_poses, target_profile

KMH = 1.0 / 3.6


@pytest.mark.parametrize(
    ("side", "large_front_x", "y_large", "y_small"),
    [
        # farside (ImpactSide 1): left of the ego road, beyond the oncoming lane (centre 3.5 m)
        ("farside", -21.0, 1.75 + 1.75 + 2.0 + 0.91, 1.75 + 1.75 + 2.0 + 0.91 - 0.91 + 0.895),
        # nearside (ImpactSide -1): right of the ego lane
        ("nearside", -24.0, -(2.0 + 0.91), -(2.0 + 0.91) + 0.91 - 0.895),
    ],
)
def test_obstruction_row_numbers(
    side: str, large_front_x: float, y_large: float, y_small: float
) -> None:
    large, small, small2 = ncap.obstruction_row(side)
    assert large.x_m + 0.5 * large.length_m == pytest.approx(large_front_x)
    assert (large.length_m, large.width_m) == (4.418, 1.82)
    assert (small.length_m, small.width_m) == (4.316, 1.79)
    assert large.y_m == pytest.approx(y_large)
    assert small.y_m == pytest.approx(y_small) and small2.y_m == pytest.approx(y_small)
    # 1 m apart, bumper to bumper
    assert (large.x_m - 0.5 * large.length_m) - (small.x_m + 0.5 * small.length_m) == (
        pytest.approx(1.0)
    )
    assert (small.x_m - 0.5 * small.length_m) - (small2.x_m + 0.5 * small2.length_m) == (
        pytest.approx(1.0)
    )
    # road-side edges in line, 2 m from the adjacent lane's centre line
    lane_centre = 3.5 if side == "farside" else 0.0
    sign = 1.0 if side == "farside" else -1.0
    for car in (large, small, small2):
        assert sign * (car.y_m - lane_centre) - 0.5 * car.width_m == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("ego_kph", "target_kph", "boxes"),
    [(20, 20, 3), (60, 60, 3), (60, 70, 0), (70, 20, 0), (80, 80, 0)],
)
def test_row_is_removed_above_60_kph(ego_kph: float, target_kph: float, boxes: int) -> None:
    world = ncap.cccscp_world(ego_kph, target_kph, "farside")
    assert len(world["obstructions"]) == boxes


@pytest.mark.parametrize("side", ncap.SIDES)
def test_cell_world_is_the_protocols(side: str) -> None:
    sc = Scenario(layout="ncap-cccscp", impact_side=side, field="open", ego_kph=40, target_kph=30)
    s = sc.plant_config().world()
    assert s.target_from is (Side.LEFT if side == "farside" else Side.RIGHT)
    assert (s.ego_length_m, s.ego_width_m) == (4.358, 1.815)
    assert (s.target_length_m, s.target_width_m) == (4.023, 1.712)
    assert s.lane_width_m == 3.5 and s.lead_time_s == 8.0 and s.impact_fraction == 0.25
    ego, target = initial_poses(s)
    # the ego starts 8 s from the synchronisation point; the target 80 % of v_t * 8 s
    assert -front_center(ego)[0] - 0.5 * 1.712 == pytest.approx(40 * KMH * 8.0)
    ego8, target8 = constant_speed_poses(s, 8.0)
    travelled = math.hypot(target8.x_m - target.x_m, target8.y_m - target.y_m)
    assert travelled == pytest.approx(0.8 * 30 * KMH * 8.0)
    assert target_profile(s).travel_m(30 * KMH, 8.0) - target_profile(s).travel_m(
        30 * KMH, 4.5
    ) == pytest.approx(3.5 * 30 * KMH)
    # at the synchronisation point the ego's front touches the target's side, L/4 behind its
    # front; the parked cars are clear of both paths and of the vehicles
    assert rectangle_gap_m(ego8, target8) == pytest.approx(0.0, abs=1e-9)
    assert all(rectangle_gap_m(ego, box) > 1.0 for box in s.obstructions)


def test_layout_validation() -> None:
    with pytest.raises(ValueError, match="impact_side"):
        Scenario(layout="ncap-cccscp", field="open")
    with pytest.raises(ValueError, match="impact_side"):
        Scenario(impact_side="farside")
    with pytest.raises(ValueError, match="field"):
        Scenario(layout="ncap-cccscp", impact_side="farside", field="obstructed")
    with pytest.raises(ValueError, match="world"):
        Scenario(layout="openscenario", field="open")
    with pytest.raises(ValueError, match="unknown keys"):
        Scenario(layout="openscenario", field="open", world={"bogus": 1})


def test_grid_has_every_cell_for_both_sides_and_groups_by_side() -> None:
    cells = grid_scenarios("ncap-cccscp", systems=["radar"], fields=["obstructed"], mus=[0.85])
    assert len(cells) == 2 * 49
    assert {c.impact_side for c in cells} == {"farside", "nearside"}
    assert all(c.field == "open" and c.layout == "ncap-cccscp" for c in cells)
    runs = [
        {**c.to_dict(), "collision": c.ego_kph > 60, "verdict": "PASS"}
        for c in cells  # a made-up outcome per cell: only the grouping is under test
    ]
    groups = summarise(runs, "ncap-cccscp")["groups"]
    assert [(g["field"], g["cells"], g["avoided"]) for g in groups] == [
        ("farside", 49, 35),
        ("nearside", 49, 35),
    ]
    assert groups[0]["score"] == pytest.approx(35 / 49)


def _straight_truth(ego_x: np.ndarray, boxes: list[list[float]]) -> dict[str, object]:
    n = ego_x.size
    t = np.arange(n) * 0.001
    zeros = np.zeros(n)
    return {
        "t_s": t,
        "ego_speed_mps": np.full(n, 10.0),
        "ego_x_m": ego_x,
        "ego_y_m": zeros,
        "ego_heading_rad": zeros,
        "ego_length_m": 4.4,
        "ego_width_m": 1.8,
        "target_x_m": np.full(n, 0.0),
        "target_y_m": np.full(n, -50.0),
        "target_heading_rad": np.full(n, 0.5 * math.pi),
        "target_length_m": 4.4,
        "target_width_m": 1.8,
        "ego_front_to_conflict_m": -(ego_x + 2.2),
        "ego_front_to_path_m": -(ego_x + 2.2) - 0.9,
        "brake_request_active": np.zeros(n, dtype=bool),
        "brake_pedal_cmd": zeros,
        "master_pressure_bar": zeros,
        "ego_accel_mps2": zeros,
        "obstructions": boxes,
    }


def test_verdict_counts_touching_a_parked_car_as_a_collision() -> None:
    ego_x = np.linspace(-40.0, -20.0, 2001)
    box = [-25.0, 1.5, 0.0, 4.0, 1.8]  # overlaps the ego's lane: the ego drives into it
    verdict = judge(_straight_truth(ego_x, [box]))
    assert verdict["collision"] and verdict["collision_with"] == "obstruction 0"
    assert verdict["impact_speed_kph"] == pytest.approx(36.0)
    assert verdict["min_gap_m"] > 40.0  # the target's gap, not the box's
    clear = judge(_straight_truth(ego_x, [[-25.0, 4.0, 0.0, 4.0, 1.8]]))
    assert not clear["collision"] and clear["collision_with"] is None


def test_sweep_prints_the_cells_of_each_group() -> None:
    from aeb_hil.hil_runner.commands import cell_tables

    runs = [
        {"system": "radar", "impact_side": "farside", "mu": 0.85, "ego_kph": 20.0,
         "target_kph": 20.0, "collision": False},
        {"system": "radar", "impact_side": "farside", "mu": 0.85, "ego_kph": 70.0,
         "target_kph": 20.0, "collision": True, "impact_speed_kph": 69.6},
        {"system": "radar", "impact_side": "farside", "mu": 0.85, "ego_kph": 70.0,
         "target_kph": 30.0, "error": "boom"},
    ]  # fmt: skip
    text = cell_tables(runs).splitlines()
    assert text[0] == "radar, farside, mu=0.85: impact speed [km/h] per cell (pass: no impact)"
    assert text[2].split() == ["20", "pass", "-"]
    assert text[3].split() == ["70", "70", "err"]
