"""An OpenSCENARIO file on the bench (hil_runner.openscenario): the reader's spec turned into the
plant's world, hil run/sweep --scenario, and, with a local copy of Vector's files, the check
that their CCCscp gives the same world as ``--grid ncap-cccscp``."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner import cli, ncap
from aeb_hil.hil_runner.openscenario import load
from aeb_hil.hil_runner.sim import run
from aeb_hil.plant.geometry import front_center, rectangle_gap_m
from aeb_hil.plant.world import constant_speed_poses, initial_poses

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "xosc"
SYNC = FIXTURES / "crossing_sync.xosc"  # the CCCscp synchronisation, made small
GRID = FIXTURES / "variations" / "crossing_sync_grid.xosc"  # 2 x 2 runs of it
VECTOR = Path(os.environ.get("AEB_HIL_VECTOR_COPY", "/work/vector-copy"))
CCCSCP = VECTOR / "OpenSCENARIO" / "NCAP" / "CA-FC_2026" / "CCCscp.xosc"
STANDARD = CCCSCP.parent / "Variations" / "StandardRange" / "CCCscp.xosc"
needs_vector = pytest.mark.skipif(not CCCSCP.is_file(), reason=f"no Vector copy at {VECTOR}")


def test_fixture_becomes_the_plant_world_it_describes() -> None:
    (cell,) = load(SYNC, {})
    sc = cell.scenario
    assert (sc.layout, sc.field, sc.ego_kph, sc.target_kph, sc.lead_s) == (
        "openscenario",
        "open",
        36.0,
        18.0,
        4.0,
    )
    w = sc.world
    assert w is not None
    assert w["target_from"] == "left"  # it drives south onto the eastbound ego's road
    assert w["impact_fraction"] == pytest.approx(0.25)
    assert w["crossing_angle_rad"] == pytest.approx(0.5 * math.pi)
    assert (w["ego_length_m"], w["target_width_m"], w["lane_width_m"]) == (4.0, 1.6, 3.0)
    assert w["target_steady_s"] == 2.0 and w["target_start_share"] == pytest.approx(1.0)
    assert len(w["obstructions"]) == 3 and cell.deleted == ()
    # the plant's construction brings the ego's front to that point of the target's side
    s = sc.plant_config().world()
    ego, target = constant_speed_poses(s, s.lead_time_s)
    assert rectangle_gap_m(ego, target) == pytest.approx(0.0, abs=1e-9)
    assert front_center(ego)[1] == 0.0
    assert "EnvironmentAction" in " ".join(cell.ignored)


def test_parameters_change_the_world_and_delete_entities() -> None:
    (cell,) = load(SYNC, {"Ego_speed_kph": "60"})
    assert cell.scenario.ego_kph == 60.0
    assert cell.deleted == ("Cone",) and len(cell.scenario.world["obstructions"]) == 2  # type: ignore[index]


def test_a_sync_that_misses_the_side_is_refused() -> None:
    """crossing.xosc puts the ego's front on the target's centre line, not its side."""
    with pytest.raises(HilError, match="SynchronizeAction: at the synchronisation point"):
        load(FIXTURES / "crossing.xosc", {})


def test_reader_errors_reach_the_user_with_file_and_line() -> None:
    with pytest.raises(HilError, match=r"crossing_sync\.xosc:\d+: .*unknown parameter"):
        load(SYNC, {"Nope": "1"})
    with pytest.raises(HilError, match=r"missing\.xosc"):
        load(FIXTURES / "missing.xosc", {})


def test_a_run_of_the_fixture_is_judged_like_any_other(tmp_path: Path) -> None:
    (cell,) = load(SYNC, {})
    record = run(cell.scenario).record
    assert record["layout"] == "openscenario" and record["world"] == cell.scenario.world
    assert record["verdict"] in ("PASS", "FAIL") and record["valid"]
    assert len(record["obstacles"]) == 3


def _main(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--param", "A=1"), "--param: only with --scenario"),
        (("--scenario", str(SYNC), "--ego-kph", "40"), "--ego-kph: --scenario takes"),
        (("--scenario", str(SYNC), "--field", "open"), "--field: --scenario takes"),
        (("--scenario", str(SYNC), "--param", "novalue"), "is not NAME=VALUE"),
        (
            ("--scenario", str(GRID)),
            "use hil sweep --scenario",
        ),
    ],
)
def test_hil_run_scenario_usage_errors(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], message: str
) -> None:
    code, _, err = _main(capsys, "run", "--mode", "inprocess", *argv)
    assert code == 1 and message in err, err


def test_hil_run_scenario_writes_the_file_and_what_it_ignored(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out_json = tmp_path / "r.json"
    code, out, _ = _main(
        capsys, "run", "--mode", "inprocess", "--system", "radar", "--scenario", str(SYNC),
        "--param", "Target_speed_kph=20", "--json", str(out_json),
    )  # fmt: skip
    assert code == 0
    assert "ignored from crossing_sync.xosc" in out
    record = json.loads(out_json.read_text())
    assert record["openscenario"]["parameters"] == {"Target_speed_kph": "20"}
    assert record["target_kph"] == 20.0


def test_hil_sweep_scenario_runs_every_cell_of_the_distribution(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    grid = GRID
    out_json = tmp_path / "s.json"
    code, _, _ = _main(
        capsys, "sweep", "--scenario", str(grid), "--json", str(out_json), "--no-progress"
    )
    assert code == 0
    data = json.loads(out_json.read_text())
    assert [(r["ego_kph"], r["target_kph"]) for r in data["runs"]] == [
        (20.0, 20.0),
        (20.0, 30.0),
        (40.0, 20.0),
        (40.0, 30.0),
    ]
    assert data["runs"][1]["label"] == "Ego_speed_kph=20 Target_speed_kph=30"
    assert data["grid"] == f"openscenario:{grid.name}"
    (group,) = data["summary"]["groups"]
    assert group["cells"] == 4 and "score" in group and group["field"] == "target from the left"


def _same_world(a: dict[str, object], b: dict[str, object]) -> None:
    assert set(b) <= set(a)
    for key, value in b.items():
        if key == "obstructions":
            assert len(a[key]) == len(value)  # type: ignore[arg-type]
            for box_a, box_b in zip(a[key], value, strict=True):  # type: ignore[call-overload]
                assert box_a == pytest.approx(box_b, abs=1e-9)
        elif isinstance(value, float):
            assert a[key] == pytest.approx(value, abs=1e-9), key
        else:
            assert a[key] == value, key


@needs_vector
@pytest.mark.parametrize(
    ("side", "impact", "trajectory"),
    [("farside", "1", "Farside"), ("nearside", "-1", "Nearside")],
)
@pytest.mark.parametrize(("ego_kph", "target_kph"), [(40, 40), (20, 60), (70, 30)])
def test_vectors_cccscp_is_the_ncap_grid_world(
    side: str, impact: str, trajectory: str, ego_kph: int, target_kph: int
) -> None:
    """Issue 16's check: Vector's own file, read by our reader, gives the world that
    ``--grid ncap-cccscp`` builds from the protocol's numbers."""
    (cell,) = load(
        CCCSCP,
        {
            "Ego_speed_kph": str(ego_kph),
            "Target_final_speed_kph": str(target_kph),
            "ImpactSide": impact,
            "Target_trajectory": f"X-IntersectionTrajectory_{trajectory}",
        },
    )
    world = cell.scenario.world
    assert world is not None
    _same_world(world, ncap.cccscp_world(ego_kph, target_kph, side))
    assert cell.scenario.lead_s == pytest.approx(ncap.INITIAL_TTC_S)
    assert (cell.scenario.ego_kph, cell.scenario.target_kph) == (ego_kph, target_kph)
    a = cell.scenario.plant_config().world()
    from aeb_hil.hil_runner.scenario import Scenario

    b = Scenario(
        layout="ncap-cccscp", impact_side=side, field="open", ego_kph=ego_kph,
        target_kph=target_kph,
    ).plant_config().world()  # fmt: skip
    for pa, pb in zip(initial_poses(a), initial_poses(b), strict=True):
        assert (pa.x_m, pa.y_m, pa.heading_rad) == pytest.approx(
            (pb.x_m, pb.y_m, pb.heading_rad), abs=1e-9
        )


@needs_vector
def test_vectors_standard_range_is_the_ncap_grid_below_60_kph() -> None:
    cells = load(STANDARD, {})
    assert len(cells) == 50
    for cell in cells:
        side = "farside" if cell.parameters["ImpactSide"] == "1" else "nearside"
        sc = cell.scenario
        assert sc.world is not None
        _same_world(sc.world, ncap.cccscp_world(sc.ego_kph, sc.target_kph, side))
