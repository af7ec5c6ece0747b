"""The plant node: the world's bus shell. It schedules, sends and receives; the parts compute.

Per plant step ``k`` (1 ms), driven by :func:`aeb_hil.bus.engine.run_stepped` (inprocess and
lockstep) or by the realtime loop of :mod:`aeb_hil.plant.cli`:

- :meth:`PlantNode.publish` sends the periodic frames the schedule says are due at ``k``
  (signals from :mod:`aeb_hil.plant.frames`) and the V2X frames the 5G link delivers at ``k``
  (:mod:`aeb_hil.plant.v2x`), each authenticated;
- :meth:`PlantNode.receive` stores the ECU's frames in the node's receiver (E2E, freshness)
  and tells the monitors (:mod:`aeb_hil.plant.dut_monitor`) what they need: DUT faults, and
  frames that show the bench is not running as specified (another sender of its frames);
- :meth:`PlantNode.advance` applies the latest fresh brake command (a command older than
  ``command_timeout_cycles`` periods, or one failing its E2E check, is not used: the brake
  falls back to the driver and the DUT fault is recorded): ``ActuationMode`` Pedal applies
  ``BrakePedalCmd``, Decel has the ESC (:mod:`aeb_hil.plant.esc`) track ``DecelRequest``;
  then it integrates the driver, the ego, its wheels and brakes (:mod:`aeb_hil.plant.vehicle`)
  and the target (:mod:`aeb_hil.plant.target`) by one step, records the ground truth and checks
  whether the run has ended (:mod:`aeb_hil.plant.truth`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from aeb_hil.bus.clock import NS_PER_MS, STEP_NS, STEP_S
from aeb_hil.bus.receiver import Receiver
from aeb_hil.bus.schedule import Schedule
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import (
    ActuationMode,
    AebStage,
    AebState,
    AuthTarget,
    EndReason,
    FaultFlag,
    RunStatus,
)
from aeb_hil.dbc.secoc import AUTH_FRAME, AUTHENTICATED, FreshnessStore
from aeb_hil.plant import driver as drv
from aeb_hil.plant import esc, sensors, target, vehicle
from aeb_hil.plant.config import PlantConfig, Variant
from aeb_hil.plant.dut_monitor import BenchMonitor, DutMonitor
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
END_REASONS = {
    "ego-stopped": EndReason.EGO_STOPPED,
    "collision": EndReason.COLLISION,
    "target-cleared": EndReason.TARGET_CLEARED,
    "ego-cleared": EndReason.EGO_CLEARED,
    "timeout": EndReason.TIMEOUT,
    "aborted": EndReason.ABORTED,
    "scenario-end": EndReason.SCENARIO_END,
    "dut-silent": EndReason.NODE_LOST,
    "dut-hung": EndReason.NODE_LOST,
}
START_WINDOW_TICKS = 4  # the first AEB_BrakeRequest is due at the first tick; 3 periods grace
RATE_WINDOW_NS = 100 * NS_PER_MS  # window of the second-sender check
RATE_FACTOR = 1.5  # more brake requests than this times the nominal rate: a second sender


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

    def __init__(
        self,
        bus: can.BusABC | None,
        codec: Codec,
        config: PlantConfig,
        freshness: FreshnessStore | None = None,
    ) -> None:
        """``freshness``: the gateway's SecOC freshness across restarts (a configured key)."""
        self.bus = bus
        self.codec = codec
        self.config = config
        self.schedule = plant_schedule(codec)
        self.receiver = Receiver(codec, timeout_periods=config.command_timeout_cycles)
        tick_ns = self.schedule.tick_period_steps * STEP_NS
        self.monitor = DutMonitor(
            command_timeout_ns=self.receiver.timeout_ns(BRAKE_REQUEST),
            start_window_ns=START_WINDOW_TICKS * tick_ns,
        )
        self.bench = BenchMonitor()
        self._dut_ids = frozenset(
            codec.frame_id(m.name) for m in codec.messages if m.senders and m.senders[0] == ECU_NODE
        )
        self._own_ids = frozenset(codec.frame_id(name) for name, _ in self.schedule) | {
            codec.frame_id(name)
            for name in (*EVENT_FRAMES, "HIL_Tick", "HIL_RunStatus", "HIL_RunControl")
        }
        self._rate_limit = round(RATE_FACTOR * RATE_WINDOW_NS / tick_ns)
        self._rate_window = (-1, 0)  # (window index, fresh brake requests in it)
        self.scenario = config.world()
        self.world = self.scenario.intersection
        self.ego_start, nominal = initial_poses(self.scenario)
        if self.ego_start.heading_rad != 0.0 or self.ego_start.y_m != 0.0:
            raise ValueError("the ego road must run along +x through the origin")
        self.target_start = target.start_pose(
            nominal, config.variant, config.offset_s, config.target_speed_mps, self.scenario
        )
        self.target = target.initial_state(
            self.target_start, config.variant, config.target_speed_mps, self.scenario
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
            freshness,
        )
        self.frames = FrameBuilder(config, self.world, self.rng, self.gateway)
        self.outputs: vehicle.VehicleOutputs | None = None

        # what the ECU last told us (values of its last fresh AEB_BrakeRequest)
        self.cmd_pedal = 0.0
        self.cmd_decel = 0.0
        self.cmd_active = False
        self.cmd_throttle_cut = False
        self.cmd_mode = ActuationMode.PEDAL
        self.esc_params = esc.EscParams(
            decel_per_unit_demand_mps2=vehicle.decel_per_unit_pedal_mps2(config.vehicle)
        )
        self.esc_state = esc.IDLE
        self._dut_demand = 0.0
        self.command_timeouts = 0
        self.rejected_commands = 0
        self._cmd_was_fresh = False
        self.first_trigger: int | None = None
        self.first_stage: int | None = None
        self.last_trigger = 0
        self.ecu_fault_flags_seen = 0
        self.ecu_states_seen: set[int] = set()
        self.ecu_stages_seen: set[int] = set()  # AebStage of the requests while active
        self.cmd_state = 0  # AebState / AebStage of the latest valid request (truth)
        self.cmd_stage = 0
        self.status_ttc_s = math.nan  # AEB_Status.Ttc while TtcValid (truth)

        self.k = 0
        self.end_reason: str | None = None
        self.tap: Callable[[can.Message, int], Any] | None = None  # sees every frame sent
        self.realtime: dict[str, Any] | None = None  # realtime timing, set by the realtime loop
        self.lockstep: dict[str, Any] | None = None  # lockstep timing, set by the lockstep loop
        self.trace_frames: int | None = None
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

    def abort(self, reason: str) -> None:
        """End the run now (the DUT went away, the runner stopped it)."""
        if self.end_reason is None:
            self.end_reason = reason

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
        if frame.frame_id in self._own_ids:
            self.bench.add(
                f"foreign-{frame.name}",
                f"another sender of {frame.name} (0x{frame.frame_id:03X}) is on the bus",
            )
            return
        if frame.frame_id in self._dut_ids:
            self.monitor.on_frame(frame.name, frame.e2e, now_ns)
        if frame.name == BRAKE_REQUEST:
            self._count_command(now_ns)  # every frame, valid or not: two senders double the rate
            if not frame.fresh:
                self.rejected_commands += 1
                return
            self.monitor.on_command(now_ns)
            sig = frame.signals
            self.cmd_pedal = float(sig["BrakePedalCmd"])
            self.cmd_decel = float(sig["DecelRequest"])
            self.cmd_active = bool(sig["BrakeRequestActive"])
            self.cmd_mode = ActuationMode(int(sig.get("ActuationMode", 0)))
            self.cmd_throttle_cut = self.cmd_throttle_cut or bool(sig["ThrottleCut"])
            if self.cmd_active and self.first_stage is None:
                self.first_stage = int(sig["AebStage"])
            self.ecu_states_seen.add(int(sig["AebState"]))
            self.cmd_state = int(sig["AebState"])
            self.cmd_stage = int(sig["AebStage"])
            if self.cmd_active:
                self.ecu_stages_seen.add(int(sig["AebStage"]))
        elif frame.name == AEB_STATUS and frame.fresh:
            self.last_trigger = int(frame.signals["AebTrigger"])
            valid = bool(frame.signals.get("TtcValid", 0))
            self.status_ttc_s = float(frame.signals["Ttc"]) if valid else math.nan
            self.ecu_fault_flags_seen |= int(frame.signals["FaultFlags"])
            if self.cmd_active and self.first_trigger is None and self.last_trigger:
                self.first_trigger = self.last_trigger

    def _count_command(self, now_ns: int) -> None:
        """Brake requests per window: a second sender of the DUT's frame doubles the rate."""
        index = now_ns // RATE_WINDOW_NS
        window, count = self._rate_window
        count = count + 1 if window == index else 1
        self._rate_window = (index, count)
        if count > self._rate_limit:
            self.bench.add(
                "second-sender",
                f"more than {self._rate_limit} AEB_BrakeRequest frames within "
                f"{RATE_WINDOW_NS // NS_PER_MS} ms: a second sender of the DUT's frame (or a DUT "
                "that sends it too often)",
            )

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
        self.monitor.check(self.now_ns, fresh)
        ecu_pedal = self._dut_brake_demand(fresh, dt)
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
        self._dut_demand = ecu_pedal if ecu_pedal >= d_out.brake_pedal else 0.0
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
                aeb_engaged=self._cmd_was_fresh and (self.cmd_active or self.cmd_pedal > 0.0),
                tick=self.k % self.schedule.tick_period_steps == 0,
                nuisance=cfg.variant != Variant.COLLISION,
                nuisance_end_s=self.scenario.lead_time_s + NUISANCE_EXTRA_S,
                max_duration_s=cfg.max_duration_s,
                near_m=self._near_m,
            )
        )

    def send_run_status(self) -> None:
        """``HIL_RunStatus``: the run has ended, why, at which step (for the DUT's benefit)."""
        reason = END_REASONS.get(self.end_reason or "", EndReason.NONE)
        self._send(
            "HIL_RunStatus",
            {
                "Status": int(RunStatus.ENDED),
                "EndReason": int(reason),
                "Step": self.k,
                "RunId": self.config.run_id,
            },
        )

    def send_run_control(self, command: int) -> None:
        """``HIL_RunControl`` with this run's ``RunId`` (Reset: the run is over, another follows
        on this bus)."""
        self._send(
            "HIL_RunControl",
            {"Command": int(command), "ScenarioId": 0, "RunId": self.config.run_id},
        )

    def _dut_brake_demand(self, fresh: bool, dt_s: float) -> float:
        """The DUT's brake demand (0..1 of the maximum pressure) for this step."""
        if fresh and self.cmd_mode == ActuationMode.DECEL:
            request = self.cmd_decel if self.cmd_active else None
            self.esc_state, demand = esc.step(
                self.esc_state, request, -self.vehicle.accel_mps2, self.esc_params, dt_s
            )
            return demand
        self.esc_state = esc.IDLE
        if fresh and self.cmd_mode == ActuationMode.PEDAL:
            return self.cmd_pedal
        return 0.0

    # --- transmit --------------------------------------------------------------------------
    def _send(self, name: str, signals: dict[str, Any]) -> can.Message:
        msg = self.codec.encode(name, signals, timestamp=self.now_s, saturate=True)
        if self.bus is not None:
            self.bus.send(msg)
        if self.tap is not None:
            self.tap(msg, self.now_ns)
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
            self._dut_demand,
            float(self.cmd_state),
            float(self.cmd_stage),
            self.status_ttc_s,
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
            # the static world: what the verdict's contact test and the world plot draw
            "target_from": str(self.scenario.target_from),
            "lane_width_m": self.scenario.lane_width_m,
            "crossing_angle_rad": self.scenario.crossing_angle_rad,
            "obstacles": [[list(v) for v in poly] for poly in self.world.obstacles],
            "obstructions": [list(box) for box in self.config.obstructions],
            "end_reason": self.end_reason or "aborted",
            "first_trigger": self.first_trigger,
            "first_stage": self.first_stage,
            "brake_command_timeouts": self.command_timeouts,
            "brake_command_rejected": self.rejected_commands,
            "ecu_fault_flags": [
                str(f.name).lower() for f in FaultFlag if self.ecu_fault_flags_seen & f
            ],
            "ecu_states": [AebState(s).name.lower() for s in sorted(self.ecu_states_seen)],
            "ecu_stages": [_stage_name(s) for s in sorted(self.ecu_stages_seen)],
            "dut_faults": self.monitor.as_list(),
            "invalid_reasons": self.bench.as_list(),
            "realtime": self.realtime,
            "lockstep": self.lockstep,
            "trace_frames": self.trace_frames,
        }

    def save_truth(self, path: Path, *, compress: bool = True) -> None:
        self.recorder.save(path, self.meta(), compress=compress)


def _stage_name(value: int) -> str:
    """``AebStage`` as its DBC label in kebab case (``type-b-escalation``), else the number."""
    try:
        return AebStage(value).name.lower().replace("_", "-")
    except ValueError:
        return str(value)
