"""End to end: the real CLIs as OS processes on the default multi-process bus.

inprocess and lockstep must give the same numbers; realtime the same verdict; an external DUT
(our own aeb-ecu started by --dut-cmd) the same verdict as the built-in ECU.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run

pytestmark = pytest.mark.slow

NUMERIC = (
    "impact_speed_kph",
    "min_gap_m",
    "brake_start_distance_m",
    "stop_distance_m",
    "peak_decel_mps2",
    "peak_jerk_mps3",
    "duration_s",
)


def _same_numbers(a: dict, b: dict) -> None:
    assert a["collision"] == b["collision"]
    assert a["aeb_activated"] == b["aeb_activated"]
    for key in NUMERIC:
        if a[key] is None or b[key] is None:
            assert a[key] is b[key], key
        else:
            assert math.isclose(a[key], b[key], rel_tol=0, abs_tol=1e-6), (key, a[key], b[key])


@pytest.mark.parametrize("system", ["radar", "type-b"])
def test_inprocess_and_lockstep_compute_the_same_numbers(system: str) -> None:
    scenario = Scenario(system=system, field="obstructed", ego_kph=60, target_kph=60, seed=4)
    inprocess = run(scenario).record
    lockstep = run(Scenario(**{**scenario.to_dict(), "mode": "lockstep"})).record
    assert lockstep["mode"] == "lockstep"
    _same_numbers(inprocess, lockstep)
    # issue 14: how the lockstep run spent its wall time (one exchange per 10 ms tick)
    timing = lockstep["lockstep"]
    assert timing["ticks"] == pytest.approx(lockstep["duration_s"] * 100, abs=1)
    assert 0 < timing["exchange_p50_ms"] <= timing["exchange_p99_ms"]
    assert timing["stepping_s"] > 0 and timing["sim_per_stepping"] > 0


@pytest.mark.parametrize(("system", "side"), [("radar", "farside"), ("type-a", "nearside")])
def test_the_ncap_world_runs_the_same_in_both_modes(system: str, side: str) -> None:
    """Issue 16: the plant process builds the same world of boxes from its JSON config (a
    target from the left, other sizes, parked cars, the synchronised target)."""
    scenario = Scenario(
        system=system, layout="ncap-cccscp", impact_side=side, field="open", ego_kph=50,
        target_kph=40,
    )  # fmt: skip
    inprocess = run(scenario).record
    lockstep = run(Scenario(**{**scenario.to_dict(), "mode": "lockstep"})).record
    _same_numbers(inprocess, lockstep)
    assert lockstep["impact_side"] == side and len(lockstep["obstacles"]) == 3
    assert lockstep["target_from"] == ("left" if side == "farside" else "right")


def _hil(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_main_job_lockstep_with_trace_that_decodes(tmp_path: Path) -> None:
    trace, result = tmp_path / "run.log", tmp_path / "run.json"
    proc = _hil("run", "--trace", str(trace), "--json", str(result))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("PASS: ")
    record = json.loads(result.read_text())
    assert record["mode"] == "lockstep" and record["system"] == "type-a"
    assert not record["collision"] and record["aeb_activated"]
    assert record["series"]["t_s"]
    lines = trace.read_text().splitlines()
    assert len(lines) > 5000
    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "aeb_hil/dbc/vehicle.dbc"],
        input="\n".join(lines[:400]) + "\n",
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert decoded.returncode == 0, decoded.stderr
    assert "AEB_BrakeRequest(" in decoded.stdout and "ESC_VehicleSpeed(" in decoded.stdout


def test_realtime_gives_the_same_verdict_as_inprocess() -> None:
    scenario = Scenario(system="type-a", field="obstructed", ego_kph=40, target_kph=40, seed=2)
    reference = run(scenario).record
    realtime = run(Scenario(**{**scenario.to_dict(), "mode": "realtime"})).record
    assert realtime["collision"] == reference["collision"]
    assert realtime["aeb_activated"] == reference["aeb_activated"]
    assert realtime["brake_start_distance_m"] == pytest.approx(
        reference["brake_start_distance_m"], abs=1.0
    )
    # issue 14: the result says how the plant's loop was protected (default --rt auto)
    assert realtime["realtime"]["protections"]["gc"] == "frozen, off in the loop"


def test_external_dut_gets_the_same_verdict_as_the_builtin_ecu(tmp_path: Path) -> None:
    builtin, external = tmp_path / "builtin.json", tmp_path / "external.json"
    common = [
        "run",
        "--system",
        "radar",
        "--field",
        "open",
        "--ego-kph",
        "30",
        "--target-kph",
        "30",
    ]
    a = _hil(*common, "--json", str(builtin))
    b = _hil(
        *common,
        "--json",
        str(external),
        "--dut",
        "external",
        "--dut-cmd",
        "aeb-ecu --mode lockstep --system radar",
    )
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, b.stderr
    _same_numbers(json.loads(builtin.read_text()), json.loads(external.read_text()))


def test_a_dut_that_cannot_be_started_is_a_clear_error() -> None:
    proc = _hil("run", "--dut", "external", "--dut-cmd", "no-such-program-aeb", timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.startswith("error: ") and "cannot start DUT" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("dut_cmd", "kind", "hint"),
    [
        ("sh -c 'exit 3'", "exited", "exited with status 3"),
        ("sleep 60", "silent-at-start", "does the DUT speak HIL_Tick?"),
    ],
)
def test_a_dut_that_exits_or_never_answers_fails(
    dut_cmd: str, kind: str, hint: str, tmp_path: Path
) -> None:
    """A valid run of a broken DUT: FAIL with the fault, exit status 0, nothing left behind."""
    result = tmp_path / "run.json"
    started = time.monotonic()
    proc = _hil(
        "run", "--dut", "external", "--dut-cmd", dut_cmd, "--json", str(result), timeout=120
    )
    elapsed = time.monotonic() - started
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("FAIL: DUT fault "), proc.stdout
    record = json.loads(result.read_text())
    assert record["verdict"] == "FAIL" and not record["passed"] and record["valid"]
    faults = {f["kind"]: f for f in record["dut_faults"]}
    assert kind in faults and hint in faults[kind]["detail"], record["dut_faults"]
    assert elapsed < 20  # the default start timeout is 3 s, not 30
    leftover = subprocess.run(["pgrep", "-fx", dut_cmd], capture_output=True, text=True)
    assert leftover.stdout.strip() == ""


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--mu", "0"], "--mu: 0.0 is outside (0, 1.5]"),
        (["run", "--ego-kph", "250"], "--ego-kph: 250.0 is out of range (0-200 km/h)"),
        (["run", "--trace", "x.txt"], "unknown trace format"),
        (["run", "--mode", "inprocess", "--dut", "external"], "--dut external needs"),
    ],
)
def test_bad_input_is_one_line(args: list[str], message: str) -> None:
    proc = _hil(*args, timeout=60)
    assert proc.returncode != 0
    assert proc.stderr.startswith("error: ") and message in proc.stderr, proc.stderr
