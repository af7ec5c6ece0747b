"""The example AEB firmware in C (examples/firmware_c), run in its host test mode.

The firmware is built with make (cantools generates its frame packing from
aeb_hil/dbc/vehicle.dbc), then
fed candump -L logs made here with :class:`dbc.codec.Codec` (valid E2E) through
``aeb_fw --stdio``, which uses the log timestamps as its clock. Its output frames are decoded with
a fresh ``Codec``: every one must pass the CRC and counter checks. Scenarios are open loop: the
ego's speed is scripted, the firmware's braking does not act back on it.

Calibration values are read from ``aeb_config.h`` so that the tests follow a recalibration.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import can
import pytest

from aeb_hil.dbc.codec import Codec, E2EStatus, e2e_checksum

ROOT = Path(__file__).resolve().parents[2]
FW_DIR = ROOT / "examples" / "firmware_c"
CONFIG_H = FW_DIR / "aeb_config.h"
KMH = 1.0 / 3.6
T0_US = 1_000_000_000  # log start time (arbitrary, like a candump epoch timestamp)
IFNAME = "vcan0"
RADARS = ("RadarF", "RadarL", "RadarR")
SLOTS = 4
TARGET_SLOT = "RadarR_Obj0"  # target from the right: the right corner radar sees it
RUN_TIMEOUT_S = 60  # generous bound on one firmware run (a hang fails instead of blocking)

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or shutil.which("make") is None,
    reason="the C firmware needs the system gcc and make, which are not installed",
)


def _config_value(name: str) -> float:
    """A plain numeric ``#define`` of aeb_config.h (the firmware's calibration header)."""
    text = CONFIG_H.read_text(encoding="utf-8")
    number = r"0x[0-9a-fA-F]+u?|[-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?"
    match = re.search(rf"^#define {name} \(?({number})\)?\s*(?:/\*.*)?$", text, re.MULTILINE)
    assert match, f"{name} not found as a numeric #define in {CONFIG_H.name}"
    value = match.group(1)
    return float(int(value.rstrip("u"), 16)) if value.startswith("0x") else float(value)


def _config_kmh(name: str) -> float:
    """A ``#define NAME (x * AEB_KMH_TO_MPS)`` of aeb_config.h, in m/s."""
    text = CONFIG_H.read_text(encoding="utf-8")
    match = re.search(rf"^#define {name} \(([0-9.]+) \* AEB_KMH_TO_MPS\)", text, re.MULTILINE)
    assert match, f"{name} not found as a km/h #define in {CONFIG_H.name}"
    return float(match.group(1)) * KMH


TTC_BRAKE_S = _config_value("AEB_TTC_BRAKE_S")
SPEED_A_MPS = _config_kmh("AEB_SPEED_A_MPS")
SPEED_B_MPS = _config_kmh("AEB_SPEED_B_MPS")
STAGE_FROM_START_SPEED = _config_value("AEB_STAGE_FROM_START_SPEED")
TTC_WARNING_S = _config_value("AEB_TTC_WARNING_S")
LEVEL_A = _config_value("AEB_LEVEL_A_MPS2")
LEVEL_B = _config_value("AEB_LEVEL_B_MPS2")
LEVEL_C = _config_value("AEB_LEVEL_C_MPS2")
STAGE_A_TIME_S = _config_value("AEB_STAGE_A_TIME_S")
PEDAL_GAIN = _config_value("AEB_DECEL_PER_UNIT_PEDAL_MPS2")
HOLD_TIME_S = _config_value("AEB_HOLD_TIME_S")
HOLD_PEDAL = _config_value("AEB_HOLD_PEDAL_CMD")
TIMEOUT_CYCLES = _config_value("AEB_TIMEOUT_CYCLES")
VY_MIN_MPS = _config_value("AEB_VY_MIN_MPS")
FAULT_SPEED = int(_config_value("AEB_FAULT_SPEED"))
FAULT_E2E = int(_config_value("AEB_FAULT_E2E"))
FAULT_RADAR = int(_config_value("AEB_FAULT_RADAR"))


# --- build -------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Build:
    binary: Path
    build_dir: Path
    output: str  # make's stdout + stderr


def _make(build_dir: Path, *extra: str) -> Build:
    python = sys.executable
    cmd = [
        "make",
        "-B",  # always a full build: generate, compile every file
        "-j4",
        "-C",
        str(FW_DIR),
        f"BUILD_DIR={build_dir}",
        f"PYTHON={python}",
        *extra,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"make failed:\n{output}"
    return Build(build_dir / "aeb_fw", build_dir, output)


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Build:
    return _make(tmp_path_factory.mktemp("fw_build"))


@pytest.fixture(scope="module")
def firmware(build: Build) -> Path:
    return build.binary


# --- scenario: ego on +x, target crossing from the right ----------------------------------------
@dataclass(frozen=True, slots=True)
class Scenario:
    """Open-loop crossing: the ego front reaches the crossing point at ``ego_ttr_s``; the target
    (moving +y, from the right) reaches it ``target_lead_s`` earlier (0 = collision course)."""

    ego_speed_mps: float = 30.0 * KMH
    target_speed_mps: float = 30.0 * KMH
    ego_ttr_s: float = 4.0
    target_lead_s: float = 0.0
    duration_s: float = 4.5
    target_vx_mps: float = 0.0  # absolute target velocity along the ego axis
    decel_from_s: float | None = None  # scripted ego deceleration (stands in for the brakes)
    decel_mps2: float = 8.0
    speed_until_s: float | None = None  # ESC_VehicleSpeed frames stop after this time
    with_target: bool = True

    def true_ttc_s(self, t_s: float) -> float:
        """Time to the crossing at constant speed (collision course: both TTRs)."""
        return self.ego_ttr_s - t_s


@dataclass(slots=True)
class Run:
    brake: list[tuple[float, Mapping[str, Any]]] = field(default_factory=list)
    status: list[tuple[float, Mapping[str, Any]]] = field(default_factory=list)
    stderr: str = ""

    def first(self, pred: Callable[[Mapping[str, Any]], bool]) -> float | None:
        return next((t for t, s in self.brake if pred(s)), None)

    def stat(self, name: str) -> int:
        match = re.search(rf"\b{re.escape(name)}=(\d+)", self.stderr)
        assert match, f"no {name} in the firmware's summary: {self.stderr!r}"
        return int(match.group(1))


def _choice(codec: Codec, message: str, signal_name: str, label: str) -> int:
    """The VAL_ value of ``label`` (the DBC is the contract, no literal enum values)."""
    sig = codec.message(message).get_signal_by_name(signal_name)
    for value, name in (sig.choices or {}).items():
        if str(name) == label:
            return int(value)
    raise AssertionError(f"{message}.{signal_name} has no VAL_ {label}")


REF = Codec()
STATE = {
    label: _choice(REF, "AEB_BrakeRequest", "AebState", label)
    for label in ("Standby", "Warning", "Braking", "Hold", "Fault")
}
STAGE = {
    label: _choice(REF, "AEB_BrakeRequest", "AebStage", label)
    for label in ("None", "LevelA", "LevelB", "LevelC")
}
SYSTEM_RADAR = _choice(REF, "AEB_BrakeRequest", "ActiveSystem", "Radar")
SYSTEM_NONE = _choice(REF, "AEB_BrakeRequest", "ActiveSystem", "None")
CONFIGURED_RADAR = _choice(REF, "AEB_Status", "ConfiguredSystem", "Radar")
TRIGGER_TTC_RADAR = _choice(REF, "AEB_Status", "AebTrigger", "TtcRadar")
# |vy| on the DBC grid of VrelLat just below / just above the calibrated threshold AEB_VY_MIN_MPS
# (the radar frame quantizes the target velocity; a margin of 1 % of a step keeps both sides
# clear of the strict comparison): 0.5 and 0.6 m/s with the 2 km/h calibration.
_VY_RES_MPS = float(REF.message(TARGET_SLOT).get_signal_by_name("VrelLat").scale)
VY_BELOW_MPS = math.floor(VY_MIN_MPS / _VY_RES_MPS - 0.01) * _VY_RES_MPS
VY_ABOVE_MPS = math.ceil(VY_MIN_MPS / _VY_RES_MPS + 0.01) * _VY_RES_MPS
TICK_S = REF.cycle_time_s("AEB_BrakeRequest") or 0.0
STATUS_S = REF.cycle_time_s("AEB_Status") or 0.0
STEP_US = round(TICK_S * 1e6)


def _every(name: str) -> int:
    """A message's period in log steps (one step = one ECU tick)."""
    period = REF.cycle_time_s(name)
    assert period is not None
    return round(period / TICK_S)


Frame = tuple[int, can.Message]  # (log time in us, frame)
Mutator = Callable[[int, str, can.Message], list[Frame]]


def _ego_motion(sc: Scenario, t_s: float) -> tuple[float, float]:
    """(distance travelled by the ego front, speed) at t under the scripted speed profile."""
    v0 = sc.ego_speed_mps
    if sc.decel_from_s is None or t_s <= sc.decel_from_s:
        return v0 * t_s, v0
    x0 = v0 * sc.decel_from_s
    tau = t_s - sc.decel_from_s
    t_stop = v0 / sc.decel_mps2
    if tau >= t_stop:
        return x0 + v0 * t_stop - 0.5 * sc.decel_mps2 * t_stop**2, 0.0
    return x0 + v0 * tau - 0.5 * sc.decel_mps2 * tau**2, v0 - sc.decel_mps2 * tau


def _target_object(sc: Scenario, t_s: float) -> dict[str, float]:
    """Radar object of the target: position and velocity relative to the ego, ego frame."""
    ego_x, ego_v = _ego_motion(sc, t_s)
    crossing_x = sc.ego_speed_mps * sc.ego_ttr_s
    t_target = sc.ego_ttr_s - sc.target_lead_s  # target at the crossing point
    return {
        "ObjValid": 1,
        "ObjId": 7,
        "DistLong": crossing_x + sc.target_vx_mps * (t_s - t_target) - ego_x,
        "DistLat": -sc.target_speed_mps * (t_target - t_s),
        "VrelLong": sc.target_vx_mps - ego_v,
        "VrelLat": sc.target_speed_mps,
    }


EMPTY_OBJECT = {
    "ObjValid": 0,
    "ObjId": 0,
    "DistLong": 0.0,
    "DistLat": 0.0,
    "VrelLong": 0.0,
    "VrelLat": 0.0,
}


def make_log(sc: Scenario, codec: Codec, mutate: Mutator | None = None) -> list[Frame]:
    """Frames at their DBC periods, in time order; ``mutate`` may replace/add frames."""
    frames: list[Frame] = []
    n_steps = round(sc.duration_s / TICK_S)
    every_speed, every_imu = _every("ESC_VehicleSpeed"), _every("ACU_IMU")
    every_radar = _every(f"{TARGET_SLOT}")
    for k in range(n_steps + 1):
        t_us = T0_US + k * STEP_US
        t_s = k * TICK_S
        out: list[tuple[str, dict[str, float]]] = []
        _, v = _ego_motion(sc, t_s)
        stopped = sc.decel_from_s is not None and t_s > sc.decel_from_s
        if k % every_speed == 0 and (sc.speed_until_s is None or t_s <= sc.speed_until_s + 1e-9):
            out.append(
                (
                    "ESC_VehicleSpeed",
                    {"SpeedValid": 1, "StandStill": int(v == 0.0), "VehicleSpeed": v},
                )
            )
        if k % every_imu == 0:
            ax = -sc.decel_mps2 if stopped and v > 0.0 else 0.0
            out.append(("ACU_IMU", {"LongAccel": ax, "LatAccel": 0.0, "YawRate": 0.0}))
        if k % every_radar == 0:
            for radar in RADARS:
                for slot in range(SLOTS):
                    name = f"{radar}_Obj{slot}"
                    obj = (
                        _target_object(sc, t_s) if sc.with_target and name == TARGET_SLOT else None
                    )
                    out.append((name, obj if obj is not None else EMPTY_OBJECT))
        for name, sig in out:
            msg = codec.encode(name, sig, timestamp=t_us / 1e6)
            frames.extend(mutate(t_us, name, msg) if mutate else [(t_us, msg)])
    frames.sort(key=lambda f: f[0])  # stable: same-time frames keep their order
    return frames


def _log_text(frames: list[Frame]) -> str:
    return "".join(
        f"({t // 1_000_000}.{t % 1_000_000:06d}) {IFNAME} "
        f"{m.arbitration_id:03X}#{bytes(m.data).hex().upper()}\n"
        for t, m in frames
    )


LINE = re.compile(r"^\((\d+)\.(\d{6})\) (\S+) ([0-9A-F]{3})#([0-9A-F]*)$")


def run_firmware(firmware: Path, frames: list[Frame]) -> Run:
    proc = subprocess.run(
        [str(firmware), "--stdio"],
        input=_log_text(frames),
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rx = Codec()  # the receiving side: its own counters
    run = Run(stderr=proc.stderr)
    for line in proc.stdout.splitlines():
        match = LINE.match(line)
        assert match, f"not a candump -L line: {line!r}"
        t_us = int(match.group(1)) * 1_000_000 + int(match.group(2))
        assert match.group(3) == IFNAME
        msg = can.Message(
            arbitration_id=int(match.group(4), 16),
            is_extended_id=False,
            data=bytes.fromhex(match.group(5)),
            timestamp=t_us / 1e6,
        )
        frame = rx.decode(msg)
        assert frame is not None, f"unknown frame {line!r}"
        # every output frame is fresh: valid CRC, counter exactly +1 (no gap, no repeat)
        assert frame.e2e in (E2EStatus.INITIAL, E2EStatus.OK), (line, frame.e2e)
        t_s = (t_us - T0_US) / 1e6
        if frame.name == "AEB_BrakeRequest":
            run.brake.append((t_s, frame.signals))
        elif frame.name == "AEB_Status":
            run.status.append((t_s, frame.signals))
        else:
            raise AssertionError(f"unexpected output frame {frame.name}")
    return run


def braking(s: Mapping[str, Any]) -> bool:
    return bool(s["BrakeRequestActive"])


# --- build ---------------------------------------------------------------------------------------
def test_build_uses_strict_flags_and_is_warning_free(build: Build) -> None:
    compiles = [line for line in build.output.splitlines() if " -c " in line]
    sources = {Path(line.split(" -c ")[1].split()[0]).name for line in compiles}
    assert sources == {"aeb_e2e.c", "aeb_logic.c", "aeb_node.c", "main.c", "vehicle.c"}
    for line in compiles:
        for flag in ("-Wall", "-Wextra", "-Werror", "-O2", "-std=c11"):
            assert flag in line.split(), (flag, line)
    assert "warning:" not in build.output
    assert "generate_c_source" in build.output  # packing is generated, not hand-written
    generated = build.build_dir / "generated"
    assert {p.name for p in generated.iterdir()} >= {"vehicle.c", "vehicle.h", "vehicle_meta.h"}
    assert not (FW_DIR / "vehicle.c").exists()  # nothing generated next to the sources
    assert os.access(build.binary, os.X_OK)


# --- main scenario: collision course ------------------------------------------------------------
def test_collision_course_warns_then_brakes_just_under_the_ttc_threshold(firmware: Path) -> None:
    sc = Scenario()
    run = run_firmware(firmware, make_log(sc, Codec()))

    # cycle times of the DBC
    times = [t for t, _ in run.brake]
    assert all(math.isclose(b - a, TICK_S, abs_tol=1e-9) for a, b in itertools.pairwise(times))
    st_times = [t for t, _ in run.status]
    assert all(math.isclose(b - a, STATUS_S, abs_tol=1e-9) for a, b in itertools.pairwise(st_times))
    assert len(run.brake) >= round(sc.duration_s / TICK_S)

    t_warn = run.first(lambda s: bool(s["WarningRequest"]))
    t_brake = run.first(braking)
    assert t_warn is not None and t_brake is not None
    assert t_warn < t_brake
    # released once the target (front at the crossing point at ego_ttr_s, 8.3 m/s) is more than
    # AEB_PATH_HALF_WIDTH_M past the ego's line: about 0.3 s after ego_ttr_s, not before
    t_release = next(t for t, s in run.brake if t > t_brake and not braking(s))
    assert sc.ego_ttr_s < t_release < sc.ego_ttr_s + 0.5
    # first braking at the first radar update with TTC < 1.5 s: true TTC just under 1.5 s
    # (radar objects every 50 ms and quantised to 0.1 m, 0.1 m/s)
    assert TTC_BRAKE_S - 0.07 < sc.true_ttc_s(t_brake) <= TTC_BRAKE_S + 0.02
    assert TTC_WARNING_S - 0.07 < sc.true_ttc_s(t_warn) <= TTC_WARNING_S + 0.02
    # the firmware's own TTC, reported in AEB_Status, is just under the threshold
    first_status = next(s for t, s in run.status if t >= t_brake)
    assert first_status["TtcValid"] == 1
    assert TTC_BRAKE_S - 0.07 < first_status["Ttc"] <= TTC_BRAKE_S  # wire step 0.02 s

    for t, s in run.brake:
        if t < t_warn:
            assert (s["AebState"], s["WarningRequest"], s["DecelRequest"]) == (
                STATE["Standby"],
                0,
                0.0,
            )
            assert (s["ThrottleCut"], s["ActiveSystem"], s["BrakePedalCmd"]) == (0, SYSTEM_NONE, 0)
        elif t < t_brake:
            assert (s["AebState"], s["WarningRequest"], s["BrakeRequestActive"]) == (
                STATE["Warning"],
                1,
                0,
            )
        elif t < t_release:  # held (open loop: the ego never slows down) ...
            assert s["AebState"] == STATE["Braking"]
            assert (s["BrakeRequestActive"], s["ThrottleCut"], s["WarningRequest"]) == (1, 1, 1)
            assert s["ActiveSystem"] == SYSTEM_RADAR
        else:  # ... until the target has crossed the ego's path and left it (the release rule)
            assert (s["AebState"], s["BrakeRequestActive"]) == (STATE["Standby"], 0)
    for t, s in run.status:
        assert s["ConfiguredSystem"] == CONFIGURED_RADAR
        assert s["AebTrigger"] == (TRIGGER_TTC_RADAR if t_brake <= t < t_release else 0)
        assert s["FaultFlags"] == 0
    assert run.stat("bad-crc") == 0 and run.stat("ignored") == 0


@pytest.mark.parametrize(
    ("ego_kmh", "first_stage", "first_decel", "then_stage", "then_decel"),
    [
        # the firmware sees VehicleSpeed in 0.01 m/s steps: 20 km/h (5.5556 m/s) arrives as
        # 5.56 m/s > v_b, so the boundaries are probed at +-0.1 km/h
        (15.0, "LevelC", "C", "LevelC", "C"),  # v <= 20 km/h: Level C
        (19.9, "LevelC", "C", "LevelC", "C"),
        (20.1, "LevelA", "A", "LevelB", "B"),  # 20 < v <= 40: Level A 300 ms, then Level B
        (30.0, "LevelA", "A", "LevelB", "B"),
        (39.9, "LevelA", "A", "LevelB", "B"),
        (40.1, "LevelA", "A", "LevelA", "A"),  # 40 < v <= 60: Level A
        (55.0, "LevelA", "A", "LevelA", "A"),
    ],
)
def test_stage_per_speed(
    firmware: Path,
    ego_kmh: float,
    first_stage: str,
    first_decel: str,
    then_stage: str,
    then_decel: str,
) -> None:
    levels = {"A": LEVEL_A, "B": LEVEL_B, "C": LEVEL_C}
    sc = Scenario(ego_speed_mps=ego_kmh * KMH)
    run = run_firmware(firmware, make_log(sc, Codec()))
    active = [s for _, s in run.brake if braking(s)]
    n_first = round(STAGE_A_TIME_S / TICK_S)
    assert len(active) > n_first + 10
    for i, s in enumerate(active):
        stage, decel = (first_stage, first_decel) if i < n_first else (then_stage, then_decel)
        assert s["AebStage"] == STAGE[stage], i
        assert s["DecelRequest"] == pytest.approx(levels[decel], abs=0.005)
        # feed-forward pedal: decel / gain, clipped to [0, 1]
        assert s["BrakePedalCmd"] == pytest.approx(min(levels[decel] / PEDAL_GAIN, 1.0), abs=0.001)


def _stage_changes(run: Run) -> list[tuple[float, str]]:
    """(time, stage label) of the braking ticks where the stage changes (first one included)."""
    label = {value: name for name, value in STAGE.items()}
    changes: list[tuple[float, str]] = []
    for t, s in run.brake:
        if braking(s) and (not changes or changes[-1][1] != label[s["AebStage"]]):
            changes.append((t, label[s["AebStage"]]))
    return changes


def _time_at_speed(sc: Scenario, speed_mps: float) -> float:
    """When the scripted (decelerating) ego speed falls to ``speed_mps``."""
    assert sc.decel_from_s is not None
    return sc.decel_from_s + (sc.ego_speed_mps - speed_mps) / sc.decel_mps2


def test_stage_follows_the_current_speed_as_the_ego_slows(firmware: Path) -> None:
    """AEB_STAGE_FROM_START_SPEED 0 (emulator stage_from_start_speed=False): from 50 km/h the
    request steps A -> B -> C when the ego speed falls through v_a, then v_b; the 300 ms of
    Level A are counted from brake start, long over when v_a is crossed, so B follows at once."""
    assert STAGE_FROM_START_SPEED == 0
    sc = Scenario(ego_speed_mps=50.0 * KMH, decel_from_s=4.0 - 1.4, duration_s=8.0)
    changes = _stage_changes(run_firmware(firmware, make_log(sc, Codec())))
    assert [stage for _, stage in changes] == ["LevelA", "LevelB", "LevelC"]
    t_brake = changes[0][0]
    assert _time_at_speed(sc, SPEED_A_MPS) - t_brake > STAGE_A_TIME_S
    # speed frames every 10 ms, quantized to 0.01 m/s: the step follows within a few ticks
    assert changes[1][0] == pytest.approx(_time_at_speed(sc, SPEED_A_MPS), abs=3 * TICK_S)
    assert changes[2][0] == pytest.approx(_time_at_speed(sc, SPEED_B_MPS), abs=3 * TICK_S)


def test_level_a_of_the_middle_band_is_timed_from_brake_start(firmware: Path) -> None:
    """From 42 km/h the speed enters the middle band ~70 ms into braking: Level A continues
    until 300 ms after brake start (not after entering the band), then B, then C."""
    sc = Scenario(ego_speed_mps=42.0 * KMH, decel_from_s=4.0 - 1.5, duration_s=8.0)
    changes = _stage_changes(run_firmware(firmware, make_log(sc, Codec())))
    assert [stage for _, stage in changes] == ["LevelA", "LevelB", "LevelC"]
    t_brake = changes[0][0]
    assert _time_at_speed(sc, SPEED_A_MPS) - t_brake < STAGE_A_TIME_S - 0.1
    assert changes[1][0] - t_brake == pytest.approx(STAGE_A_TIME_S, abs=1e-6)
    assert changes[2][0] == pytest.approx(_time_at_speed(sc, SPEED_B_MPS), abs=3 * TICK_S)


def test_stage_from_start_speed_build_keeps_the_start_stage(tmp_path: Path) -> None:
    """AEB_STAGE_FROM_START_SPEED=1: the stage is chosen once, from the speed at brake start."""
    old = _make(tmp_path / "build", "EXTRA_CPPFLAGS=-DAEB_STAGE_FROM_START_SPEED=1")
    fast = Scenario(ego_speed_mps=50.0 * KMH, decel_from_s=4.0 - 1.4, duration_s=8.0)
    assert [st for _, st in _stage_changes(run_firmware(old.binary, make_log(fast, Codec())))] == [
        "LevelA"
    ]
    mid = Scenario(ego_speed_mps=30.0 * KMH, decel_from_s=4.0 - 1.4, duration_s=8.0)
    assert [st for _, st in _stage_changes(run_firmware(old.binary, make_log(mid, Codec())))] == [
        "LevelA",
        "LevelB",
    ]


def test_braking_is_held_to_standstill_then_hold_then_standby(firmware: Path) -> None:
    # the scripted ego starts to slow down after the firmware has started braking
    decel_from_s = 4.0 - 1.4
    sc = Scenario(decel_from_s=decel_from_s, duration_s=8.0)
    run = run_firmware(firmware, make_log(sc, Codec()))
    t_brake = run.first(braking)
    assert t_brake is not None and t_brake < decel_from_s
    states = [(t, s["AebState"]) for t, s in run.brake]
    t_hold = next(t for t, st in states if st == STATE["Hold"])
    t_stop = decel_from_s + sc.ego_speed_mps / sc.decel_mps2
    assert t_hold < t_stop + 2 * TICK_S  # braking until standstill (speed < 0.2 m/s)
    assert all(st == STATE["Braking"] for t, st in states if t_brake <= t < t_hold)
    hold = [(t, s) for t, s in run.brake if s["AebState"] == STATE["Hold"]]
    assert len(hold) == round(HOLD_TIME_S / TICK_S)
    for _, s in hold:
        assert (s["BrakeRequestActive"], s["DecelRequest"], s["ThrottleCut"]) == (0, 0.0, 1)
        assert s["BrakePedalCmd"] == pytest.approx(HOLD_PEDAL, abs=0.001)
    t_end_hold = hold[-1][0]
    after = [s for t, s in run.brake if t > t_end_hold]
    assert after and all(s["AebState"] == STATE["Standby"] for s in after)
    assert all((s["ThrottleCut"], s["BrakePedalCmd"]) == (0, 0.0) for s in after)


@pytest.mark.parametrize(
    ("lead_s", "brakes"),
    [
        (2.0, False),  # target passes 2 s ahead of the ego: |dTTR| = 2 s > delta
        (-2.0, False),  # target 2 s behind the ego
        (0.5, True),  # well within delta: a conflict
    ],
)
def test_target_passing_ahead_or_behind(firmware: Path, lead_s: float, brakes: bool) -> None:
    sc = Scenario(target_lead_s=lead_s)
    run = run_firmware(firmware, make_log(sc, Codec()))
    assert (run.first(braking) is not None) is brakes
    if not brakes:
        assert run.first(lambda s: bool(s["WarningRequest"])) is None
        assert all(s["TtcValid"] == 0 for _, s in run.status)
        assert all(s["AebState"] == STATE["Standby"] for _, s in run.brake)


@pytest.mark.parametrize(
    ("ego_kmh", "target_kmh", "target_vx_kmh", "brakes"),
    [
        (30.0, 30.0, 0.0, True),
        (4.0, 30.0, 0.0, False),  # ego below 5 km/h
        (65.0, 30.0, 0.0, False),  # ego above 60 km/h
        (30.0, VY_BELOW_MPS / KMH, 0.0, False),  # |vy| just below AEB_VY_MIN_MPS
        (30.0, VY_ABOVE_MPS / KMH, 0.0, True),  # |vy| just above AEB_VY_MIN_MPS
        (30.0, 30.0, 35.0, False),  # path at ~41 deg: not orthogonal
        (30.0, 30.0, -25.0, True),  # path at ~130 deg: still orthogonal
    ],
)
def test_activation_criteria(
    firmware: Path, ego_kmh: float, target_kmh: float, target_vx_kmh: float, brakes: bool
) -> None:
    sc = Scenario(
        ego_speed_mps=ego_kmh * KMH,
        target_speed_mps=target_kmh * KMH,
        target_vx_mps=target_vx_kmh * KMH,
        ego_ttr_s=3.0,
        duration_s=3.0,
    )
    run = run_firmware(firmware, make_log(sc, Codec()))
    assert (run.first(braking) is not None) is brakes


# --- stale and corrupted inputs ------------------------------------------------------------------
@pytest.mark.parametrize(("lost", "brakes"), [("RadarL", True), ("RadarR", False)])
def test_one_radar_out_degrades_the_function_it_does_not_switch_it_off(
    firmware: Path, lost: str, brakes: bool
) -> None:
    """Issue 13.7: with the left radar's frames gone the right one still sees the target and the
    firmware brakes, with FaultFlags.RADAR set; with the right one gone nothing sees this target
    (the scenario puts it in the right radar's slot only), so no braking, and no Fault either."""

    def drop(t_us: int, name: str, msg: can.Message) -> list[Frame]:
        return [] if name.startswith(lost) else [(t_us, msg)]

    run = run_firmware(firmware, make_log(Scenario(), Codec(), drop))
    assert (run.first(braking) is not None) is brakes
    assert all(s["AebState"] != STATE["Fault"] for _, s in run.brake)
    assert all(s["FaultFlags"] & FAULT_RADAR for t, s in run.status if t > 0.2)


def test_fault_and_no_braking_when_speed_frames_stop(firmware: Path) -> None:
    speed_until_s = 1.0
    run = run_firmware(firmware, make_log(Scenario(speed_until_s=speed_until_s), Codec()))
    t_fault = run.first(lambda s: s["AebState"] == STATE["Fault"])
    assert t_fault is not None
    # stale when older than 3 periods of ESC_VehicleSpeed (log time in integer us: exact)
    age_s = t_fault - speed_until_s
    assert TIMEOUT_CYCLES * TICK_S < age_s <= (TIMEOUT_CYCLES + 1) * TICK_S + 1e-9
    assert all(s["AebState"] == STATE["Standby"] for t, s in run.brake if t < t_fault)
    for t, s in run.brake:
        if t >= t_fault:
            assert s["AebState"] == STATE["Fault"]
            assert (s["BrakeRequestActive"], s["WarningRequest"], s["DecelRequest"]) == (0, 0, 0.0)
    assert all(s["FaultFlags"] & FAULT_SPEED for t, s in run.status if t >= t_fault)
    assert all(s["TtcValid"] == 0 for t, s in run.status if t >= t_fault)


def test_braking_released_when_speed_frames_stop_during_braking(firmware: Path) -> None:
    speed_until_s = 4.0 - 1.2
    run = run_firmware(firmware, make_log(Scenario(speed_until_s=speed_until_s), Codec()))
    t_brake = run.first(braking)
    assert t_brake is not None and t_brake < speed_until_s
    limit = speed_until_s + (TIMEOUT_CYCLES + 1) * TICK_S + 1e-9
    after = [s for t, s in run.brake if t >= limit]
    assert after and all(s["AebState"] == STATE["Fault"] and not braking(s) for s in after)
    assert all(s["DecelRequest"] == 0.0 and s["BrakePedalCmd"] == 0.0 for s in after)
    assert all(s["ThrottleCut"] == 1 for s in after)  # latched since braking started


def test_out_of_range_speed_is_rejected(firmware: Path) -> None:
    # VehicleSpeed 200 m/s fits the 16-bit field but not the DBC range [0, 100]
    def mutate(t_us: int, name: str, msg: can.Message) -> list[Frame]:
        if name != "ESC_VehicleSpeed":
            return [(t_us, msg)]
        db_msg = REF.message(name)
        values = dict(cast(Mapping[str, Any], db_msg.decode(bytes(msg.data))))
        values["VehicleSpeed"] = 200.0
        data = bytearray(db_msg.encode(values, strict=False))
        data[0] = e2e_checksum(msg.arbitration_id, data)
        return [
            (t_us, can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False))
        ]

    run = run_firmware(firmware, make_log(Scenario(), Codec(), mutate))
    assert run.stat("bad-value") > 0
    assert run.first(braking) is None
    assert all(s["AebState"] == STATE["Fault"] for t, s in run.brake if t > 0.05)


def _phantom_mutator(kind: str, codec: Codec) -> Mutator:
    """Replace the frames of RadarF_Obj1 by a phantom collision-course target, corrupted by
    ``kind`` ("none" = a valid phantom: the control case)."""
    phantom = Scenario()
    last_counter: list[int] = []

    def mutate(t_us: int, name: str, msg: can.Message) -> list[Frame]:
        if name != "RadarF_Obj1":
            return [(t_us, msg)]
        obj = _target_object(phantom, (t_us - T0_US) / 1e6)
        good = codec.encode(name, obj)
        data = bytearray(good.data)
        if kind == "crc":
            data[0] ^= 0x5A
        elif kind == "payload":
            data[4] ^= 0x08  # one bit of DistLat flipped on the wire
        elif kind in ("repeated", "wrong-sequence"):
            if not last_counter:
                last_counter.append(data[1] & 0x0F)
            else:  # valid CRC, but the counter repeats / jumps by 5
                step = 0 if kind == "repeated" else 5
                last_counter[0] = (last_counter[0] + step) % 16
                data[1] = (data[1] & 0xF0) | last_counter[0]
                data[0] = e2e_checksum(good.arbitration_id, data)
        elif kind == "length":
            data = data[:7]
        return [
            (t_us, can.Message(arbitration_id=good.arbitration_id, data=data, is_extended_id=False))
        ]

    return mutate


@pytest.mark.parametrize(
    ("kind", "status"),
    [
        ("none", None),
        ("crc", "bad-crc"),
        ("payload", "bad-crc"),
        ("repeated", "repeated"),
        ("wrong-sequence", "wrong-sequence"),
        ("length", "bad-length"),
    ],
)
def test_corrupted_phantom_target_is_ignored(firmware: Path, kind: str, status: str | None) -> None:
    codec = Codec()
    sc = Scenario(with_target=False)
    run = run_firmware(firmware, make_log(sc, codec, _phantom_mutator(kind, Codec())))
    if status is None:  # control: the same phantom with valid E2E does trigger braking
        assert run.first(braking) is not None
        return
    assert run.first(braking) is None
    assert run.first(lambda s: bool(s["WarningRequest"])) is None
    assert run.stat(status) > 0
    # the E2E bit reports the rejected frames; the radar itself stays available
    assert all(s["FaultFlags"] & FAULT_E2E for t, s in run.status if t > 0.1)
    assert all(s["AebState"] == STATE["Standby"] for _, s in run.brake)


def test_intermittent_corruption_is_skipped_and_good_frames_still_used(firmware: Path) -> None:
    """Every 3rd speed frame and every 2nd frame of the target's slot fail their CRC: the
    firmware ignores them, counts them, and still brakes on the good ones."""
    seen: dict[str, int] = {}

    def mutate(t_us: int, name: str, msg: can.Message) -> list[Frame]:
        n = seen[name] = seen.get(name, 0) + 1
        bad = (name == "ESC_VehicleSpeed" and n % 3 == 0) or (name == TARGET_SLOT and n % 2 == 0)
        if not bad:
            return [(t_us, msg)]
        data = bytearray(msg.data)
        data[0] ^= 0xFF
        return [
            (t_us, can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False))
        ]

    sc = Scenario()
    run = run_firmware(firmware, make_log(sc, Codec(), mutate))
    corrupted = seen["ESC_VehicleSpeed"] // 3 + seen[TARGET_SLOT] // 2
    assert run.stat("bad-crc") == corrupted
    t_brake = run.first(braking)
    assert t_brake is not None
    # target updates every 100 ms instead of 50 ms: braking starts up to 100 ms later
    assert TTC_BRAKE_S - 0.12 < sc.true_ttc_s(t_brake) <= TTC_BRAKE_S + 0.02
    assert all(s["AebState"] != STATE["Fault"] for _, s in run.brake)


# --- command line ---------------------------------------------------------------------------
def test_missing_interface_exits_2_with_a_clear_message(firmware: Path) -> None:
    proc = subprocess.run(
        [str(firmware), "nosuchcan0"], capture_output=True, text=True, timeout=30, check=False
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: cannot open CAN interface 'nosuchcan0'")


def test_usage_error_exits_2(firmware: Path) -> None:
    proc = subprocess.run([str(firmware)], capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 2 and "usage:" in proc.stderr


def test_bad_lines_are_reported_and_skipped(firmware: Path) -> None:
    frames = make_log(Scenario(duration_s=0.2), Codec())
    text = _log_text(frames)
    lines = text.splitlines(keepends=True)
    lines.insert(5, "this is not a candump line\n")
    lines.insert(9, "(12.5) vcan0 0C0#ZZ\n")
    proc = subprocess.run(
        [str(firmware), "--stdio"],
        input="".join(lines),
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=False,
    )
    assert proc.returncode == 0
    assert re.search(r"\bbad-lines=2\b", proc.stderr), proc.stderr
    assert "line 6: not a candump -L line" in proc.stderr
    assert len(proc.stdout.splitlines()) > 20


def test_sigterm_exits_0(firmware: Path) -> None:
    proc = subprocess.Popen(
        [str(firmware), "--stdio"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(_log_text(make_log(Scenario(duration_s=0.05), Codec())))
        proc.stdin.flush()
        assert LINE.match(proc.stdout.readline().strip())  # running, handler installed
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


# --- calibration ----------------------------------------------------------------------------
def test_vy_threshold_follows_the_emulator_calibration() -> None:
    """aeb_config.h carries the emulator's calibrated |vy| threshold (2 km/h, not 2 m/s)."""
    from aeb_hil.ecu_emulator.logic.activation import ActivationParams

    assert VY_MIN_MPS == pytest.approx(ActivationParams().target_vy_min_mps, abs=1e-9)
    assert VY_BELOW_MPS < VY_MIN_MPS < VY_ABOVE_MPS
    assert VY_ABOVE_MPS - VY_BELOW_MPS == pytest.approx(_VY_RES_MPS)


def test_vy_threshold_is_a_compile_time_constant(firmware: Path, tmp_path: Path) -> None:
    """AEB_VY_MIN_MPS (aeb_config.h) can be overridden at build time: a target with |vy| just
    above the calibrated threshold activates, and no longer does once the threshold is raised
    just above its |vy| (the literal 2 m/s reading works the same way)."""
    sc = Scenario(target_speed_mps=VY_ABOVE_MPS, ego_ttr_s=3.0, duration_s=3.0)
    assert run_firmware(firmware, make_log(sc, Codec())).first(braking) is not None
    raised = VY_ABOVE_MPS + _VY_RES_MPS / 2
    high = _make(tmp_path / "build", f"EXTRA_CPPFLAGS=-DAEB_VY_MIN_MPS={raised!r}")
    assert run_firmware(high.binary, make_log(sc, Codec())).first(braking) is None


# --- same behaviour as the Python ECU emulator --------------------------------------------------
def _emulator_brake_requests(frames: list[Frame]) -> list[Mapping[str, Any]]:
    """The Python emulator (ecu_emulator.node, system radar) on the same log and tick grid."""
    from aeb_hil.ecu_emulator.node import EcuNode, make_params

    node = EcuNode(None, Codec(), make_params("radar"))
    rx = Codec()
    out: list[Mapping[str, Any]] = []
    i, tick_us = 0, frames[0][0]
    while tick_us <= frames[-1][0]:
        while i < len(frames) and frames[i][0] <= tick_us:  # frames at or before the tick
            node.receive(frames[i][1], frames[i][0] * 1000)
            i += 1
        for msg in node.tick(tick_us * 1000):
            frame = rx.decode(msg)
            if frame is not None and frame.name == "AEB_BrakeRequest":
                out.append(frame.signals)
        tick_us += STEP_US
    return out


@pytest.mark.parametrize(
    "sc",
    [
        Scenario(),
        Scenario(ego_speed_mps=15.0 * KMH),
        Scenario(ego_speed_mps=50.0 * KMH),
        Scenario(decel_from_s=4.0 - 1.4, duration_s=8.0),  # braking, hold, standby
        Scenario(ego_speed_mps=50.0 * KMH, decel_from_s=4.0 - 1.4, duration_s=8.0),  # A, B, C
        Scenario(ego_speed_mps=42.0 * KMH, decel_from_s=4.0 - 1.5, duration_s=8.0),
        Scenario(target_lead_s=2.0),
        Scenario(speed_until_s=4.0 - 1.2),
    ],
    ids=[
        "30kmh",
        "15kmh",
        "50kmh",
        "hold",
        "50kmh-slowing",
        "42kmh-slowing",
        "passes-ahead",
        "speed-lost",
    ],
)
def test_same_decisions_as_the_python_emulator(firmware: Path, sc: Scenario) -> None:
    """Tick by tick, the C firmware and the Python emulator agree on everything but the pedal
    (the emulator runs a PI controller, the example firmware feed-forward only). The scenarios
    keep |dTTR| far from delta, where the two delta tables differ."""
    # Frames arrive 1 ms after the tick grid (anchored by an ignored frame at t = 0): exactly
    # 3 periods old never happens, where the emulator's float times make "older than" flaky.
    anchor = Codec().encode("VCU_Pedals", {"AccelPedal": 0.0, "BrakePedal": 0.0, "BrakeSwitch": 0})
    frames = [(T0_US, anchor)] + [(t + 1000, m) for t, m in make_log(sc, Codec())]
    c_out = [s for _, s in run_firmware(firmware, frames).brake]
    py_out = _emulator_brake_requests(frames)
    assert len(c_out) == len(py_out)
    keys = (
        "AebState",
        "AebStage",
        "DecelRequest",
        "WarningRequest",
        "BrakeRequestActive",
        "ThrottleCut",
        "ActiveSystem",
    )
    for k, (c, py) in enumerate(zip(c_out, py_out, strict=True)):
        # documented difference: the firmware keeps the throttle cut latched through a Fault
        # that interrupts braking; the emulator releases it
        compared = [key for key in keys if key != "ThrottleCut" or c["AebState"] != STATE["Fault"]]
        assert {key: c[key] for key in compared} == {key: py[key] for key in compared}, k * TICK_S
