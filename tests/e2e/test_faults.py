"""Reliability: no braking in nuisance scenarios, faults reported, dead processes detected."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sweep import FAULTS, grid_scenarios, sweep

pytestmark = pytest.mark.slow


def test_nuisance_grid_never_activates_any_system() -> None:
    scenarios = grid_scenarios(
        "nuisance", systems=["radar", "type-a", "type-b"], fields=["open"], mus=[0.85]
    )
    assert len(scenarios) == 3 * 5 * 9  # open field: the radars see everything
    runs = sweep(scenarios, jobs=2)
    assert not [r for r in runs if "error" in r]
    activated = [
        (r["system"], r["variant"], r["ego_kph"], r["target_kph"])
        for r in runs
        if r["aeb_activated"]
    ]
    assert activated == []
    assert not any(r["collision"] for r in runs)


def test_fault_table_reports_what_the_ecu_saw() -> None:
    scenarios = grid_scenarios("faults", systems=["type-a"], fields=["obstructed"], mus=[0.85])
    assert [s.label for s in scenarios] == [label for label, _ in FAULTS]
    runs = {r["label"]: r for r in sweep(scenarios, jobs=2)}
    assert not [r for r in runs.values() if "error" in r]
    assert "gnss" in runs["GNSS outage from 1 s"]["ecu_fault_flags"]
    assert "radar" in runs["right radar drops out"]["ecu_fault_flags"]
    assert "radar" in runs["front radar drops out"]["ecu_fault_flags"]
    assert runs["5G loss 0 %"]["ecu_fault_flags"] == []
    # the connected logic needs V2X: losing GNSS falls back to the radar alone
    assert runs["GNSS outage from 1 s"]["first_trigger"] in (None, 1)
    assert runs["5G latency 10 ms"]["first_trigger"] == 3  # braking distance (Type A)
    assert all(r["aeb_activated"] for r in runs.values())


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_killed_ecu_fails_the_run_at_that_simulated_time(mode: str, tmp_path: Path) -> None:
    """--kill ecu@1.5: the DUT fault ``exited`` at 1.5 s of simulated time (lockstep: exactly,
    the plant paused there; realtime: within 0.2 s), a FAIL, exit status 0 (or 3 when the
    machine could not keep real time), no process left."""
    result = tmp_path / "run.json"
    proc = subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "run", "--mode", mode,
         "--kill", "ecu@1.5", "--json", str(result)],
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode in (0, 3), proc.stderr
    record = json.loads(result.read_text())
    assert record["verdict"] != "PASS"
    exited = [f for f in record["dut_faults"] if f["kind"] == "exited"]
    assert exited and "killed by --kill" in exited[0]["detail"], record["dut_faults"]
    if mode == "lockstep":
        assert exited[0]["t_s"] == pytest.approx(1.5, abs=0.011)  # the tick at or after 1.5 s
    else:
        assert 1.5 <= exited[0]["t_s"] <= 1.7
    orphans = subprocess.run(
        ["pgrep", "-f", "aeb_hil.plant.cli|aeb_hil.ecu_emulator.cli"],
        capture_output=True,
        text=True,
    )
    assert orphans.stdout.strip() == ""


def test_a_killed_plant_is_an_error_of_the_bench() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "run", "--kill", "plant@1.5"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith("error: plant process exited with status -9"), proc.stderr
    assert "(killed by --kill)" in proc.stderr
    orphans = subprocess.run(
        ["pgrep", "-f", "aeb_hil.plant.cli|aeb_hil.ecu_emulator.cli"],
        capture_output=True,
        text=True,
    )
    assert orphans.stdout.strip() == ""


def test_kill_needs_separate_processes() -> None:
    from aeb_hil.bus.errors import HilError
    from aeb_hil.hil_runner.sim import run

    with pytest.raises(HilError, match="--kill needs"):
        run(Scenario(mode="inprocess"), kill="ecu@1")
    with pytest.raises(HilError, match="NODE@SECONDS"):
        run(Scenario(mode="lockstep"), kill="gateway@x")


def test_with_one_radar_out_the_others_still_serve() -> None:
    """Issue 13.7: losing a radar degrades the radar AEB (reported), it does not switch it off.
    60/60 km/h open field: without the front radar the corner radar still avoids the crash;
    without the right one, the front radar sees the target from the right only 4 m out, too
    late at 60 km/h (physics: the LRR's +-15 deg), but the function brakes."""
    from aeb_hil.hil_runner.sim import run

    front = run(Scenario(system="radar", field="open", radar_dropout="front")).record
    assert front["verdict"] == "PASS" and "radar" in front["ecu_fault_flags"]
    right = run(Scenario(system="radar", field="open", radar_dropout="right")).record
    assert right["aeb_activated"] and "radar" in right["ecu_fault_flags"]
