"""End to end: lockstep runs on persistent nodes (issue 14), as ``hil sweep --mode lockstep``
runs them: the numbers of a run of its own, a V2X key per run, and no run handed an ECU that
misbehaved."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from aeb_hil.hil_runner.persistent import LockstepSession
from aeb_hil.hil_runner.processes import DUT
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run

pytestmark = pytest.mark.slow

NUMERIC = (
    "impact_speed_kph",
    "min_gap_m",
    "brake_start_distance_m",
    "stop_distance_m",
    "peak_decel_mps2",
    "duration_s",
)


def _same_numbers(a: dict, b: dict) -> None:
    assert (a["collision"], a["aeb_activated"], a["verdict"]) == (
        b["collision"],
        b["aeb_activated"],
        b["verdict"],
    )
    for key in NUMERIC:
        if a[key] is None or b[key] is None:
            assert a[key] is b[key], key
        else:
            assert math.isclose(a[key], b[key], rel_tol=0, abs_tol=1e-6), (key, a[key], b[key])


def _lockstep(system: str, **kw: object) -> Scenario:
    return Scenario(
        mode="lockstep", system=system, field="obstructed", ego_kph=60, target_kph=60, **kw
    )


def test_runs_on_persistent_nodes_compute_the_numbers_of_runs_of_their_own() -> None:
    scenarios = [_lockstep("type-a", seed=1), _lockstep("type-a", seed=2), _lockstep("radar")]
    keys = []
    with LockstepSession() as session:
        records = []
        for scenario in scenarios:
            records.append(session.run(scenario).record)
            keys.append(session.key_path.read_text())
        # the plant once, the ECU once per system: the second Type A run reused both
        assert session.processes_started == 3 and session.runs == 3
    assert len(set(keys)) == 3  # every run had its own V2X key
    for scenario, record in zip(scenarios, records, strict=True):
        inprocess = run(Scenario.from_dict({**scenario.to_dict(), "mode": "inprocess"})).record
        _same_numbers(record, inprocess)
        assert record["mode"] == "lockstep" and record["lockstep"]["ticks"] > 0
    # Type A avoids this crash only with authenticated V2X: the reused ECU read the new key
    assert [r["collision"] for r in records] == [False, False, True]
    assert records[0]["verdict"] == records[1]["verdict"] == "PASS"


def test_an_ecu_that_exits_fails_its_run_and_the_next_run_gets_a_fresh_one() -> None:
    with LockstepSession() as session:
        first = session.run(_lockstep("radar")).record
        ecu = session.procs.procs[DUT]
        killer = threading.Timer(0.8, ecu.kill)  # during the second run
        killer.start()
        try:
            second = session.run(_lockstep("radar")).record
        finally:
            killer.cancel()
        third = session.run(_lockstep("radar")).record
        assert session.procs.procs[DUT] is not ecu
    assert first["verdict"] == "FAIL" and not first["dut_faults"]  # the radar collides here
    assert second["verdict"] == "FAIL"
    assert [f["kind"] for f in second["dut_faults"]] == ["exited"]
    _same_numbers(first, third)
    assert not third["dut_faults"]


GRID = Path(__file__).resolve().parents[1] / "fixtures" / "xosc" / "variations"
GRID = GRID / "crossing_sync_grid.xosc"  # 2 x 2 runs


def _sweep(path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable, "-m", "aeb_hil.hil_runner.cli", "sweep", "--scenario", str(GRID),
            "--json", str(path), "--no-progress", *extra,
        ],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_hil_sweep_lockstep_reuses_nodes_and_reports_its_throughput(tmp_path: Path) -> None:
    out, said = {}, {}
    for name, extra in (
        ("lanes", ["--mode", "lockstep", "-j", "2"]),
        ("per-run", ["--mode", "lockstep", "--process-per-run"]),
        ("inprocess", []),
    ):
        path = tmp_path / f"{name}.json"
        proc = _sweep(path, *extra)
        assert proc.returncode == 0, proc.stderr
        said[name] = proc.stdout
        out[name] = json.loads(path.read_text())
    assert "x real time (lockstep);" in said["lanes"]
    assert "x real time (lockstep, nodes started per run);" in said["per-run"]
    assert "x real time (inprocess);" in said["inprocess"]
    cells = [[(r["ego_kph"], r["target_kph"]) for r in out[n]["runs"]] for n in out]
    assert cells[0] == cells[1] == cells[2] and len(cells[0]) == 4
    for a, b, c in zip(*(out[n]["runs"] for n in out), strict=True):
        assert a["mode"] == b["mode"] == "lockstep"
        _same_numbers(a, b)
        _same_numbers(a, c)
    assert out["lanes"]["summary"]["lockstep_nodes"] == "persistent"
    assert out["per-run"]["summary"]["lockstep_nodes"] == "per-run"
    assert "lockstep_nodes" not in out["inprocess"]["summary"]
    summary = out["lanes"]["summary"]
    assert summary["simulated_s"] == pytest.approx(out["inprocess"]["summary"]["simulated_s"])
    assert summary["sim_per_wall"] > 0


def test_realtime_sweeps_still_run_one_at_a_time(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable, "-m", "aeb_hil.hil_runner.cli", "sweep", "--grid", "nuisance",
            "--mode", "realtime", "-j", "2", "--json", str(tmp_path / "r.json"),
        ],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 1
    assert "use -j 1" in proc.stderr


@pytest.mark.parametrize(
    "extra",
    [
        ["--mode", "lockstep", "--process-per-run", "-j", "2"],
        ["--mode", "lockstep", "--executor", "dask", "-j", "2"],
    ],
)
def test_lockstep_in_parallel_only_on_lanes(tmp_path: Path, extra: list[str]) -> None:
    """Parallel lockstep runs that are not lanes of their own could share one bus (vcan0)."""
    proc = _sweep(tmp_path / "r.json", *extra)
    assert proc.returncode == 1
    assert "use -j 1" in proc.stderr
