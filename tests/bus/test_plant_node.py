"""The plant node on python-can's virtual bus, driven by a scripted brake command."""

from __future__ import annotations

import uuid
from collections import defaultdict

import can
import numpy as np
import pytest

from aeb_hil.dbc.codec import Codec
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.node import PlantNode

BRAKE_ON_S = 1.0
SIM_S = 3.0


def _brake_frame(codec: Codec, pedal: float, active: bool, throttle_cut: bool) -> can.Message:
    return codec.encode(
        "AEB_BrakeRequest",
        {
            "BrakeRequestActive": int(active),
            "ThrottleCut": int(throttle_cut),
            "WarningRequest": 0,
            "DecelRequest": 8.0 if active else 0.0,
            "BrakePedalCmd": pedal,
            "AebState": 3 if active else 1,
            "AebStage": 1 if active else 0,
            "ActiveSystem": 1,
            "ActuationMode": 0,
        },
    )


def drive(config: PlantConfig, *, script_ecu: bool = True, stop_commands_at_s: float = 1e9):
    """Run the plant for SIM_S with a fake ECU that brakes from BRAKE_ON_S; collect frames."""
    channel = f"plant-test-{uuid.uuid4().hex}"
    frames: dict[str, list] = defaultdict(list)
    rx = Codec()
    ecu_codec = Codec()
    with (
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as plant_bus,
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as ecu_bus,
    ):
        plant = PlantNode(plant_bus, Codec(), config)
        schedule = plant.schedule
        plant.publish(plant.k, schedule.frames_due(plant.k))
        while plant.now_s < SIM_S and not plant.finished:
            if schedule.tick_due(plant.k) and script_ecu and plant.now_s < stop_commands_at_s:
                on = plant.now_s >= BRAKE_ON_S
                msg = _brake_frame(ecu_codec, 1.0 if on else 0.0, on, on)
                msg.timestamp = plant.now_s
                ecu_bus.send(msg)
                plant.poll()
            while (msg := ecu_bus.recv(timeout=0)) is not None:
                frame = rx.decode(msg)
                assert frame is not None, msg
                frames[frame.name].append(frame)
            plant.advance()
            plant.publish(plant.k, schedule.frames_due(plant.k))
        return plant, frames, rx


@pytest.fixture(scope="module")
def braking_run():
    # the scripted ECU brakes at BRAKE_ON_S: a 5 s lead keeps the target in radar range by then
    return drive(
        PlantConfig(ego_speed_mps=50 / 3.6, target_speed_mps=20 / 3.6, seed=3, lead_time_s=5.0)
    )


def test_every_frame_valid_and_at_its_dbc_rate(braking_run) -> None:
    plant, frames, rx = braking_run
    codec = plant.codec
    assert not rx.rx_rejected, rx.rx_rejected
    periodic = [name for name, _ in plant.schedule.frames]
    assert set(periodic) <= set(frames)
    for name in periodic:
        cycle = codec.cycle_time_s(name)
        stamps = np.array([f.timestamp for f in frames[name]])
        periods = np.diff(stamps)
        assert periods.size > 5, name
        assert np.all(np.abs(periods - cycle) <= 0.05 * cycle), name
        assert all(f.e2e.fresh for f in frames[name])


def test_values_within_dbc_ranges(braking_run) -> None:
    plant, frames, _ = braking_run
    for name, decoded in frames.items():
        limits = plant.codec.limits(name)
        for frame in decoded:
            for sig, value in frame.signals.items():
                lo, hi = limits[sig]
                assert lo - 1e-9 <= value <= hi + 1e-9, (name, sig, value)


def test_scripted_brake_command_decelerates_the_ego(braking_run) -> None:
    _, frames, _ = braking_run
    speed = [(f.timestamp, f.signals["VehicleSpeed"]) for f in frames["ESC_VehicleSpeed"]]
    before = [v for t, v in speed if t < BRAKE_ON_S]
    after = [v for t, v in speed if t > BRAKE_ON_S + 1.7]
    assert min(before) == pytest.approx(50 / 3.6, abs=0.3)
    assert after and max(after) < 0.3  # 13.9 m/s at ~8 m/s^2 stops ~1.8 s after the command
    pressure = [f.signals["MasterCylPressure"] for f in frames["ESC_BrakePressure"]]
    assert max(pressure) > 50.0
    ax = [f.signals["LongAccel"] for f in frames["ACU_IMU"] if 1.3 < f.timestamp < 2.0]
    assert np.mean(ax) < -6.5


def test_radar_sees_the_crossing_target_in_the_open_field(braking_run) -> None:
    _, frames, _ = braking_run
    seen = [f for n in ("RadarF_Obj0", "RadarR_Obj0") for f in frames[n] if f.signals["ObjValid"]]
    assert seen
    # the target comes from the right: negative lateral positions, moving left (vy > 0)
    assert all(f.signals["VrelLat"] > 0 for f in seen)


def test_v2x_frames_carry_the_target_and_its_age() -> None:
    _, frames, _ = drive(PlantConfig(seed=1, latency_s=0.05), script_ecu=False)
    pos, motion = frames["V2X_RemotePos"], frames["V2X_RemoteMotion"]
    assert len(pos) == len(motion) >= 20
    ages = [f.signals["MsgAge"] for f in motion]
    assert all(45 <= a <= 55 for a in ages)
    assert all(abs(f.signals["Heading"] - np.pi / 2) < 0.05 for f in motion)


def test_brake_command_timeout_falls_back_to_the_driver() -> None:
    plant, frames, _ = drive(
        PlantConfig(ego_speed_mps=50 / 3.6, target_speed_mps=20 / 3.6, seed=3),
        stop_commands_at_s=1.5,
    )
    assert plant.command_timeouts == 1
    pressure = [(f.timestamp, f.signals["MasterCylPressure"]) for f in frames["ESC_BrakePressure"]]
    assert max(p for t, p in pressure if 1.2 < t < 1.5) > 50.0
    assert max(p for t, p in pressure if t > 2.2) < 1.0  # released (hydraulic lag ~0.1 s)


def test_corrupted_brake_command_is_ignored_and_counted() -> None:
    channel = f"plant-test-{uuid.uuid4().hex}"
    with (
        can.Bus(interface="virtual", channel=channel) as plant_bus,
        can.Bus(interface="virtual", channel=channel) as ecu_bus,
    ):
        plant = PlantNode(plant_bus, Codec(), PlantConfig(seed=2))
        ecu_codec = Codec()
        msg = _brake_frame(ecu_codec, 1.0, True, True)
        msg.data[4] ^= 0x10
        ecu_bus.send(msg)
        plant.poll()
        assert plant.rejected_commands == 1
        assert plant.cmd_pedal == 0.0 and not plant.cmd_throttle_cut


@pytest.mark.parametrize(
    ("field", "value"),
    [("mu", 0.0), ("mu", 1.6), ("ego_speed_mps", -1.0), ("target_speed_mps", 60.0)],
)
def test_invalid_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        PlantConfig(**{field: value})
