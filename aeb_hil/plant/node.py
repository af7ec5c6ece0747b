"""``aeb-plant``: the world on the bus. Integrates at 1 kHz, publishes every vehicle frame at its
DBC cycle time, consumes the ECU's brake request, and writes the run's ground truth.

Per step k (1 ms): the latest fresh brake command is applied (a command older than
``command_timeout_cycles`` periods, or one failing its E2E check, is not used: the brake falls
back to the driver and the event is counted); the driver, the ego, its wheels and brakes, and
the target advance by one step; frames due at step k+1 are published. In lockstep the plant is
the time master: after the frames due at a step where the ECU has work (every 10 ms) it sends
``HIL_Tick`` and waits for every ``HIL_TickDone`` before it goes on.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import AUTH_FRAME, AuthTarget, SecOcSender, load_key
from aeb_hil.ecu_emulator.logic.enums import AebState, FaultFlag, RadarSensor
from aeb_hil.hil_runner.clock import PLANT_STEP_S, MonotonicClock
from aeb_hil.plant import driver as drv
from aeb_hil.plant import sensors, vehicle
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.world import (
    Field,
    ScenarioParams,
    collided,
    ego_cleared,
    initial_poses,
    target_cleared,
)

if TYPE_CHECKING:
    from aeb_hil.hil_runner.scenario import Scenario

RADAR_PREFIX = {
    RadarSensor.FRONT: "RadarF",
    RadarSensor.LEFT: "RadarL",
    RadarSensor.RIGHT: "RadarR",
}
WHEELS = ("FL", "FR", "RL", "RR")
STOP_SPEED_MPS = 0.05
HIL_NODE_ECU = 1  # HIL_TickDone.NodeId "Ecu"
TARGET_VEHICLE_ID = 1
RADAR_BY_NAME = {"front": RadarSensor.FRONT, "left": RadarSensor.LEFT, "right": RadarSensor.RIGHT}
EVENT_FRAMES = frozenset({"V2X_RemotePos", "V2X_RemoteMotion", *AUTH_FRAME.values()})


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Everything the plant needs for one run (SI units)."""

    ego_speed_mps: float = 60.0 / 3.6
    target_speed_mps: float = 60.0 / 3.6
    field: str = "open"
    mu: float = 0.85
    mu_map: float = 0.85
    latency_s: float = 0.010
    jitter_s: float = 0.0
    loss: float = 0.0
    seed: int = 0
    gnss_mode: str = "rtk"
    max_duration_s: float = 30.0
    command_timeout_cycles: float = 3.0
    ecu_period_steps: int = 10  # AEB_BrakeRequest period in plant steps (checked vs the DBC)
    vehicle: vehicle.VehicleParams = dataclass_field(default_factory=vehicle.VehicleParams)
    building_corner_x_m: float | None = None
    building_corner_y_m: float | None = None
    v2x_key: bytes | None = dataclass_field(default=None, repr=False)  # SecOC key of the gateway
    variant: str = "collision"  # see TARGET_VARIANTS
    offset_s: float = 1.5
    gnss_outage_s: float | None = None
    radar_dropout: str | None = None  # "front" | "left" | "right"

    def __post_init__(self) -> None:
        if not 0.0 < self.mu <= 1.5:
            raise ValueError(f"mu: {self.mu!r} outside (0, 1.5]")
        if not 0.0 <= self.mu_map <= 1.5:
            raise ValueError(f"mu_map: {self.mu_map!r} outside [0, 1.5]")
        for name in ("ego_speed_mps", "target_speed_mps"):
            value = getattr(self, name)
            if not 0.0 < value <= 200.0 / 3.6:
                raise ValueError(f"{name}: {value!r} outside (0, 200 km/h]")

    @classmethod
    def from_scenario(cls, scenario: Scenario, v2x_key: bytes | None = None) -> PlantConfig:
        """From the runner's :class:`hil_runner.scenario.Scenario` (km/h, ms)."""
        return cls(
            ego_speed_mps=scenario.ego_kph / 3.6,
            target_speed_mps=scenario.target_kph / 3.6,
            field=scenario.field,
            mu=scenario.mu,
            mu_map=scenario.effective_mu_map,
            latency_s=scenario.latency_ms / 1000.0,
            loss=scenario.loss,
            seed=scenario.seed,
            gnss_mode=scenario.gnss_mode,
            max_duration_s=scenario.max_duration_s,
            v2x_key=v2x_key,
            variant=scenario.variant,
            offset_s=scenario.offset_s,
            gnss_outage_s=scenario.gnss_outage_s,
            radar_dropout=scenario.radar_dropout,
        )


class PlantNode:
    """The plant's bus shell around the pure physics and sensor models."""

    def __init__(self, bus: can.BusABC | None, codec: Codec, config: PlantConfig) -> None:
        self.bus = bus
        self.codec = codec
        self.config = config
        vp = config.vehicle
        world_kwargs: dict[str, Any] = {}
        if config.building_corner_x_m is not None:
            world_kwargs["building_corner_x_m"] = config.building_corner_x_m
        if config.building_corner_y_m is not None:
            world_kwargs["building_corner_y_m"] = config.building_corner_y_m
        self.scenario = ScenarioParams(
            ego_speed_mps=config.ego_speed_mps,
            target_speed_mps=config.target_speed_mps,
            field=Field(config.field),
            ego_length_m=vp.length_m,
            ego_width_m=vp.width_m,
            target_length_m=vp.length_m,
            target_width_m=vp.width_m,
            **world_kwargs,
        )
        self.world = self.scenario.intersection
        self.ego_start, target_nominal = initial_poses(self.scenario)
        self.target_start, self._target_heading = _target_variant(
            target_nominal, config, self.scenario
        )
        if self.ego_start.heading_rad != 0.0 or self.ego_start.y_m != 0.0:
            raise ValueError("the ego road must run along +x through the origin")
        # positions as floats; Pose objects are built only when a sensor or check needs them
        self._target_x = self.target_start.x_m
        self._target_y = self.target_start.y_m
        self._pose_k = -1
        self._ego_pose = self.ego_start
        self._target_pose = self.target_start
        th = self.scenario.crossing_angle_rad
        self._edge_offset_m = 0.5 * self.scenario.target_width_m / math.sin(th)
        self._near_m = math.hypot(self.ego_start.length_m, self.ego_start.width_m)
        self.vehicle = vehicle.initial_state(config.ego_speed_mps, vp)
        self.driver_params = drv.DriverParams(set_speed_mps=config.ego_speed_mps)
        self.driver = drv.initial_state(
            self.driver_params, throttle=vehicle.equilibrium_throttle(config.ego_speed_mps, vp)
        )
        th = self.target_start.heading_rad
        self.target_speed_mps = config.target_speed_mps
        self.target_velocity = (
            config.target_speed_mps * math.cos(th),
            config.target_speed_mps * math.sin(th),
        )
        # "stops": the target brakes uniformly from the start to stand 3 m before the ego lane
        self._target_decel_mps2 = 0.0
        if config.variant == "stops":
            gap = _distance_to_stop_m(self.target_start, self.scenario)
            self._target_decel_mps2 = config.target_speed_mps**2 / (2.0 * gap)
        streams = np.random.SeedSequence(config.seed).spawn(8)
        self.rng = {
            name: np.random.default_rng(s)
            for name, s in zip(
                ("radar", "wheel", "imu", "gnss_ego", "gnss_target", "link", "tyre", "spare"),
                streams,
                strict=True,
            )
        }
        self.radars = sensors.DEFAULT_RADARS
        self.wheel_params = sensors.WheelSpeedParams()
        self.imu_params = sensors.ImuParams()
        self.gnss_params = sensors.GnssParams(mode=sensors.GnssMode(config.gnss_mode))
        self.gnss_ego = sensors.gnss_initial_state(self.gnss_params, self.rng["gnss_ego"])
        self.gnss_target = sensors.gnss_initial_state(self.gnss_params, self.rng["gnss_target"])
        self._gnss_last_s: float | None = None
        self.link_params = sensors.Link5GParams(
            latency_s=config.latency_s, jitter_s=config.jitter_s, loss_probability=config.loss
        )
        self.link: sensors.Link5GState[sensors.V2VMessage] = sensors.Link5GState()
        self.map_params = sensors.FrictionMapParams(mu_map=config.mu_map)
        self.tyre_params = sensors.CyberTyreParams()
        # the V2X gateway authenticates what it forwards (no key: it cannot, and says nothing)
        self.secoc = SecOcSender(config.v2x_key) if config.v2x_key else None
        self.outputs: vehicle.VehicleOutputs | None = None

        # schedule: message name -> period in steps, from the DBC
        self.schedule: list[tuple[str, int]] = []
        for msg in codec.messages:
            if codec.dbc_of(msg.name).name != "vehicle.dbc" or not msg.cycle_time:
                continue
            if msg.senders and msg.senders[0] == "AEB_ECU":
                continue
            if msg.name in EVENT_FRAMES:
                continue  # sent when the 5G link delivers, or right after what they cover
            self.schedule.append((msg.name, round(msg.cycle_time / 1000.0 / PLANT_STEP_S)))
        self._schedule_gcd = math.gcd(*(period for _, period in self.schedule))
        ecu_cycle = codec.cycle_time_s("AEB_BrakeRequest")
        assert ecu_cycle is not None
        if round(ecu_cycle / PLANT_STEP_S) != config.ecu_period_steps:
            raise ValueError("ecu_period_steps does not match AEB_BrakeRequest's cycle time")
        self.command_timeout_s = config.command_timeout_cycles * ecu_cycle

        # what the ECU last told us
        self.cmd_pedal = 0.0
        self.cmd_decel = 0.0
        self.cmd_active = False
        self.cmd_throttle_cut = False
        self.cmd_rx_s = -math.inf
        self.command_timeouts = 0
        self._cmd_was_fresh = False
        self.first_trigger: int | None = None
        self.first_stage: int | None = None
        self.last_trigger = 0
        self.rejected_commands = 0
        self.ecu_fault_flags_seen = 0
        self.ecu_states_seen: set[int] = set()

        self.k = 0
        self.end_reason: str | None = None
        self._radar_cache: dict[str, tuple[sensors.RadarObject, ...]] = {}
        self._wheels_k = -1
        self._wheels = (0.0, 0.0, 0.0, 0.0)
        self._pedal_applied = 0.0
        self._throttle = 0.0
        self._truth: dict[str, list[float]] = {key: [] for key in TRUTH_KEYS}
        self._record()

    # --- poses -----------------------------------------------------------------------------
    def _poses(self) -> tuple[Pose, Pose]:
        if self._pose_k != self.k:
            self._ego_pose = replace(
                self.ego_start, x_m=self.ego_start.x_m + self.vehicle.distance_m
            )
            self._target_pose = replace(self.target_start, x_m=self._target_x, y_m=self._target_y)
            self._pose_k = self.k
        return self._ego_pose, self._target_pose

    @property
    def ego_pose(self) -> Pose:
        return self._poses()[0]

    @property
    def target_pose(self) -> Pose:
        return self._poses()[1]

    def _front_distances(self) -> tuple[float, float]:
        """Ego front to the conflict point and to the near edge of the target's swept path;
        world.ego_front_distances for the ego on its road (heading 0, y 0)."""
        front_x = self.ego_start.x_m + self.vehicle.distance_m + 0.5 * self.ego_start.length_m
        return -front_x, -front_x - self._edge_offset_m

    # --- time ------------------------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return self.k * PLANT_STEP_S

    @property
    def ecu_tick_due(self) -> bool:
        """The ECU has work at this step (HIL_Tick(0) is only the lockstep handshake)."""
        return self.k > 0 and self.k % self.config.ecu_period_steps == 0

    @property
    def finished(self) -> bool:
        return self.end_reason is not None

    # --- receive ---------------------------------------------------------------------------
    def on_frame(self, msg: can.Message) -> None:
        frame = self.codec.decode(msg)
        if frame is None:
            return
        if frame.name == "AEB_BrakeRequest":
            if not frame.fresh:
                self.rejected_commands += 1
                return
            sig = frame.signals
            self.cmd_pedal = float(sig["BrakePedalCmd"])
            self.cmd_decel = float(sig["DecelRequest"])
            self.cmd_active = bool(sig["BrakeRequestActive"])
            self.cmd_throttle_cut = self.cmd_throttle_cut or bool(sig["ThrottleCut"])
            self.cmd_rx_s = self.now_s
            if self.cmd_active and self.first_stage is None:
                self.first_stage = int(sig["AebStage"])
            self.ecu_states_seen.add(int(sig["AebState"]))
        elif frame.name == "AEB_Status" and frame.fresh:
            self.last_trigger = int(frame.signals["AebTrigger"])
            self.ecu_fault_flags_seen |= int(frame.signals["FaultFlags"])
            if self.cmd_active and self.first_trigger is None and self.last_trigger:
                self.first_trigger = self.last_trigger

    def poll(self) -> None:
        """Handle every frame already waiting on the bus (non-blocking)."""
        if self.bus is None:
            return
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.on_frame(msg)

    # --- one step --------------------------------------------------------------------------
    def start(self) -> None:
        """Publish the frames due at step 0."""
        self._publish()

    def step(self) -> None:
        cfg = self.config
        dt = PLANT_STEP_S
        fresh = self.now_s - self.cmd_rx_s <= self.command_timeout_s
        if self._cmd_was_fresh and not fresh:
            self.command_timeouts += 1
        self._cmd_was_fresh = fresh
        ecu_pedal = self.cmd_pedal if fresh else 0.0
        self.driver, d_out = drv.step(
            self.driver,
            drv.DriverInputs(speed_mps=self.vehicle.speed_mps, throttle_cut=self.cmd_throttle_cut),
            self.driver_params,
            dt,
        )
        pedal = max(d_out.brake_pedal, ecu_pedal)
        self.vehicle, out = vehicle.step(
            self.vehicle,
            vehicle.VehicleInputs(throttle=d_out.throttle, brake_pedal=pedal, road_mu=cfg.mu),
            cfg.vehicle,
            dt,
        )
        self.outputs = out
        self._pedal_applied = pedal
        self._throttle = d_out.throttle
        if self._target_decel_mps2:
            v_new = max(0.0, self.target_speed_mps - self._target_decel_mps2 * dt)
            scale = 0.5 * (self.target_speed_mps + v_new) / max(self.target_speed_mps, 1e-9)
            self.target_speed_mps = v_new
            th = self.target_start.heading_rad
            vx, vy = self.target_velocity
            self.target_velocity = (v_new * math.cos(th), v_new * math.sin(th))
            self._target_x += vx * scale * dt
            self._target_y += vy * scale * dt
        else:
            self._target_x += self.target_velocity[0] * dt
            self._target_y += self.target_velocity[1] * dt
        self.k += 1
        self._record()
        self._check_end()
        self._publish()

    def _check_end(self) -> None:
        """End on collision; on the ego at rest where nothing can hit it; once either vehicle
        has cleared the other's path while the AEB is not braking (a braking ego is followed
        to standstill, so that where it stopped is known; checked every 10 ms); or on the time
        limit."""
        ego_x = self.ego_start.x_m + self.vehicle.distance_m
        # cheap pre-check: centres further apart than the diagonal cannot touch
        near = math.hypot(ego_x - self._target_x, self._target_y) <= self._near_m
        stopped = self.vehicle.speed_mps <= STOP_SPEED_MPS
        aeb_engaged = self.cmd_active or (self._cmd_was_fresh and self.cmd_pedal > 0.0)
        if near and collided(*self._poses()):
            self.end_reason = "collision"
        elif self.config.variant != "collision":
            # nuisance cases: no course to clear; watch until everything has played out
            if self.now_s >= self.scenario.lead_time_s + NUISANCE_EXTRA_S:
                self.end_reason = "scenario-end"
        elif stopped and (self._front_distances()[1] > 0.0 or target_cleared(*self._poses())):
            self.end_reason = "ego-stopped"
        elif self.k % 10 == 0 and not aeb_engaged and target_cleared(*self._poses()):
            self.end_reason = "target-cleared"
        elif self.k % 10 == 0 and not aeb_engaged and ego_cleared(*self._poses()):
            self.end_reason = "ego-cleared"
        elif self.now_s >= self.config.max_duration_s:
            self.end_reason = "timeout"

    # --- ground truth ----------------------------------------------------------------------
    def _record(self) -> None:
        t = self._truth
        to_conflict, to_path = self._front_distances()
        out = self.outputs
        t["t_s"].append(self.now_s)
        t["ego_x_m"].append(self.ego_start.x_m + self.vehicle.distance_m)
        t["ego_y_m"].append(0.0)
        t["ego_heading_rad"].append(0.0)
        t["ego_speed_mps"].append(self.vehicle.speed_mps)
        t["ego_accel_mps2"].append(self.vehicle.accel_mps2)
        t["target_x_m"].append(self._target_x)
        t["target_y_m"].append(self._target_y)
        t["target_heading_rad"].append(self.target_start.heading_rad)
        t["target_speed_mps"].append(self.target_speed_mps)
        t["ego_front_to_conflict_m"].append(to_conflict)
        t["ego_front_to_path_m"].append(to_path)
        t["brake_request_active"].append(float(self.cmd_active))
        t["decel_request_mps2"].append(self.cmd_decel)
        t["brake_pedal_cmd"].append(self.cmd_pedal)
        t["brake_pedal_applied"].append(self._pedal_applied)
        t["throttle"].append(self._throttle)
        t["throttle_cut"].append(float(self.cmd_throttle_cut))
        t["master_pressure_bar"].append(out.master_pressure_bar if out else 0.0)
        t["front_slip"].append(out.slip[0] if out else 0.0)

    def truth(self) -> dict[str, Any]:
        """Ground truth of the run so far: arrays at 1 kHz plus scalar metadata."""
        data: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in self._truth.items()}
        data.update(self.meta())
        return data

    def meta(self) -> dict[str, Any]:
        return {
            "ego_length_m": self.ego_start.length_m,
            "ego_width_m": self.ego_start.width_m,
            "target_length_m": self.target_start.length_m,
            "target_width_m": self.target_start.width_m,
            "end_reason": self.end_reason or "aborted",
            "first_trigger": self.first_trigger,
            "first_stage": self.first_stage,
            "brake_command_timeouts": self.command_timeouts,
            "brake_command_rejected": self.rejected_commands,
            "ecu_fault_flags": [f.name.lower() for f in FaultFlag if self.ecu_fault_flags_seen & f],
            "ecu_states": [AebState(s).name.lower() for s in sorted(self.ecu_states_seen)],
        }

    def save_truth(self, path: Path) -> None:
        arrays: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in self._truth.items()}
        arrays["meta"] = np.asarray(json.dumps(self.meta()))
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]

    # --- transmit --------------------------------------------------------------------------
    def _send(self, name: str, signals: dict[str, Any]) -> can.Message:
        msg = self.codec.encode(name, signals, timestamp=self.now_s, saturate=True)
        if self.bus is not None:
            self.bus.send(msg)
        return msg

    def _authenticate(self, target: AuthTarget, *frames: can.Message) -> None:
        if self.secoc is not None:
            payloads = b"".join(bytes(f.data) for f in frames)
            self._send(AUTH_FRAME[target], self.secoc.authenticate(target, payloads))

    def _publish(self) -> None:
        k = self.k
        now = self.now_s
        if k % self._schedule_gcd == 0:
            for name, period in self.schedule:
                if k % period == 0:
                    if self._silenced(name, now):
                        continue
                    msg = self._send(name, self._signals(name))
                    if name == "V2X_FrictionMap":
                        self._authenticate(AuthTarget.FRICTION_MAP, msg)
        flight = self.link.in_flight
        if not flight or flight[0][0] > now:
            return
        self.link, delivered = sensors.link_deliver(self.link, now)
        for message in delivered:
            age_ms = min(1023.0, max(0.0, sensors.message_age_s(message, now) * 1000.0))
            pos = self._send(
                "V2X_RemotePos",
                {"VehicleId": message.vehicle_id, "PosX": message.x_m, "PosY": message.y_m},
            )
            motion = self._send(
                "V2X_RemoteMotion",
                {
                    "VehicleId": message.vehicle_id,
                    "Speed": message.speed_mps,
                    "Heading": message.heading_rad % (2 * math.pi),
                    "MsgAge": round(age_ms),
                },
            )
            self._authenticate(AuthTarget.REMOTE_VEHICLE, pos, motion)

    def _silenced(self, name: str, now_s: float) -> bool:
        """Injected faults: a radar that sends nothing, a GNSS outage."""
        cfg = self.config
        if cfg.radar_dropout is not None and name.startswith(
            RADAR_PREFIX[RADAR_BY_NAME[cfg.radar_dropout]]
        ):
            return True
        outage = cfg.gnss_outage_s is not None and now_s >= cfg.gnss_outage_s
        return outage and name.startswith("GNSS_")

    def _signals(self, name: str) -> dict[str, Any]:
        builder = _BUILDERS.get(name)
        if builder is not None:
            return builder(self)
        if name.startswith("Radar"):
            return self._radar_signals(name)
        if name.startswith("CyberTyre_"):
            return self._tyre_signals(name)
        raise KeyError(f"plant has no model for frame {name}")

    # frame builders -------------------------------------------------------------------------
    def _wheel_speeds_true(self) -> tuple[float, float, float, float]:
        r = self.config.vehicle.wheel_radius_m
        w = self.vehicle.wheel_omega_radps
        return (w[0] * r, w[1] * r, w[2] * r, w[3] * r)

    def _braking(self) -> bool:
        return self.outputs is not None and self.outputs.master_pressure_bar > 0.5

    def _measured_wheels(self) -> tuple[float, float, float, float]:
        """This step's wheel-speed measurement, shared by the ESC frames of the step."""
        if self._wheels_k != self.k:
            self._wheels = sensors.wheel_speeds_measure(
                self._wheel_speeds_true(), self.wheel_params, self.rng["wheel"]
            )
            self._wheels_k = self.k
        return self._wheels

    def _vehicle_speed(self) -> dict[str, Any]:
        meas = self._measured_wheels()
        speed = sensors.esc_vehicle_speed_mps(meas, self._braking())
        return {"SpeedValid": 1, "StandStill": int(speed < STOP_SPEED_MPS), "VehicleSpeed": speed}

    def _wheel_speeds(self) -> dict[str, Any]:
        meas = self._measured_wheels()
        return {f"WheelSpeed{w}": v for w, v in zip(WHEELS, meas, strict=True)}

    def _imu(self) -> dict[str, Any]:
        m = sensors.imu_measure(self.vehicle.accel_mps2, 0.0, 0.0, self.imu_params, self.rng["imu"])
        return {
            "LongAccel": m.long_accel_mps2,
            "LatAccel": m.lat_accel_mps2,
            "YawRate": m.yaw_rate_radps,
        }

    def _pressure(self) -> dict[str, Any]:
        out = self.outputs
        if out is None:
            return {
                "AbsActive": 0,
                "BrakeLight": 0,
                "MasterCylPressure": 0.0,
                "FrontAxlePressure": 0.0,
                "RearAxlePressure": 0.0,
            }
        return {
            "AbsActive": int(any(out.abs_mode)),
            "BrakeLight": int(out.master_pressure_bar > 0.5),
            "MasterCylPressure": out.master_pressure_bar,
            "FrontAxlePressure": out.front_pressure_bar,
            "RearAxlePressure": out.rear_pressure_bar,
        }

    def _pedals(self) -> dict[str, Any]:
        return {
            "AccelPedal": self._throttle,
            "BrakePedal": 0.0,
            "BrakeSwitch": 0,
        }

    def _gnss(self) -> None:
        """Sample both vehicles' GNSS (10 Hz); the target's fix goes out over 5G as V2V."""
        now = self.now_s
        dt = 0.0 if self._gnss_last_s is None else now - self._gnss_last_s
        self._gnss_last_s = now
        ego_vel = (self.vehicle.speed_mps, 0.0)
        self.gnss_ego, self._ego_fix = sensors.gnss_step(
            self.gnss_ego, self.ego_pose, ego_vel, now, self.gnss_params, dt, self.rng["gnss_ego"]
        )
        self.gnss_target, fix = sensors.gnss_step(
            self.gnss_target,
            self.target_pose,
            self.target_velocity,
            now,
            self.gnss_params,
            dt,
            self.rng["gnss_target"],
        )
        if self.config.gnss_outage_s is not None and now >= self.config.gnss_outage_s:
            return  # an outage of the area (urban canyon): no fix, no V2V position either
        self.link = sensors.link_send(
            self.link,
            now,
            sensors.v2v_message(TARGET_VEHICLE_ID, fix),
            self.link_params,
            self.rng["link"],
        )

    def _gnss_position(self) -> dict[str, Any]:
        self._gnss()
        fix = self._ego_fix
        return {"FixType": int(fix.fix_type), "PosX": fix.x_m, "PosY": fix.y_m}

    def _gnss_motion(self) -> dict[str, Any]:
        fix = self._ego_fix
        return {
            "Heading": fix.heading_rad % (2 * math.pi),
            "Speed": fix.speed_mps,
            "Accuracy": fix.h_accuracy_m,
        }

    def _friction_map(self) -> dict[str, Any]:
        entries = sensors.friction_map_entries(self.map_params, self.now_s)
        if not entries:
            return {"EntryValid": 0, "SegmentId": 0, "MuPotential": 0, "Confidence": 0, "Age": 0}
        e = entries[0]
        return {
            "EntryValid": 1,
            "SegmentId": e.segment_id,
            "MuPotential": e.mu_potential,
            "Confidence": e.confidence,
            "Age": e.age_s,
        }

    def _radar_signals(self, name: str) -> dict[str, Any]:
        prefix, slot_text = name.split("_Obj")
        slot = int(slot_text)
        if slot == 0:  # one detection per sensor and cycle, shared by its slots
            sensor = next(s for s, p in RADAR_PREFIX.items() if p == prefix)
            objects = sensors.radar_detect(
                self.radars[int(sensor)],
                self.ego_pose,
                [self.target_pose],
                (self.vehicle.speed_mps, 0.0),
                [self.target_velocity],
                self.world,
                self.rng["radar"],
            )
            self._radar_cache[prefix] = objects
        objects = self._radar_cache.get(prefix, ())
        if slot < len(objects):
            o = objects[slot]
            return {
                "ObjValid": 1,
                "ObjId": o.object_id,
                "DistLong": o.dx_m,
                "DistLat": o.dy_m,
                "VrelLong": o.vx_rel_mps,
                "VrelLat": o.vy_rel_mps,
            }
        return {"ObjValid": 0, "ObjId": 0, "DistLong": 0, "DistLat": 0, "VrelLong": 0, "VrelLat": 0}

    def _tyre_signals(self, name: str) -> dict[str, Any]:
        wheel = WHEELS.index(name.split("_")[1])
        if wheel == 0:
            out = self.outputs
            fz = out.fz_n if out else self._static_loads()
            fx = out.fx_n if out else (0.0, 0.0, 0.0, 0.0)
            ax = self.vehicle.accel_mps2
            self._tyre_cache = sensors.cyber_tyre_measure(
                fz, fx, self.tyre_params, self.rng["tyre"], (ax, ax, ax, ax)
            )
        m = self._tyre_cache[wheel]
        return {
            "Status": int(m.status),
            "VerticalLoad": m.vertical_load_n,
            "LongForce": m.long_force_n,
            "LongAccel": m.long_accel_mps2,
        }

    def _static_loads(self) -> tuple[float, float, float, float]:
        vp = self.config.vehicle
        front = 0.5 * vp.mass_kg * vp.gravity_mps2 * vp.cg_to_rear_axle_m / vp.wheelbase_m
        rear = 0.5 * vp.mass_kg * vp.gravity_mps2 * vp.cg_to_front_axle_m / vp.wheelbase_m
        return (front, front, rear, rear)


def _target_variant(
    nominal: Pose, config: PlantConfig, scenario: ScenarioParams
) -> tuple[Pose, float]:
    """The target's start pose for the scenario variant (nuisance cases leave the course).

    - collision: the nominal centre-of-side collision course;
    - ahead / behind: the same path, clearing the conflict zone ``offset_s`` (post-encroachment
      time) before the ego enters it / entering it ``offset_s`` after the ego has left it;
    - parallel: oncoming on the ego road's other lane (3.5 m to the left), passing side by side;
    - stops: the nominal start, braking uniformly to stand 3 m before the ego's lane;
    - away: on the crossing road beyond the conflict point, driving away from it.
    """
    th = nominal.heading_rad
    v = config.target_speed_mps
    ux, uy = math.cos(th), math.sin(th)
    variant = config.variant
    if variant in ("collision", "stops"):
        return nominal, th
    if variant in ("ahead", "behind"):
        # post-encroachment time (PET) = offset_s: "ahead", the target's rear leaves the ego's
        # lane offset_s before the ego's front enters the target's path; "behind", its front
        # enters the ego's lane offset_s after the ego's rear has left the target's path
        target_in_lane_s = (0.5 * scenario.ego_width_m + 0.5 * nominal.length_m) / v
        ego_in_path_s = (scenario.ego_length_m + scenario.target_width_m) / scenario.ego_speed_mps
        if variant == "ahead":
            lead_s = config.offset_s + target_in_lane_s
        else:
            lead_s = -(config.offset_s + ego_in_path_s + target_in_lane_s)
        shift = v * lead_s
        return replace(nominal, x_m=nominal.x_m + shift * ux, y_m=nominal.y_m + shift * uy), th
    if variant == "parallel":
        x0 = scenario.ego_speed_mps * DEFAULT_MEET_S + v * DEFAULT_MEET_S
        return replace(nominal, x_m=x0, y_m=LANE_WIDTH_M, heading_rad=math.pi), math.pi
    if variant == "away":
        back = th + math.pi  # from the conflict point outwards, on the target's side
        start = 0.5 * scenario.ego_width_m + nominal.length_m
        return (
            replace(
                nominal,
                x_m=start * math.cos(back),
                y_m=start * math.sin(back),
                heading_rad=back,
            ),
            back,
        )
    raise ValueError(f"variant: unknown {variant!r}")


def _distance_to_stop_m(target: Pose, scenario: ScenarioParams) -> float:
    """Along the target's path, from its centre to where it stands 3 m before the ego lane."""
    th = target.heading_rad
    # the ego lane's near edge (y = -W_lane/2) along the target path, front 3 m short of it
    along = -(target.x_m * math.cos(th) + target.y_m * math.sin(th))
    edge = 0.5 * LANE_WIDTH_M / math.sin(th)
    return max(1.0, along - edge - 3.0 - 0.5 * target.length_m)


LANE_WIDTH_M = 3.5
NUISANCE_EXTRA_S = 3.0  # nuisance runs last the lead time plus this
DEFAULT_MEET_S = 5.0  # parallel: the two meet side by side after about this long

TRUTH_KEYS = (
    "t_s",
    "ego_x_m",
    "ego_y_m",
    "ego_heading_rad",
    "ego_speed_mps",
    "ego_accel_mps2",
    "target_x_m",
    "target_y_m",
    "target_heading_rad",
    "target_speed_mps",
    "ego_front_to_conflict_m",
    "ego_front_to_path_m",
    "brake_request_active",
    "decel_request_mps2",
    "brake_pedal_cmd",
    "brake_pedal_applied",
    "throttle",
    "throttle_cut",
    "master_pressure_bar",
    "front_slip",
)

_BUILDERS = {
    "ESC_VehicleSpeed": PlantNode._vehicle_speed,
    "ESC_WheelSpeeds": PlantNode._wheel_speeds,
    "ACU_IMU": PlantNode._imu,
    "ESC_BrakePressure": PlantNode._pressure,
    "VCU_Pedals": PlantNode._pedals,
    "GNSS_Position": PlantNode._gnss_position,
    "GNSS_Motion": PlantNode._gnss_motion,
    "V2X_FrictionMap": PlantNode._friction_map,
}


# --- lockstep and realtime loops ---------------------------------------------------------------
class LockstepError(RuntimeError):
    pass


def _wait_done(
    plant: PlantNode, bus: can.BusABC, step: int, nodes: set[int], timeout_s: float
) -> None:
    """Handle frames until every lockstep node has answered HIL_TickDone(step)."""
    done_id = plant.codec.frame_id("HIL_TickDone")
    waiting = set(nodes)
    import time

    deadline = time.monotonic() + timeout_s
    while waiting:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LockstepError(
                f"no HIL_TickDone({step}) from node(s) {sorted(waiting)} within {timeout_s:g} s"
            )
        msg = bus.recv(timeout=min(remaining, 0.5))
        if msg is None:
            continue
        if msg.arbitration_id == done_id and not msg.is_extended_id:
            frame = plant.codec.decode(msg)
            if frame is not None and int(frame.signals["Step"]) == step:
                waiting.discard(int(frame.signals["NodeId"]))
        else:
            plant.on_frame(msg)


def handshake(plant: PlantNode, bus: can.BusABC, nodes: set[int], timeout_s: float) -> None:
    """HIL_Tick(0), repeated until every lockstep node answers: they are up and listening."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        bus.send(plant.codec.encode("HIL_Tick", {"Step": 0, "RunId": 0}))
        try:
            _wait_done(plant, bus, 0, nodes, 0.2)
            return
        except LockstepError:
            if time.monotonic() > deadline:
                raise LockstepError(
                    f"lockstep node(s) {sorted(nodes)} did not answer HIL_Tick within "
                    f"{timeout_s:g} s: is the ECU running and on this bus?"
                ) from None


def run_lockstep(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    nodes: set[int] | None = None,
    tick_timeout_s: float = 5.0,
    start_timeout_s: float = 60.0,
    stop: threading.Event | None = None,
) -> None:
    nodes = {HIL_NODE_ECU} if nodes is None else nodes
    handshake(plant, bus, nodes, start_timeout_s)
    # drain the duplicate answers of the handshake
    plant.poll()
    plant.start()
    while True:
        if plant.ecu_tick_due:
            bus.send(plant.codec.encode("HIL_Tick", {"Step": plant.k, "RunId": 0}))
            _wait_done(plant, bus, plant.k, nodes, tick_timeout_s)
        if plant.finished or (stop is not None and stop.is_set()):
            break
        plant.step()


@dataclass
class RealtimeStats:
    periods_s: list[float]
    misses_over_2ms: int = 0


def run_realtime(
    plant: PlantNode,
    bus: can.BusABC,
    *,
    wait_for_ecu_s: float = 60.0,
    stop: threading.Event | None = None,
) -> RealtimeStats:
    """Step at 1 kHz on the monotonic clock; frames are handled as they arrive."""
    clock = MonotonicClock()
    brake_id = plant.codec.frame_id("AEB_BrakeRequest")
    # the ECU is alive once it sends its periodic brake request
    deadline = clock.now_s() + wait_for_ecu_s
    while True:
        msg = bus.recv(timeout=0.5)
        if msg is not None and msg.arbitration_id == brake_id:
            break
        if clock.now_s() > deadline:
            raise LockstepError(f"no AEB_BrakeRequest from any ECU within {wait_for_ecu_s:g} s")
    plant.codec.reset_rx()
    stats = RealtimeStats(periods_s=[])
    origin = clock.now_s()
    plant.start()
    last = origin
    while not plant.finished and not (stop is not None and stop.is_set()):
        target = origin + (plant.k + 1) * PLANT_STEP_S
        while (msg := bus.recv(timeout=0)) is not None:
            plant.on_frame(msg)
        clock.sleep_until(target)
        now = clock.now_s()
        stats.periods_s.append(now - last)
        if now - target > 0.002:
            stats.misses_over_2ms += 1
        last = now
        plant.step()
    return stats


# --- command line ------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from aeb_hil.hil_runner.transport import add_bus_arguments

    parser = argparse.ArgumentParser(prog="aeb-plant", description="aeb-hil plant simulator")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--scenario", default="{}", help="scenario as JSON (hil_runner.Scenario)")
    parser.add_argument("--truth", type=Path, default=None, help="write ground truth (.npz)")
    parser.add_argument("--tick-timeout", type=float, default=5.0, help="s per HIL_Tick answer")
    parser.add_argument(
        "--start-timeout", type=float, default=30.0, help="s to wait for the ECU to answer"
    )
    parser.add_argument("--debug", action="store_true")
    add_bus_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from aeb_hil.hil_runner.cli import USER_ERRORS, report_error
    from aeb_hil.hil_runner.scenario import Scenario
    from aeb_hil.hil_runner.transport import bus_config_from_args, open_bus

    args = build_parser().parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        try:
            scenario = Scenario.from_dict(json.loads(args.scenario))
        except json.JSONDecodeError as exc:
            raise ValueError(f"--scenario: not JSON: {exc}") from None
        plant = PlantNode(None, Codec(), PlantConfig.from_scenario(scenario, load_key()))
        with open_bus(bus_config_from_args(args)) as bus:
            plant.bus = bus
            if args.mode == "lockstep":
                run_lockstep(
                    plant,
                    bus,
                    tick_timeout_s=args.tick_timeout,
                    start_timeout_s=args.start_timeout,
                    stop=stop,
                )
            else:
                stats = run_realtime(plant, bus, wait_for_ecu_s=args.start_timeout, stop=stop)
                periods = np.asarray(stats.periods_s[1:]) * 1000.0
                if periods.size:
                    print(
                        f"plant step period ms: p50 {np.percentile(periods, 50):.3f} "
                        f"p99 {np.percentile(periods, 99):.3f} max {periods.max():.3f}, "
                        f"{stats.misses_over_2ms} deadline misses > 2 ms"
                    )
        if args.truth is not None:
            plant.save_truth(args.truth)
        print(f"plant: {plant.end_reason} after {plant.now_s:.3f} s simulated")
        return 0
    except LockstepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    sys.exit(main())
