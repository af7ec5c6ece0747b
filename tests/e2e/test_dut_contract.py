"""An ECU written from docs/dut-contract.md and the DBC alone (examples/python_ecu, no aeb-hil
code) on the bench: it PASSes through both actuation paths in lockstep and realtime, and every
way it can misbehave FAILs it with the matching DUT fault, never a PASS."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
ECU = ROOT / "examples" / "python_ecu" / "minimal_ecu.py"
SCENARIO = ["--system", "radar", "--field", "open", "--ego-kph", "30", "--target-kph", "30"]


def _run(
    tmp_path: Path, mode: str, *ecu_args: str
) -> tuple[subprocess.CompletedProcess[str], dict]:
    result = tmp_path / "run.json"
    dut = f"{sys.executable} {ECU} --mode {mode} {' '.join(ecu_args)}"
    proc = subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "run", "--mode", mode, *SCENARIO,
         "--dut", "external", "--dut-cmd", dut, "--start-timeout", "10", "--json", str(result)],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode in (0, 3), proc.stderr
    return proc, json.loads(result.read_text())


def _valid_or_skip(record: dict) -> None:
    """A realtime run the machine could not keep up with says so; it is not the DUT's verdict."""
    if record["verdict"] == "INVALID":
        pytest.skip(f"the bench could not keep real time here: {record['invalid_reasons']}")


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("actuation", ["pedal", "decel"])
def test_the_contract_ecu_passes(tmp_path: Path, mode: str, actuation: str) -> None:
    proc, record = _run(tmp_path, mode, "--actuation", actuation)
    _valid_or_skip(record)
    assert record["verdict"] == "PASS", record["verdict_reason"]
    assert proc.stdout.startswith("PASS: ")
    assert record["aeb_activated"] and not record["collision"] and not record["dut_faults"]
    assert record["stop_distance_m"] > 5.0  # it really braked: stopped well short


FAULTS = {
    "silent": {"timeout"},
    "bad-crc": {"e2e", "timeout"},
    "frozen-counter": {"e2e", "timeout"},
    "out-of-range": {"range", "timeout"},
    "exit": {"exited"},
}


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_misbehaving_ecu_fails_with_its_fault(tmp_path: Path, mode: str, fault: str) -> None:
    proc, record = _run(tmp_path, mode, "--fault", fault)
    assert record["verdict"] != "PASS" and not record["passed"]
    if record["verdict"] == "INVALID":  # realtime on a machine too busy: still never a pass
        return
    assert record["verdict"] == "FAIL", record
    kinds = {f["kind"] for f in record["dut_faults"]}
    assert FAULTS[fault] <= kinds, record["dut_faults"]
    assert proc.stdout.startswith("FAIL: DUT fault ")
    first = min(f["t_s"] for f in record["dut_faults"])
    # it misbehaves 0.2 s after it starts braking: detected within the 30 ms timeout, or the
    # runner's 10 ms poll of an exited process (plus its lateness in realtime)
    after_braking = first - record["request_start_s"]
    assert 0.15 < after_braking < 0.6, (after_braking, record["dut_faults"])


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_hung_ecu_fails(tmp_path: Path, mode: str) -> None:
    _, record = _run(tmp_path, mode, "--fault", "hang")
    assert record["verdict"] != "PASS"
    if record["verdict"] == "INVALID":
        return
    kinds = {f["kind"] for f in record["dut_faults"]}
    assert "hung" in kinds, record["dut_faults"]
