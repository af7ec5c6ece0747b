"""The end-to-end suite on a real vcan0 (issue: CI on vcan0, C firmware on the bus).

- ``hil run`` in lockstep for radar, Type A and Type B at 60/60 km/h with -i socketcan -c vcan0,
  with can-utils' own ``candump -L vcan0`` recording beside our recorder; both traces decoded
  with ``cantools decode`` and compared frame by frame;
- the C firmware (examples/firmware_c) as the DUT in realtime: it avoids the collision at
  30/30 km/h in the open field, and a firmware killed mid-run is reported, without a hang.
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
        )
        time.sleep(0.5)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr
    record = json.loads(result.read_text())
    assert record["mode"] == "lockstep" and record["system"] == system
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


def test_c_firmware_avoids_the_collision_in_realtime(tmp_path: Path) -> None:
    _build_firmware()
    result, trace = tmp_path / "fw.json", tmp_path / "fw.log"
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
        "--start-timeout",
        "300",
        "--json",
        str(result),
        "--trace",
        str(trace),
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads(result.read_text())
    assert record["aeb_activated"] and not record["collision"], record
    stats = _hil("trace", "stats", str(trace))
    _record(
        "vcan-firmware-realtime",
        {
            "verdict": {k: v for k, v in record.items() if k != "series"},
            "trace_stats": stats.stdout[-4000:],
        },
    )


def test_firmware_killed_mid_run_is_reported_without_a_hang() -> None:
    _build_firmware()
    started = time.monotonic()
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "aeb_hil.hil_runner.cli",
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
            "--start-timeout",
            "300",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        # wait until the plant is stepping (its process exists and the firmware answers)
        deadline = time.monotonic() + 400
        while subprocess.run(["pgrep", "-f", "aeb_hil.plant.node"], capture_output=True).returncode:
            assert time.monotonic() < deadline, "the plant never started"
            time.sleep(0.2)
        time.sleep(3.0)
        killed_at = time.monotonic()
        subprocess.run(["pkill", "-KILL", "-x", "aeb_fw"], check=True)
        _, stderr = run.communicate(timeout=60)
        detected_s = time.monotonic() - killed_at
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode != 0
    assert stderr.startswith("error: ") and "DUT process exited" in stderr, stderr
    assert detected_s < 15  # python start-up under emulation dominates; the poll is 50 ms
    leftover = subprocess.run(
        ["pgrep", "-f", "aeb_hil.plant.node|aeb_fw"], capture_output=True, text=True
    )
    assert leftover.stdout.strip() == ""
    _record(
        "vcan-firmware-killed",
        {
            "detected_after_kill_s": round(detected_s, 3),
            "total_s": round(time.monotonic() - started, 1),
            "stderr": stderr.strip(),
        },
    )
