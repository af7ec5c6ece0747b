"""The end-to-end suite on a real vcan0 (issue: CI on vcan0, C firmware on the bus).

- ``hil run`` in lockstep for radar, Type A and Type B at 60/60 km/h with -i socketcan -c vcan0,
  with can-utils' own ``candump -L vcan0`` recording beside our recorder; both traces decoded
  with ``cantools decode`` and compared frame by frame;
- the C firmware (examples/firmware_c) as the DUT in realtime: it avoids the collision at
  30/30 km/h in the open field, with ``candump -L -r 8388608`` beside our recorder (the same
  frames); under software emulation such a run is INVALID (the bench cannot keep real time),
  and a firmware killed mid-run (``--kill dut@2``) FAILs with the fault ``exited``, no hang.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

# Python under QEMU's software emulation starts slowly (seconds per import, more when the host
# is busy): generous start timeouts and test timeouts, no timing assertions beyond "no hang"
pytestmark = [pytest.mark.vcan, pytest.mark.timeout(1200)]
START = ["--start-timeout", "300"]

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "examples" / "firmware_c" / "build" / "aeb_fw"
BUS = ["-i", "socketcan", "-c", "vcan0"]
LINE = re.compile(r"^\((?P<ts>[\d.]+)\)\s+(?P<iface>\S+)\s+(?P<frame>[0-9A-Fa-f]+#\S*)")
OUT = Path(os.environ.get("AEB_HIL_VM_OUT", "")) if os.environ.get("AEB_HIL_VM_OUT") else None


def _hil(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _frames(path: Path) -> list[str]:
    """ID#DATA of every frame of a candump -L file, in order."""
    out = []
    for line in path.read_text().splitlines():
        m = LINE.match(line)
        if m:
            out.append(m["frame"].upper())
    return out


def _by_id(frames: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for frame in frames:
        out.setdefault(frame.split("#")[0], []).append(frame)
    return out


def _decode(path: Path) -> list[str]:
    """cantools decode of a candump -L file, timestamps and interface names stripped."""
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "aeb_hil/dbc/vehicle.dbc"],
        stdin=path.open(),
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    # the echoed frame line differs only in time, interface and python-can's " R"/" T" marker
    out = []
    for line in proc.stdout.splitlines():
        line = re.sub(r"^\([\d.]+\)\s+\S+\s+", "", line)
        out.append(re.sub(r"^(\S+#\S*)\s+[RT](\s+::)", r"\1\2", line))
    return out


def _record(name: str, data: dict) -> None:
    if OUT is not None:
        (OUT / f"{name}.json").write_text(json.dumps(data, indent=1))


@pytest.mark.parametrize("system", ["radar", "type-a", "type-b"])
def test_lockstep_on_vcan0_with_candump_beside_our_recorder(system: str, tmp_path: Path) -> None:
    assert shutil.which("candump"), "can-utils' candump is needed (tools/vm-deps.sh)"
    ours, theirs, result = tmp_path / "ours.log", tmp_path / "candump.log", tmp_path / "run.json"
    with theirs.open("w") as sink:
        candump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=sink)
    try:
        time.sleep(0.5)  # candump listening before the first frame
        proc = _hil(
            "run",
            "--mode",
            "lockstep",
            *BUS,
            "--system",
            system,
            "--field",
            "obstructed",
            "--ego-kph",
            "60",
            "--target-kph",
            "60",
            "--trace",
            str(ours),
            "--json",
            str(result),
            *START,
        )
        time.sleep(0.5)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr
    record = json.loads(result.read_text())
    assert record["mode"] == "lockstep" and record["system"] == system
    assert not record["dut_faults"] and record["valid"], record["verdict_reason"]
    our_frames, their_frames = _frames(ours), _frames(theirs)
    assert len(our_frames) > 5000
    assert our_frames == their_frames
    assert _decode(ours) == _decode(theirs)
    _record(
        f"vcan-lockstep-{system}",
        {
            "verdict": {k: v for k, v in record.items() if k != "series"},
            "frames_ours": len(our_frames),
            "frames_candump": len(their_frames),
            "identical": our_frames == their_frames,
        },
    )


def _build_firmware() -> None:
    if not FIRMWARE.exists():
        pytest.fail(f"{FIRMWARE} is not built: make -C examples/firmware_c (before the VM)")


KVM = os.environ.get("AEB_HIL_VM_ACCEL") == "kvm"


def test_c_firmware_in_realtime_with_candump_beside_our_recorder(tmp_path: Path) -> None:
    """The C firmware brakes for the crossing target; a realtime trace of ours equals
    ``candump -L -r 8388608`` frame for frame; and under QEMU's software emulation the bench
    cannot keep real time, which makes the run INVALID with the slowdown, not a verdict.

    Whether the braking avoided the collision is asserted only where the bench keeps real time
    (KVM). Under TCG the plant runs 3-4x slower than the firmware's wall clock (3.45x measured:
    8.37 s simulated in 28.85 s), so the firmware sees every input several times rarer than its
    contract promises: the outcome of such a run means nothing, which is why it is INVALID (on
    a slower CI machine it once ended in a collision)."""
    _build_firmware()
    result, ours, theirs = tmp_path / "fw.json", tmp_path / "fw.log", tmp_path / "candump.log"
    with theirs.open("w") as sink:
        candump = subprocess.Popen(["candump", "-L", "-r", "8388608", "vcan0"], stdout=sink)
    try:
        time.sleep(0.5)  # candump listening before the first frame
        proc = _hil(
            "run",
            "--mode",
            "realtime",
            *BUS,
            "--dut",
            "external",
            "--dut-cmd",
            f"{FIRMWARE} vcan0",
            "--system",
            "radar",
            "--field",
            "open",
            "--ego-kph",
            "30",
            "--target-kph",
            "30",
            *START,
            "--json",
            str(result),
            "--trace",
            str(ours),
        )
        time.sleep(0.5)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=10)
    record = json.loads(result.read_text())
    assert record["aeb_activated"], record  # it saw the target through the DBC and braked
    assert not record["dut_faults"], record["dut_faults"]
    if KVM:
        assert not record["collision"], record
        assert proc.returncode == 0, proc.stderr
    else:  # TCG: Python steps the plant several times slower than real time
        assert proc.returncode == 3, proc.stdout + proc.stderr
        assert record["verdict"] == "INVALID"
        assert any(
            "slower than real time" in r or "overrun" in r for r in record["invalid_reasons"]
        )
        assert proc.stdout.startswith("INVALID: ")
    our_frames, their_frames = _frames(ours), _frames(theirs)
    assert len(our_frames) > 1000
    # frame for frame per sender: every ID's frames in the same order, none lost or extra. (Two
    # senders on different CPUs reach different sockets of vcan0 in different interleavings:
    # the kernel loops a frame back on the sender's CPU, so only each sender's order is one.)
    assert _by_id(our_frames) == _by_id(their_frames)
    stats = _hil("trace", "stats", str(ours))
    _record(
        "vcan-firmware-realtime",
        {
            "verdict": {k: v for k, v in record.items() if k != "series"},
            "frames_ours": len(our_frames),
            "frames_candump": len(their_frames),
            "identical_per_id": _by_id(our_frames) == _by_id(their_frames),
            "trace_stats": stats.stdout[-4000:],
        },
    )


def test_firmware_killed_mid_run_fails_it_without_a_hang(tmp_path: Path) -> None:
    """``--kill dut@2`` (simulated seconds): the run ends with the DUT fault ``exited``."""
    _build_firmware()
    result = tmp_path / "killed.json"
    started = time.monotonic()
    proc = _hil(
        "run",
        "--mode",
        "realtime",
        *BUS,
        "--dut",
        "external",
        "--dut-cmd",
        f"{FIRMWARE} vcan0",
        "--system",
        "radar",
        "--field",
        "open",
        "--ego-kph",
        "20",
        "--target-kph",
        "20",
        *START,
        "--kill",
        "dut@2",
        "--json",
        str(result),
    )
    assert proc.returncode in (0, 3), proc.stderr
    record = json.loads(result.read_text())
    assert record["verdict"] != "PASS"
    exited = [f for f in record["dut_faults"] if f["kind"] == "exited"]
    assert exited and "killed by --kill" in exited[0]["detail"], record["dut_faults"]
    assert 2.0 <= exited[0]["t_s"] <= 2.5  # the run ended within 0.5 s of simulated time
    leftover = subprocess.run(
        ["pgrep", "-f", "aeb_hil.plant.cli|aeb_fw"], capture_output=True, text=True
    )
    assert leftover.stdout.strip() == ""
    _record(
        "vcan-firmware-killed",
        {
            "exited_fault": exited[0],
            "verdict": record["verdict"],
            "total_s": round(time.monotonic() - started, 1),
        },
    )
