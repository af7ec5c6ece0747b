"""The OpenSCENARIO reader on the test crossing (tests/fixtures/xosc) and on Vector's CCCscp."""

from __future__ import annotations

import math
import os
import re
import shutil
from pathlib import Path

import pytest

from aeb_hil.hil_runner.xosc import (
    BoxSize,
    Placement,
    XoscError,
    is_distribution,
    read_distribution,
    read_scenario,
)
from aeb_hil.hil_runner.xosc.positions import Pose, StraightPath
from aeb_hil.hil_runner.xosc.tree import Node
from aeb_hil.hil_runner.xosc.xodr import RoadNetwork

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "xosc"
CROSSING = FIXTURES / "crossing.xosc"
VECTOR = Path(os.environ.get("AEB_HIL_VECTOR_COPY", "/work/vector-copy"))
NCAP = VECTOR / "OpenSCENARIO" / "NCAP" / "CA-FC_2026"


# --- the test crossing, computed by hand -------------------------------------------------------


def test_crossing_layout_matches_hand_computation() -> None:
    spec = read_scenario(CROSSING)
    # speeds: 36 km/h = 10 m/s, 18 km/h = 5 m/s; fronts: Ego 1.5 + 4/2, Target 1 + 4/2
    # Ego sync: 100 + 20/2 - 3/2 - 3.5 = 105; Target sync: 100 + 20/2 + 3/2 - 3 = 108.5
    # initial s: 105 - 10 * 4 = 65 and 108.5 - 5 * 4 = 88.5
    assert spec.parameters["_Ego_syncS"] == 105.0
    assert spec.parameters["Lanes"] == 2
    assert spec.parameters["Steady"] is True
    assert spec.ego.name == "Ego"
    assert spec.ego.size == BoxSize(4.0, 1.8, 1.5, 1.5, 0.0)
    assert spec.ego.path_origin == Placement(0.0, -1.5, 0.0)  # road 1, lane -1 centre (t = -1.5)
    assert spec.ego.initial_s_m == 65.0
    assert spec.ego.initial_speed_mps == 10.0
    # Target: the catalog's Length parameter assigned 4 (centre x = Length / 4 = 1)
    assert spec.target.size == BoxSize(4.0, 1.6, 1.4, 1.0, 0.0)
    # road 5 starts at (110, 110) heading south; its lane -1 is on the west side: x = 108.5
    origin = spec.target.path_origin
    assert (origin.x_m, origin.y_m) == pytest.approx((108.5, 110.0))
    assert origin.heading_rad == pytest.approx(-math.pi / 2)
    assert spec.target.initial_s_m == 88.5
    assert spec.target.initial_speed_mps is None
    sync = spec.sync
    assert sync is not None
    assert (sync.entity, sync.master) == ("Target", "Ego")
    assert sync.master_sync_s_m == pytest.approx(105.0)  # a TrajectoryPosition on Ego's path
    assert sync.entity_sync_s_m == pytest.approx(108.5)  # a WorldPosition (108.5, 1.5) projected
    assert (sync.final_speed_mps, sync.steady_state_s) == (5.0, 2.0)
    assert spec.lane_width_m == 3.0
    assert spec.deleted == ()


def test_crossing_obstructions_by_lane_and_relative_position() -> None:
    parked, parked2, cone = read_scenario(CROSSING).obstructions
    # road 1, lane 1 (t = +1.5) plus offset 3 -> t = 4.5, at s = 105 - 10; turned around (pi)
    assert parked.name == "Parked"
    assert parked.placement.x_m == pytest.approx(95.0)
    assert parked.placement.y_m == pytest.approx(4.5)
    assert abs(parked.placement.heading_rad) == pytest.approx(math.pi)
    # 6 m behind Parked and 1 m to its left, in Parked's frame (it faces -x): (95 + 6, 4.5 - 1)
    assert parked2.placement.x_m == pytest.approx(101.0)
    assert parked2.placement.y_m == pytest.approx(3.5)
    assert parked2.size == BoxSize(5.0, 2.0, 2.0, 2.0, 0.0)
    assert cone.placement == Placement(50.0, -5.0, 0.5)


def test_crossing_triggers_and_ignored() -> None:
    spec = read_scenario(CROSSING)
    assert spec.triggers[0] == (
        "Act Setup StartTrigger: AtStart: simulation time greaterThan 0 s [edge rising]"
    )
    assert spec.triggers[1].endswith("-> false")
    assert "Event OnCollision StartTrigger: Hit: Ego collides with Target" in spec.triggers
    assert spec.triggers[-1] == (
        "Storyboard StopTrigger: Timeout: simulation time greaterThan 20 s"
        " AND Passed: Ego travelled 115.000 m [delay 0.5 s]"
    )
    assert spec.ignored == (
        "VariableDeclarations (hit)",
        "EnvironmentAction Weather/Clear (Init)",
        "VariableAction hit (Event OnCollision)",
    )


@pytest.mark.parametrize(
    ("overrides", "deleted"),
    [
        ({}, ()),
        ({"Ego_speed_kph": "60"}, ("Cone",)),  # Fast AND Steady
        ({"Ego_speed_kph": "60", "Steady": "false"}, ()),
        ({"Target_speed_kph": "60"}, ("Cone",)),  # the second ConditionGroup (OR)
    ],
)
def test_parameter_conditions_decide_deletion(
    overrides: dict[str, str], deleted: tuple[str, ...]
) -> None:
    spec = read_scenario(CROSSING, overrides)
    assert spec.deleted == deleted
    names = [o.name for o in spec.obstructions]
    assert ("Cone" in names) is (not deleted)


def test_overrides_reevaluate_dependent_parameters() -> None:
    spec = read_scenario(CROSSING, {"Ego_speed_kph": "18", "TTC": "2"})
    assert spec.ego.initial_speed_mps == pytest.approx(5.0)
    assert spec.ego.initial_s_m == pytest.approx(105.0 - 5.0 * 2)


# --- position maths ---------------------------------------------------------------------------


AT = Node("LanePosition", {}, Path("test.xosc"), 1)


@pytest.mark.parametrize(
    ("road", "lane", "s", "offset", "expected"),
    [
        ("1", -1, 20.0, 0.0, (20.0, -1.5, 0.0, 3.0)),
        ("1", 2, 20.0, 0.0, (20.0, 4.0, 0.0, 2.0)),  # past lane 1 (3 m), half of lane 2 (2 m)
        ("1", -2, 20.0, 0.5, (20.0, -3.5, 0.0, 2.0)),  # t = -4 + 0.5
        ("5", -1, 10.0, 0.5, (109.0, 100.0, -math.pi / 2, 3.0)),  # heading south: right is west
        ("4", 1, 0.0, 0.0, (108.5, -110.0, math.pi / 2, 3.0)),
    ],
)
def test_lane_position(
    road: str, lane: int, s: float, offset: float, expected: tuple[float, float, float, float]
) -> None:
    roads = RoadNetwork(FIXTURES / "roads" / "cross.xodr")
    point = roads.lane_point(road, lane, s, offset, AT)
    got = (point.x_m, point.y_m, point.road_heading_rad, point.lane_width_m)
    assert got == pytest.approx(expected)


@pytest.mark.parametrize(
    ("heading", "dx", "dy", "expected"),
    [
        (0.0, 2.0, 1.0, (12.0, 6.0)),
        (math.pi / 2, 2.0, 1.0, (9.0, 7.0)),  # forward is +y, left is -x
        (math.pi, -6.0, 1.0, (16.0, 4.0)),
        (math.radians(30), 2.0, 0.0, (10 + math.sqrt(3), 6.0)),
    ],
)
def test_relative_object_offset(
    heading: float, dx: float, dy: float, expected: tuple[float, float]
) -> None:
    assert Pose(10.0, 5.0, heading).offset(dx, dy) == pytest.approx(expected)


def test_straight_path_projection() -> None:
    path = StraightPath(Pose(108.5, 110.0, -math.pi / 2), 220.0)
    pose = path.at(108.5, 0.5)  # half a metre to the left of a southbound path is east
    assert (pose.x_m, pose.y_m) == pytest.approx((109.0, 1.5))
    assert path.project(pose) == pytest.approx((108.5, 0.5))


# --- errors: every refusal names the file and the line -----------------------------------------


def _mutated(tmp_path: Path, file: str, old: str, new: str) -> Path:
    """A copy of the fixtures with ``old`` replaced by ``new`` (once) in ``file``."""
    root = tmp_path / "xosc"
    shutil.copytree(FIXTURES, root)
    target = root / file
    text = target.read_text()
    assert text.count(old) == 1, f"{old!r} must occur once in {file}"
    target.write_text(text.replace(old, new))
    return root


def _line_of(path: Path, marker: str) -> int:
    lines = path.read_text().splitlines()
    return next(i for i, line in enumerate(lines, 1) if marker in line)


CONE_TELEPORT = '<Position><WorldPosition x="50" y="-5" h="0.5" /></Position>'

ERRORS = [
    pytest.param(
        "crossing.xosc",
        "${$ArmLength+$JunctionLength/2-$LaneWidth/2-$_Ego_front}",
        "${$ArmLength+}",
        "crossing.xosc",
        'name="_Ego_syncS"',
        "parameter _Ego_syncS: expected a value but found the end",
        id="syntax",
    ),
    pytest.param(
        "crossing.xosc",
        "${$Ego_speed_kph/3.6}",
        "${$Ego_speed_kph/0}",
        "crossing.xosc",
        'name="_Ego_speed"',
        "parameter _Ego_speed: division by zero",
        id="division-by-zero",
    ),
    pytest.param(
        "crossing.xosc",
        "${1+4/2}",
        "${1+true}",
        "crossing.xosc",
        'name="_Target_front"',
        "parameter _Target_front: + needs a number, got True",
        id="boolean-arithmetic",
    ),
    pytest.param(
        "crossing.xosc",
        'offset="$LaneWidth"',
        'offset="$LaneWidht"',
        "crossing.xosc",
        'offset="$LaneWidht"',
        "LanePosition/@offset: unknown parameter $LaneWidht",
        id="unknown-reference",
    ),
    pytest.param(
        "crossing.xosc",
        'parameterType="unsignedInt" value="2"',
        'parameterType="dateTime" value="2"',
        "crossing.xosc",
        'name="Lanes"',
        "parameter Lanes: unsupported parameterType 'dateTime'",
        id="parameter-type",
    ),
    pytest.param(
        "crossing.xosc",
        'parameterType="unsignedInt" value="2"',
        'parameterType="unsignedInt" value="-2"',
        "crossing.xosc",
        'name="Lanes"',
        "parameter Lanes: '-2' is negative",
        id="unsigned",
    ),
    pytest.param(
        "crossing.xosc",
        'revMajor="1"',
        'revMajor="2"',
        "crossing.xosc",
        "<FileHeader",
        "FileHeader: revMajor '2': only OpenSCENARIO 1.x",
        id="revision",
    ),
    pytest.param(
        "crossing.xosc",
        "<Entities>",
        "<Entities>\n<Bad attr=1>",
        "crossing.xosc",
        "<Bad attr=1>",
        "XML: not well-formed",
        id="xml",
    ),
    pytest.param(
        "crossing.xosc",
        "  <CatalogLocations>",
        "  <TrafficSignals />\n  <CatalogLocations>",
        "crossing.xosc",
        "<TrafficSignals />",
        "TrafficSignals: unsupported element in <OpenSCENARIO>",
        id="root-element",
    ),
    pytest.param(
        "crossing.xosc",
        f"<TeleportAction>\n              {CONE_TELEPORT}\n            </TeleportAction>",
        "<LateralAction><LaneChangeAction /></LateralAction>",
        "crossing.xosc",
        "<LateralAction>",
        "LateralAction: unsupported element in <PrivateAction>",
        id="init-action",
    ),
    pytest.param(
        "crossing.xosc",
        'dynamicsShape="step"',
        'dynamicsShape="linear"',
        "crossing.xosc",
        "<SpeedActionDynamics",
        "SpeedActionDynamics: dynamicsShape 'linear': only step",
        id="speed-dynamics",
    ),
    pytest.param(
        "crossing.xosc",
        'entryName="ParkedCar"',
        'entryName="Bus"',
        "crossing.xosc",
        'entryName="Bus"',
        "no entry 'Bus' in catalog 'Cars' (entries: EgoCar, TargetCar, ParkedCar)",
        id="catalog-entry",
    ),
    pytest.param(
        "crossing.xosc",
        'parameterRef="Length"',
        'parameterRef="Lenght"',
        "crossing.xosc",
        'entryName="$TargetEntry"',
        "CatalogReference: unknown parameter(s) Lenght (declared: Length)",
        id="catalog-assignment",
    ),
    pytest.param(
        "crossing.xosc",
        CONE_TELEPORT,
        '<Position><LanePosition roadId="6" laneId="-1" s="5" /></Position>',
        "roads/cross.xodr",
        '<arc curvature="0.1" />',
        "road 6 geometry <arc>: only straight <line> geometry is supported (used by LanePosition",
        id="arc-geometry",
    ),
    pytest.param(
        "crossing.xosc",
        CONE_TELEPORT,
        '<Position><LanePosition roadId="7" laneId="-1" s="5" /></Position>',
        "roads/cross.xodr",
        'b="0.01"',
        "width: only constant lane width is supported",
        id="lane-width",
    ),
    pytest.param(
        "crossing.xosc",
        CONE_TELEPORT,
        '<Position><LanePosition roadId="9" laneId="-1" s="5" /></Position>',
        "crossing.xosc",
        'roadId="9"',
        "LanePosition: road '9' not in",
        id="unknown-road",
    ),
    pytest.param(
        "crossing.xosc",
        's="${$_Ego_syncS-10}"',
        's="150"',
        "crossing.xosc",
        's="150"',
        "LanePosition: s=150 is outside road 1 (length 100 m)",
        id="s-outside-road",
    ),
    pytest.param(
        "crossing.xosc",
        'roadId="1" laneId="1"',
        'roadId="1" laneId="3"',
        "crossing.xosc",
        'laneId="3"',
        "LanePosition: road 1 has no lane 3 at s=95",
        id="missing-lane",
    ),
    pytest.param(
        "catalogs/Trajectories/paths.xosc",
        '<WorldPosition x="108.5" y="0" />',
        '<WorldPosition x="109" y="0" />',
        "catalogs/Trajectories/paths.xosc",
        '<WorldPosition x="109"',
        "Vertex: vertex is 0.500 m off the line",
        id="bent-polyline",
    ),
    pytest.param(
        "crossing.xosc",
        'initialDistanceOffset="$_Target_initS"',
        'initialDistanceOffset="500"',
        "crossing.xosc",
        'initialDistanceOffset="500"',
        "FollowTrajectoryAction: initialDistanceOffset 500 m is outside the trajectory",
        id="initial-offset",
    ),
    pytest.param(
        "crossing.xosc",
        'entityRef="Parked" dx="-6"',
        'entityRef="Parked2" dx="-6"',
        "crossing.xosc",
        "<RelativeObjectPosition",
        "RelativeObjectPosition: entity 'Parked2' has no position yet",
        id="relative-to-unplaced",
    ),
    pytest.param(
        "crossing.xosc",
        '<WorldPosition x="108.5" y="${110-$_Target_syncS}" />',
        '<WorldPosition x="100" y="${110-$_Target_syncS}" />',
        "crossing.xosc",
        "<TargetPosition>",
        "TargetPosition: position is 8.500 m off the path of Target",
        id="sync-off-path",
    ),
    pytest.param(
        "crossing.xosc",
        '<ParameterCondition parameterRef="Target_speed_kph" rule="greaterOrEqual" value="60" />',
        '<SimulationTimeCondition value="1" rule="greaterThan" />',
        "crossing.xosc",
        '<EntityAction entityRef="Cone">',
        "EntityAction: DeleteEntityAction is supported only under a start trigger made of",
        id="delete-at-runtime",
    ),
    pytest.param(
        "crossing.xosc",
        '<SimulationTimeCondition value="20" rule="greaterThan" />',
        '<StoryboardElementStateCondition storyboardElementRef="Meet" state="endTransition" />',
        "crossing.xosc",
        "<StoryboardElementStateCondition",
        "StoryboardElementStateCondition: unsupported element in <ByValueCondition>",
        id="condition-kind",
    ),
    pytest.param(
        "crossing.xosc",
        '<ParameterCondition parameterRef="Ego_speed_kph" rule="greaterThan" value="50" />',
        '<ParameterCondition parameterRef="Ego_speed" rule="greaterThan" value="50" />',
        "crossing.xosc",
        'parameterRef="Ego_speed"',
        "ParameterCondition Ego_speed: unknown parameter $Ego_speed",
        id="condition-parameter",
    ),
    pytest.param(
        "crossing.xosc",
        '<AbsoluteSpeed value="$_Target_speed"><TargetTimeSteadyState time="2" /></AbsoluteSpeed>',
        '<AbsoluteSpeed value="1"><TargetDistanceSteadyState distance="2" /></AbsoluteSpeed>',
        "crossing.xosc",
        "<TargetDistanceSteadyState",
        "TargetDistanceSteadyState: unsupported element in <AbsoluteSpeed>",
        id="steady-distance",
    ),
]


@pytest.mark.parametrize(("file", "old", "new", "where", "marker", "message"), ERRORS)
def test_errors_name_file_and_line(
    tmp_path: Path, file: str, old: str, new: str, where: str, marker: str, message: str
) -> None:
    root = _mutated(tmp_path, file, old, new)
    with pytest.raises(XoscError) as caught:
        read_scenario(root / "crossing.xosc")
    located = root / where
    prefix = f"{located}:{_line_of(located, marker)}: "
    assert str(caught.value).startswith(prefix), str(caught.value)
    assert message in str(caught.value)


def test_unknown_override_lists_declared_parameters() -> None:
    with pytest.raises(
        XoscError, match=r"unknown parameter\(s\) Speed \(declared: Ego_speed_kph, "
    ):
        read_scenario(CROSSING, {"Speed": "40"})


def test_bad_override_value() -> None:
    line = _line_of(CROSSING, 'name="Ego_speed_kph"')
    with pytest.raises(
        XoscError, match=f":{line}: parameter Ego_speed_kph: 'fast' is not a number"
    ):
        read_scenario(CROSSING, {"Ego_speed_kph": "fast"})


@pytest.mark.parametrize(
    ("overrides", "parameter", "rule", "nth"),
    [
        ({"TTC": "1"}, "TTC", "greaterThan 1", 0),
        ({"Ego_speed_kph": "200"}, "_Ego_initS", "greaterThan 0", 1),
    ],
)
def test_violated_constraint(
    overrides: dict[str, str], parameter: str, rule: str, nth: int
) -> None:
    lines = [
        i for i, t in enumerate(CROSSING.read_text().splitlines(), 1) if "ValueConstraint" in t
    ]
    with pytest.raises(XoscError) as caught:
        read_scenario(CROSSING, overrides)
    text = str(caught.value)
    assert text.startswith(f"{CROSSING}:{lines[nth]}: parameter {parameter}: value ")
    assert text.endswith(f" violates {rule}")


def test_missing_file() -> None:
    with pytest.raises(XoscError, match=r"nowhere\.xosc:0: file: cannot read"):
        read_scenario(FIXTURES / "nowhere.xosc")


def test_distribution_is_not_a_scenario() -> None:
    with pytest.raises(XoscError, match="a ParameterValueDistribution: use read_distribution"):
        read_scenario(FIXTURES / "variations" / "crossing_grid.xosc")


# --- distributions -----------------------------------------------------------------------------


def test_distribution_expands_in_file_order() -> None:
    grid = FIXTURES / "variations" / "crossing_grid.xosc"
    assert is_distribution(grid) and not is_distribution(CROSSING)
    scenario, cells = read_distribution(grid)
    assert scenario == CROSSING
    assert len(cells) == 2 * 2 * 3
    assert cells[0] == {
        "Ego_speed_kph": "20",
        "TargetEntry": "TargetCar",
        "TTC": "4",
        "Target_speed_kph": "10.1",
    }
    assert [c["Target_speed_kph"] for c in cells[:3]] == ["10.1", "10.2", "10.3"]
    assert [c["Ego_speed_kph"] for c in cells] == ["20"] * 6 + ["60"] * 6
    for cell in cells:
        spec = read_scenario(scenario, cell)
        assert spec.target.size.width_m == (1.8 if cell["TargetEntry"] == "EgoCar" else 1.6)


@pytest.mark.parametrize(
    ("old", "new", "marker", "shift", "message"),
    [
        ('stepWidth="0.1"', 'stepWidth="0"', 'stepWidth="0"', 0, "stepWidth 0 must be positive"),
        (
            '<Range lowerLimit="10.1" upperLimit="10.3" />',
            '<Range lowerLimit="10.1" upperLimit="9" />',
            "<Range",
            0,
            "upperLimit 9 is below lowerLimit 10.1",
        ),
        (
            "<Deterministic>",
            "<Stochastic />\n    <Deterministic>",
            "<Stochastic />",
            0,
            "Stochastic: unsupported element in <ParameterValueDistribution>",
        ),
        (
            'filepath="../crossing.xosc"',
            'filepath="../gone.xosc"',
            "<ScenarioFile",
            0,
            "gone.xosc does not exist",
        ),
        (  # the second ParameterValueSet, one line above its remaining assignment
            '<ParameterAssignment parameterRef="TTC" value="3" />',
            "",
            'value="EgoCar"',
            -1,
            "every ParameterValueSet must assign the same parameters",
        ),
    ],
)
def test_distribution_errors(
    tmp_path: Path, old: str, new: str, marker: str, shift: int, message: str
) -> None:
    file = "variations/crossing_grid.xosc"
    root = _mutated(tmp_path, file, old, new)
    with pytest.raises(XoscError) as caught:
        read_distribution(root / file)
    text = str(caught.value)
    line = _line_of(root / file, marker) + shift
    assert text.startswith(f"{root / file}:{line}: "), text
    assert message in text


# --- Vector's public CCCscp (a local copy outside the project; skipped without it) -------------

needs_vector = pytest.mark.skipif(not NCAP.is_dir(), reason=f"no Vector NCAP copy at {VECTOR}")


@needs_vector
def test_vector_cccscp_sizes_and_obstructions() -> None:
    spec = read_scenario(
        NCAP / "CCCscp.xosc", {"Ego_speed_kph": "40", "Target_final_speed_kph": "40"}
    )
    assert (spec.ego.size.length_m, spec.ego.size.width_m) == (4.358, 1.815)
    assert (spec.target.size.length_m, spec.target.size.width_m) == (4.023, 1.712)
    assert (spec.ego.size.center_x_m, spec.target.size.center_x_m) == (1.349, 1.328)
    assert len(spec.obstructions) == 3 and spec.deleted == ()
    assert spec.lane_width_m == 3.5
    sync = spec.sync
    assert sync is not None and (sync.entity, sync.master) == ("Target", "Ego")
    # 250 + 23/2 - 3.5/2 - (1.349 + 4.358/2) - 1.712/2 and 250 + 23/2 + 3.5/2 - 3.3395 + 4.023/4
    assert sync.master_sync_s_m == pytest.approx(255.366)
    assert sync.entity_sync_s_m == pytest.approx(260.91625)


@needs_vector
@pytest.mark.parametrize(
    ("ego_kph", "target_kph", "count"),
    [("20", "60", 3), ("60", "60", 3), ("70", "20", 0), ("20", "80", 0)],
)
def test_vector_cccscp_obstructions_by_speed(ego_kph: str, target_kph: str, count: int) -> None:
    spec = read_scenario(
        NCAP / "CCCscp.xosc", {"Ego_speed_kph": ego_kph, "Target_final_speed_kph": target_kph}
    )
    assert len(spec.obstructions) == count
    assert len(spec.deleted) == 3 - count


@needs_vector
def test_vector_distributions() -> None:
    scenario, cells = read_distribution(NCAP / "Variations" / "StandardRange" / "CCCscp.xosc")
    assert scenario == NCAP / "CCCscp.xosc"
    assert len(cells) == 2 * 5 * 5
    assert {c["Target_trajectory"] for c in cells} == {
        "X-IntersectionTrajectory_Farside",
        "X-IntersectionTrajectory_Nearside",
    }
    assert all(len(read_scenario(scenario, c).obstructions) == 3 for c in cells)
    _, extended = read_distribution(NCAP / "Variations" / "ExtendedRange" / "CCCscp.xosc")
    assert len(extended) == 8 * 2
    assert all(read_scenario(scenario, c).obstructions == () for c in extended)
    single = NCAP / "Variations" / "SingleExecution" / "CCCscp_20kph_20kph_FS.xosc"
    assert len(read_distribution(single)[1]) == 1


def test_error_messages_have_the_documented_shape() -> None:
    with pytest.raises(XoscError) as caught:
        read_scenario(CROSSING, {"TTC": "0"})
    assert re.fullmatch(r".+\.xosc:\d+: parameter TTC: .+", str(caught.value))
