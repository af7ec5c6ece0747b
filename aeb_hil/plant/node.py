"""The plant node: the world's bus shell. It schedules, sends and receives; the parts compute.

Per plant step ``k`` (1 ms), driven by :func:`aeb_hil.bus.engine.run_stepped` (inprocess and
lockstep) or by the realtime loop of :mod:`aeb_hil.plant.cli`:

- :meth:`PlantNode.publish` sends the periodic frames the schedule says are due at ``k``
  (signals from :mod:`aeb_hil.plant.frames`) and the V2X frames the 5G link delivers at ``k``
  (:mod:`aeb_hil.plant.v2x`), each authenticated;
- :meth:`PlantNode.receive` stores the ECU's frames in the node's receiver (E2E, freshness);
- :meth:`PlantNode.advance` applies the latest fresh brake command (a command older than
  ``command_timeout_cycles`` periods, or one failing its E2E check, is not used: the brake
  falls back to the driver and the event is counted), integrates the driver, the ego, its
  wheels and brakes (:mod:`aeb_hil.plant.vehicle`) and the target (:mod:`aeb_hil.plant.target`)
  by one step, records the ground truth and checks whether the run has ended
  (:mod:`aeb_hil.plant.truth`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from aeb_hil.bus.clock import STEP_NS, STEP_S
from aeb_hil.bus.receiver import Receiver
from aeb_hil.bus.schedule import Schedule
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import AebState, AuthTarget, FaultFlag
from aeb_hil.dbc.secoc import AUTH_FRAME, AUTHENTICATED
from aeb_hil.plant import driver as drv
from aeb_hil.plant import sensors, target, vehicle
from aeb_hil.plant.config import PlantConfig, Variant
from aeb_hil.plant.frames import FrameBuilder, PlantView, rng_streams
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.truth import NUISANCE_EXTRA_S, EndCheck, TruthRecorder, end_reason
from aeb_hil.plant.v2x import V2xGateway, remote_motion_signals, remote_pos_signals
from aeb_hil.plant.world import initial_poses

ECU_NODE = "AEB_ECU"  # BU_ of vehicle.dbc: the device under test; the plant sends the rest
VEHICLE_DBC_NAME = "vehicle.dbc"
# sent when the 5G link delivers a message, or right after the frames they authenticate
EVENT_FRAMES = frozenset({*AUTHENTICATED[AuthTarget.REMOTE_VEHICLE], *AUTH_FRAME.values()})
BRAKE_REQUEST = "AEB_BrakeRequest"
AEB_STATUS = "AEB_Status"


def plant_schedule(codec: Codec) -> Schedule:
    """The periodic frames the plant sends (every vehicle.dbc message not sent by the ECU and
    not an event frame), and the ECU's period as the tick."""

    def sent_by_plant(name: str) -> bool:
        msg = codec.message(name)
        return (
            codec.dbc_of(name).name == VEHICLE_DBC_NAME
            and not (msg.senders and msg.senders[0] == ECU_NODE)
            and name not in EVENT_FRAMES
        )

    return Schedule.from_codec(codec, sent_by_plant)


class PlantNode:
    """The plant's bus shell around the pure physics and sensor models."""

    def __init__(self, bus: can.BusABC | None, codec: Codec, config: PlantConfig) -> None:
        self.bus = bus
        self.codec = codec
        self.config = config
        self.schedule = plant_schedule(codec)
        self.receiver = Receiver(codec, timeout_periods=config.command_timeout_cycles)
        self.scenario = config.world()
        self.world = self.scenario.intersection
        self.ego_start, nominal = initial_poses(self.scenario)
        if self.ego_start.heading_rad != 0.0 or self.ego_start.y_m != 0.0:
            raise ValueError("the ego road must run along +x through the origin")
        self.target_start = target.start_pose(
            nominal, config.variant, config.offset_s, config.target_speed_mps, self.scenario
        )
        self.target = target.initial_state(
            self.target_start, config.variant, config.target_speed_mps
        )
        th = self.scenario.crossing_angle_rad
        self._edge_offset_m = 0.5 * self.scenario.target_width_m / math.sin(th)
        self._near_m = math.hypot(self.ego_start.length_m, self.ego_start.width_m)
        vp = config.vehicle
        self.vehicle = vehicle.initial_state(config.ego_speed_mps, vp)
        self.driver_params = drv.DriverParams(set_speed_mps=config.ego_speed_mps)
        self.driver = drv.initial_state(
            self.driver_params, throttle=vehicle.equilibrium_throttle(config.ego_speed_mps, vp)
        )
        self.rng = rng_streams(config.seed)
        self.gateway = V2xGateway(
            sensors.Link5GParams(
                latency_s=config.latency_s, jitter_s=config.jitter_s, loss_probability=config.loss
            ),
            self.rng["link"],
            config.v2x_key,
        )
        self.frames = FrameBuilder(config, self.world, self.rng, self.gateway)
        self.outputs: vehicle.VehicleOutputs | None = None

        # what the ECU last told us (values of its last fresh AEB_BrakeRequest)
        self.cmd_pedal = 0.0
        self.cmd_decel = 0.0
        self.cmd_active = False
        self.cmd_throttle_cut = False
        self.command_timeouts = 0
        self.rejected_commands = 0
        self._cmd_was_fresh = False
        self.first_trigger: int | None = None
        self.first_stage: int | None = None
        self.last_trigger = 0
        self.ecu_fault_flags_seen = 0
        self.ecu_states_seen: set[int] = set()

        self.k = 0
        self.end_reason: str | None = None
        self._pose_k = -1
        self._poses_cache = (self.ego_start, self.target_start)
        self._pedal_applied = 0.0
        self._throttle = 0.0
        self.recorder = TruthRecorder()
        self._record()

    # --- time and state --------------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return self.k * STEP_S

    @property
    def now_ns(self) -> int:
        return self.k * STEP_NS

    @property
    def finished(self) -> bool:
        return self.end_reason is not None

    def _poses(self) -> tuple[Pose, Pose]:
        """(ego, target) rectangles at this step (built only when a sensor or check needs them)."""
        if self._pose_k != self.k:
            ego = replace(self.ego_start, x_m=self.ego_start.x_m + self.vehicle.distance_m)
            tgt = replace(self.target_start, x_m=self.target.x_m, y_m=self.target.y_m)
            self._poses_cache = (ego, tgt)
            self._pose_k = self.k
        return self._poses_cache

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

    # --- receive ---------------------------------------------------------------------------
    def receive(self, msg: can.Message, now_ns: int) -> None:
        """Store a frame from the bus (the ECU's outputs) and note what the verdict needs."""
        frame = self.receiver.receive(msg, now_ns)
        if frame is None:
            return
        if frame.name == BRAKE_REQUEST:
            if not frame.fresh:
                self.rejected_commands += 1
                return
            sig = frame.signals
            self.cmd_pedal = float(sig["BrakePedalCmd"])
            self.cmd_decel = float(sig["DecelRequest"])
            self.cmd_active = bool(sig["BrakeRequestActive"])
            self.cmd_throttle_cut = self.cmd_throttle_cut or bool(sig["ThrottleCut"])
            if self.cmd_active and self.first_stage is None:
                self.first_stage = int(sig["AebStage"])
            self.ecu_states_seen.add(int(sig["AebState"]))
        elif frame.name == AEB_STATUS and frame.fresh:
            self.last_trigger = int(frame.signals["AebTrigger"])
            self.ecu_fault_flags_seen |= int(frame.signals["FaultFlags"])
            if self.cmd_active and self.first_trigger is None and self.last_trigger:
                self.first_trigger = self.last_trigger

    def on_frame(self, msg: can.Message) -> None:
        """A frame received now (at this step)."""
        self.receive(msg, self.now_ns)

    def poll(self) -> None:
        """Handle every frame already waiting on the bus (non-blocking)."""
        if self.bus is None:
            return
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.receive(msg, self.now_ns)

    # --- one step --------------------------------------------------------------------------
    def advance(self) -> None:
        """Integrate from step k to k + 1, record it and check for the end of the run."""
        cfg = self.config
        dt = STEP_S
        fresh = self.receiver.is_fresh(BRAKE_REQUEST, self.now_ns)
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
        self.target = target.step(self.target, dt)
        self.k += 1
        self._record()
        self.end_reason = end_reason(
            EndCheck(
                now_s=self.now_s,
                ego_x_m=self.ego_start.x_m + self.vehicle.distance_m,
                ego_y_m=0.0,
                target_x_m=self.target.x_m,
                target_y_m=self.target.y_m,
                poses=self._poses,
                ego_speed_mps=self.vehicle.speed_mps,
                ego_front_to_path_m=self._front_distances()[1],
                aeb_engaged=self.cmd_active or (self._cmd_was_fresh and self.cmd_pedal > 0.0),
                tick=self.k % self.schedule.tick_period_steps == 0,
                nuisance=cfg.variant != Variant.COLLISION,
                nuisance_end_s=self.scenario.lead_time_s + NUISANCE_EXTRA_S,
                max_duration_s=cfg.max_duration_s,
                near_m=self._near_m,
            )
        )

    # --- transmit --------------------------------------------------------------------------
    def _send(self, name: str, signals: dict[str, Any]) -> can.Message:
        msg = self.codec.encode(name, signals, timestamp=self.now_s, saturate=True)
        if self.bus is not None:
            self.bus.send(msg)
        return msg

    def _authenticate(self, auth: AuthTarget, *frames: can.Message) -> None:
        signals = self.frames.gateway.authenticator(auth, b"".join(bytes(f.data) for f in frames))
        if signals is not None:
            self._send(AUTH_FRAME[auth], signals)

    def view(self) -> PlantView:
        ego, tgt = self._poses()
        return PlantView(
            self.k,
            self.now_s,
            self.vehicle,
            self.outputs,
            ego,
            tgt,
            (self.target.vx_mps, self.target.vy_mps),
            self._throttle,
        )

    def publish(self, k: int, due: tuple[str, ...]) -> None:
        """Send the periodic frames ``due`` at step ``k`` and what the 5G link delivers now."""
        assert k == self.k, (k, self.k)
        now = self.now_s
        if due:
            view = self.view()
            for name in due:
                if self.frames.silenced(name, now):
                    continue
                msg = self._send(name, self.frames.signals(name, view))
                if name == "V2X_FrictionMap":
                    self._authenticate(AuthTarget.FRICTION_MAP, msg)
        for message in self.gateway.delivered(now):
            pos = self._send("V2X_RemotePos", remote_pos_signals(message))
            motion = self._send("V2X_RemoteMotion", remote_motion_signals(message, now))
            self._authenticate(AuthTarget.REMOTE_VEHICLE, pos, motion)

    # --- ground truth ----------------------------------------------------------------------
    def _record(self) -> None:
        to_conflict, to_path = self._front_distances()
        out = self.outputs
        self.recorder.record(
            self.now_s,
            self.ego_start.x_m + self.vehicle.distance_m,
            0.0,
            0.0,
            self.vehicle.speed_mps,
            self.vehicle.accel_mps2,
            self.target.x_m,
            self.target.y_m,
            self.target_start.heading_rad,
            self.target.speed_mps,
            to_conflict,
            to_path,
            float(self.cmd_active),
            self.cmd_decel,
            self.cmd_pedal,
            self._pedal_applied,
            self._throttle,
            float(self.cmd_throttle_cut),
            out.master_pressure_bar if out else 0.0,
            out.slip[0] if out else 0.0,
        )

    def truth(self) -> dict[str, Any]:
        """Ground truth of the run so far: arrays at 1 kHz plus scalar metadata."""
        data: dict[str, Any] = self.recorder.arrays()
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
            "ecu_fault_flags": [
                str(f.name).lower() for f in FaultFlag if self.ecu_fault_flags_seen & f
            ],
            "ecu_states": [AebState(s).name.lower() for s in sorted(self.ecu_states_seen)],
        }

    def save_truth(self, path: Path) -> None:
        self.recorder.save(path, self.meta())
