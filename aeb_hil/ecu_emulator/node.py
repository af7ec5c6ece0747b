"""``aeb-ecu``: the AEB ECU emulator on the bus. Decode -> inputs snapshot -> logic.step -> encode.

The node sees the world only through ``aeb_hil/dbc/vehicle.dbc``. Frames are decoded and stored with
their arrival time and E2E status (``on_frame``); the logic runs only in ``tick`` (every
``AEB_BrakeRequest`` cycle, 10 ms). An input older than ``timeout_cycles`` of its DBC period,
or one whose last frames failed their E2E check, is not used: the function that needs it
becomes unavailable and ``AEB_Status.FaultFlags`` says which input is missing.

Clocks (ARCHITECTURE.md): in ``lockstep`` the node answers the plant's ``HIL_Tick(k)`` with
``HIL_TickDone(k)`` after its outputs for step k are on the bus; in ``realtime`` it runs on the
OS monotonic clock; the runner's ``inprocess`` mode calls ``on_frame``/``tick`` directly.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import can

from aeb_hil.dbc.codec import Codec, E2EStatus
from aeb_hil.dbc.secoc import AUTH_FRAME, AuthStatus, AuthTarget, SecOcReceiver, load_key
from aeb_hil.ecu_emulator.friction import FrictionEstimate, FrictionEstimator, FrictionMeasurement
from aeb_hil.ecu_emulator.logic import ecu as logic
from aeb_hil.ecu_emulator.logic.enums import ActiveSystem, FaultFlag, RadarSensor
from aeb_hil.ecu_emulator.logic.tracking import (
    Observation,
    TrackerParams,
    TrackerState,
    update_tracks,
)
from aeb_hil.hil_runner.clock import PLANT_STEP_S, Clock, MonotonicClock

RADAR_PREFIX = {
    RadarSensor.FRONT: "RadarF",
    RadarSensor.LEFT: "RadarL",
    RadarSensor.RIGHT: "RadarR",
}
WHEELS = ("FL", "FR", "RL", "RR")
HIL_NODE_ECU = 1  # HIL_TickDone.NodeId value "Ecu" (VAL_ table of hil.dbc)
AUTH_FRAMES = {
    AuthTarget.REMOTE_VEHICLE: ("V2X_RemotePos", "V2X_RemoteMotion"),
    AuthTarget.FRICTION_MAP: ("V2X_FrictionMap",),
}
V2X_AUTHENTICATED = frozenset(name for names in AUTH_FRAMES.values() for name in names)
SYSTEM_NAMES = {
    "none": ActiveSystem.NONE,
    "radar": ActiveSystem.RADAR,
    "type-a": ActiveSystem.TYPE_A,
    "type-b": ActiveSystem.TYPE_B,
}


@dataclass(frozen=True, slots=True)
class EcuNodeParams:
    """Bus-side parameters of the ECU node."""

    timeout_cycles: float = 3.0  # an input is stale after this many of its DBC periods
    e2e_fault_hold_s: float = 0.5  # FaultFlags.E2E stays set this long after a rejected frame
    radar_slots: int = 4  # object slots per radar (RadarX_Obj0..3)
    tracker: TrackerParams = field(default_factory=TrackerParams)  # act on confirmed tracks only
    min_friction_confidence: float = 0.8  # FrictionEstimate.confidence to override the map
    friction_hold_s: float = 0.2  # ... held this long, stable within 10 %
    abs_memory_s: float = 2.0  # ... with ABS active within this time (tyres at their peak)


@dataclass(slots=True)
class _Latest:
    signals: Mapping[str, Any]
    rx_time_s: float


class EcuNode:
    """The ECU's bus shell. Not thread-safe by itself: ``run_realtime`` serialises access."""

    def __init__(
        self,
        bus: can.BusABC | None,
        codec: Codec,
        params: logic.EcuParams,
        node_params: EcuNodeParams | None = None,
        estimator: FrictionEstimator | None = None,
        v2x_key: bytes | None = None,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.params = params
        self.node_params = node_params or EcuNodeParams()
        self.estimator = estimator or FrictionEstimator()
        self.state = logic.initial_state(params)
        self.latest: dict[str, _Latest] = {}
        # V2X frames wait here until their authenticator frame verifies (SecOC-style)
        self.secoc = SecOcReceiver(v2x_key)
        self._v2x_pending: dict[str, tuple[bytes, _Latest]] = {}
        self.rejected: Counter[str] = Counter()
        self.last_e2e_error_s = -math.inf
        self.outputs: logic.EcuOutputs | None = None
        self.friction: FrictionEstimate | None = None
        self.ticks = 0
        self.last_tick_s: float | None = None
        period = codec.cycle_time_s("AEB_BrakeRequest")
        assert period is not None
        self.tick_period_s: float = period  # the ECU's output period, from the DBC
        self._timeouts = {
            m.name: self.node_params.timeout_cycles * (m.cycle_time or 100) / 1000.0
            for m in codec.messages
        }
        self._period_ticks = {
            name: max(1, round((codec.cycle_time_s(name) or 0.01) / self.tick_period_s))
            for name in ("AEB_BrakeRequest", "AEB_Status", "AEB_FrictionEstimate")
        }
        self._radar_names = tuple(
            (sensor, f"{prefix}_Obj{slot}")
            for sensor, prefix in RADAR_PREFIX.items()
            for slot in range(self.node_params.radar_slots)
        )
        self._last_tyre_rx = -math.inf
        self.tracks = TrackerState()
        self._friction_since: float | None = None
        self._friction_ref: float | None = None
        self._abs_active_s = -math.inf

    # --- receive: decode and store only ------------------------------------------------------
    def on_frame(self, msg: can.Message, now_s: float) -> None:
        frame = self.codec.decode(msg)
        if frame is None:
            self.rejected["unknown-or-error"] += 1
            return
        if not frame.fresh:
            self.rejected[frame.e2e.value] += 1
            if frame.e2e is not E2EStatus.NOT_PROTECTED:
                self.last_e2e_error_s = now_s
            return
        if frame.counter_gap:
            self.rejected["counter-gap"] += frame.counter_gap
        if frame.name in V2X_AUTHENTICATED:
            self._v2x_pending[frame.name] = (bytes(msg.data), _Latest(frame.signals, now_s))
            return
        if frame.name in AUTH_FRAME.values():
            self._on_auth(frame.signals)
            return
        self.latest[frame.name] = _Latest(frame.signals, now_s)

    def _on_auth(self, signals: Mapping[str, Any]) -> None:
        """Promote the pending V2X frames an authenticator covers, if it verifies (the data ID
        in the frame, not the frame's name, says what it covers: it is inside the MAC)."""
        try:
            target = AuthTarget(int(signals["AuthTarget"]))
        except ValueError:
            self.rejected["secoc-bad-target"] += 1
            return
        names = AUTH_FRAMES[target]
        pending = [self._v2x_pending.get(name) for name in names]
        payloads = None
        if all(p is not None for p in pending):
            payloads = b"".join(p[0] for p in pending if p is not None)
        status = self.secoc.verify(target, payloads, int(signals["Freshness"]), int(signals["Mac"]))
        if status is not AuthStatus.OK:
            self.rejected[f"secoc-{status.value}"] += 1
            return
        for name, entry in zip(names, pending, strict=True):
            assert entry is not None
            self.latest[name] = entry[1]
            del self._v2x_pending[name]

    def _fresh(self, name: str, now_s: float) -> Mapping[str, Any] | None:
        entry = self.latest.get(name)
        # 1 us of slack: times are float seconds, and "3 periods old" must not flip on rounding
        if entry is None or now_s - entry.rx_time_s > self._timeouts[name] + 1e-6:
            return None
        return entry.signals

    # --- tick: snapshot -> logic -> outputs ---------------------------------------------------
    def snapshot(self, now_s: float) -> logic.EcuInputs:
        flags = 0
        speed = self._fresh("ESC_VehicleSpeed", now_s)
        ego_speed = float(speed["VehicleSpeed"]) if speed and speed["SpeedValid"] else None
        if ego_speed is None:
            flags |= FaultFlag.SPEED
        imu = self._fresh("ACU_IMU", now_s)
        ego_accel = float(imu["LongAccel"]) if imu else None
        if imu is None:
            flags |= FaultFlag.IMU

        observations: list[Observation] = []
        sensors_seen: set[RadarSensor] = set()
        for sensor, name in self._radar_names:
            obj = self._fresh(name, now_s)
            if obj is None:
                continue
            sensors_seen.add(sensor)
            if obj["ObjValid"]:
                observations.append(
                    Observation(
                        sensor,
                        int(obj["ObjId"]),
                        self.latest[name].rx_time_s,
                        float(obj["DistLong"]),
                        float(obj["DistLat"]),
                        float(obj["VrelLong"]),
                        float(obj["VrelLat"]),
                    )
                )
        # only confirmed tracks reach the logic: a lone frame that passed CRC and counter by
        # chance must not describe a vehicle (aeb_hil/ecu_emulator/logic/tracking.py)
        self.tracks, confirmed = update_tracks(
            self.tracks, observations, now_s, self.node_params.tracker
        )
        objects = [
            logic.RadarObject(
                sensor=o.sensor,
                object_id=o.object_id,
                dx_m=o.dx_m,
                dy_m=o.dy_m,
                vx_rel_mps=o.vx_rel_mps,
                vy_rel_mps=o.vy_rel_mps,
            )
            for o in confirmed
        ]
        if len(sensors_seen) < len(RADAR_PREFIX):
            flags |= FaultFlag.RADAR

        pos = self._fresh("GNSS_Position", now_s)
        motion = self._fresh("GNSS_Motion", now_s)
        gnss = None
        if pos and motion and pos["FixType"] != 0:
            gnss = logic.EgoGnss(
                x_m=float(pos["PosX"]),
                y_m=float(pos["PosY"]),
                heading_rad=float(motion["Heading"]),
                speed_mps=float(motion["Speed"]),
                accuracy_m=float(motion["Accuracy"]),
            )
        else:
            flags |= FaultFlag.GNSS

        remotes: list[logic.RemoteVehicle] = []
        rpos = self.latest.get("V2X_RemotePos")
        rmot = self.latest.get("V2X_RemoteMotion")
        v2x_fresh = (
            self._fresh("V2X_RemotePos", now_s) is not None
            and self._fresh("V2X_RemoteMotion", now_s) is not None
        )
        if rpos and rmot and v2x_fresh and rpos.signals["VehicleId"] == rmot.signals["VehicleId"]:
            age_s = float(rmot.signals["MsgAge"]) / 1000.0 + (now_s - rmot.rx_time_s)
            remotes.append(
                logic.RemoteVehicle(
                    vehicle_id=int(rpos.signals["VehicleId"]),
                    x_m=float(rpos.signals["PosX"]),
                    y_m=float(rpos.signals["PosY"]),
                    speed_mps=float(rmot.signals["Speed"]),
                    heading_rad=float(rmot.signals["Heading"]),
                    age_s=age_s,
                )
            )
        fmap = self._fresh("V2X_FrictionMap", now_s)
        map_mu = float(fmap["MuPotential"]) if fmap and fmap["EntryValid"] else None
        if self.params.system in (ActiveSystem.TYPE_A, ActiveSystem.TYPE_B) and (
            not remotes or map_mu is None
        ):
            flags |= FaultFlag.V2X
        if now_s - self.last_e2e_error_s <= self.node_params.e2e_fault_hold_s:
            flags |= FaultFlag.E2E
        # the Cyber Tyre estimate replaces the map only once it is identified with confidence
        # (the tyres must slip into the curve's non-linear part; before that the fit is guesswork)
        est_mu = self._trusted_friction(now_s)
        return logic.EcuInputs(
            time_s=now_s,
            ego_speed_mps=ego_speed,
            ego_accel_mps2=ego_accel,
            radar_objects=tuple(objects),
            radar_available=bool(sensors_seen),
            ego_gnss=gnss,
            remote_vehicles=tuple(remotes),
            friction_map_mu=map_mu,
            friction_estimate_mu=est_mu,
            fault_flags=int(flags),
        )

    def _trusted_friction(self, now_s: float) -> float | None:
        """The estimate, once confident and stable (within 10 %) for ``friction_hold_s``.

        At low slip several reference shapes fit the data equally (0.41 at the peak of a wet
        curve, or 0.85 in the linear part of a dry one) and the estimator can be confident and
        wrong; the potential friction is identified only once the tyres reach the curve's peak,
        which the ESC reports as ABS intervention. So the estimate replaces the map only while
        ABS has been active within ``abs_memory_s`` and after it held still for a while.
        """
        est = self.friction
        p = self.node_params
        pressure = self._fresh("ESC_BrakePressure", now_s)
        if pressure is not None and pressure["AbsActive"]:
            self._abs_active_s = now_s
        # identification needs the tyres at the peak of their curve: the ESC says so (ABS)
        at_peak = now_s - self._abs_active_s <= p.abs_memory_s
        if (
            est is None
            or not est.known
            or est.mu is None
            or est.confidence < p.min_friction_confidence
            or not at_peak
        ):
            self._friction_since = None
            return None
        ref = self._friction_ref
        if self._friction_since is None or ref is None or abs(est.mu - ref) > 0.1 * ref:
            self._friction_since, self._friction_ref = now_s, est.mu
            return None
        return est.mu if now_s - self._friction_since >= p.friction_hold_s else None

    def _update_friction(self, now_s: float) -> None:
        wheels = self._fresh("ESC_WheelSpeeds", now_s)
        imu = self._fresh("ACU_IMU", now_s)
        pressure = self._fresh("ESC_BrakePressure", now_s)
        if wheels is None or imu is None or pressure is None:
            return
        tyres = [self._fresh(f"CyberTyre_{w}", now_s) for w in WHEELS]
        tyre_ok = all(t is not None and t["Status"] == 0 for t in tyres)
        fx = fz = None
        newest_tyre = (
            max(self.latest[f"CyberTyre_{w}"].rx_time_s for w in WHEELS) if tyre_ok else -math.inf
        )
        if tyre_ok and newest_tyre > self._last_tyre_rx:
            fx = tuple(float(t["LongForce"]) for t in tyres if t is not None)
            fz = tuple(float(t["VerticalLoad"]) for t in tyres if t is not None)
            self._last_tyre_rx = newest_tyre
        self.friction = self.estimator.update(
            FrictionMeasurement(
                time_s=now_s,
                wheel_speed_mps=tuple(float(wheels[f"WheelSpeed{w}"]) for w in WHEELS),  # type: ignore[arg-type]
                ax_mps2=float(imu["LongAccel"]),
                pressure_front_bar=float(pressure["FrontAxlePressure"]),
                pressure_rear_bar=float(pressure["RearAxlePressure"]),
                tyre_fx_n=fx,  # type: ignore[arg-type]
                tyre_fz_n=fz,  # type: ignore[arg-type]
            )
        )

    def tick(self, now_s: float) -> list[can.Message]:
        """Run the logic once at ``now_s`` and send (and return) the frames due."""
        dt_s = self.tick_period_s if self.last_tick_s is None else now_s - self.last_tick_s
        self.last_tick_s = now_s
        self._update_friction(now_s)
        inputs = self.snapshot(now_s)
        self.state, out = logic.step(self.state, inputs, self.params, dt_s)
        self.outputs = out
        frames = [self._brake_request(out, now_s)]
        if self.ticks % self._period_ticks["AEB_Status"] == 0:
            frames.append(self._status(out, now_s))
        if self.ticks % self._period_ticks["AEB_FrictionEstimate"] == 0:
            frames.append(self._friction_frame(now_s))
        self.ticks += 1
        if self.bus is not None:
            for frame in frames:
                self.bus.send(frame)
        return frames

    def _brake_request(self, out: logic.EcuOutputs, now_s: float) -> can.Message:
        return self.codec.encode(
            "AEB_BrakeRequest",
            {
                "BrakeRequestActive": int(out.decel_request_mps2 > 0.0),
                "ThrottleCut": int(out.throttle_cut),
                "WarningRequest": int(out.warning),
                "DecelRequest": min(max(out.decel_request_mps2, 0.0), 15.0),
                "BrakePedalCmd": min(max(out.brake_pedal_cmd, 0.0), 1.0),
                "AebState": int(out.state),
                "AebStage": int(out.stage),
                "ActiveSystem": int(out.active_system),
            },
            timestamp=now_s,
        )

    def _status(self, out: logic.EcuOutputs, now_s: float) -> can.Message:
        ttc = out.ttc_s
        valid = ttc is not None and math.isfinite(ttc)
        return self.codec.encode(
            "AEB_Status",
            {
                "ConfiguredSystem": int(self.params.system),
                "TtcValid": int(valid),
                "AebTrigger": int(out.trigger),
                "FaultFlags": int(out.fault_flags) & 0xFF,  # dbc-ok: 8-bit field mask
                "Ttc": min(max(ttc, 0.0), 5.1) if valid and ttc is not None else 0.0,
            },
            timestamp=now_s,
        )

    def _friction_frame(self, now_s: float) -> can.Message:
        est = self.friction
        known = est is not None and est.known and est.mu is not None
        return self.codec.encode(
            "AEB_FrictionEstimate",
            {
                "EstimateKnown": int(known),
                "MuEstimate": min(max(est.mu, 0.0), 1.5) if known and est and est.mu else 0.0,
                "Confidence": min(max(est.confidence, 0.0), 1.0) if est is not None else 0.0,
            },
            timestamp=now_s,
        )


# --- the two bus loops ------------------------------------------------------------------------
def run_lockstep(node: EcuNode, bus: can.BusABC, stop: threading.Event, run_id: int = 0) -> int:
    """Serve HIL_Tick until ``stop`` is set; frames are timestamped with the tick that uses them.

    Frames received between two ticks are stamped with the later tick's time, exactly as the
    runner's inprocess mode stamps them, so both modes compute the same numbers.
    """
    codec = node.codec
    tick_id = codec.frame_id("HIL_Tick")
    control_id = codec.frame_id("HIL_RunControl")
    pending: list[can.Message] = []
    last_step = -1
    while not stop.is_set():
        msg = bus.recv(timeout=0.2)
        if msg is None:
            continue
        if msg.arbitration_id == tick_id and not msg.is_extended_id:
            tick = codec.decode(msg)
            if tick is None or not tick.fresh:
                continue
            step = int(tick.signals["Step"])
            if step > last_step:
                now_s = step * PLANT_STEP_S
                for frame in pending:
                    node.on_frame(frame, now_s)
                pending.clear()
                node.tick(now_s)
                last_step = step
            bus.send(
                codec.encode(
                    "HIL_TickDone",
                    {"Step": step, "NodeId": HIL_NODE_ECU, "RunId": tick.signals["RunId"]},
                )
            )
        elif msg.arbitration_id == control_id and not msg.is_extended_id:
            ctl = codec.decode(msg)
            if ctl is not None and ctl.signals.get("Command") in (2, 4):  # Stop, Shutdown
                return 0
        else:
            pending.append(msg)
    return 0


def run_realtime(node: EcuNode, bus: can.BusABC, stop: threading.Event, clock: Clock) -> int:
    """Receive on a Notifier thread (store only) and tick on the monotonic clock."""
    lock = threading.Lock()

    def on_message(msg: can.Message) -> None:
        with lock:
            node.on_frame(msg, clock.now_s())

    listener = _CallbackListener(on_message)
    notifier = can.Notifier(bus, [listener], timeout=0.05)
    mono = clock if isinstance(clock, MonotonicClock) else MonotonicClock()
    try:
        next_t = mono.now_s()
        while not stop.is_set():
            mono.sleep_until(next_t)
            with lock:
                node.tick(clock.now_s())
            if notifier.exception is not None:
                raise notifier.exception
            next_t += node.tick_period_s
            late = mono.now_s() - next_t
            if late > node.tick_period_s:  # fell behind: skip, do not burst
                next_t += math.ceil(late / node.tick_period_s) * node.tick_period_s
    finally:
        notifier.stop()
    return 0


class _CallbackListener(can.Listener):
    def __init__(self, callback: Any) -> None:
        self._callback = callback

    def on_message_received(self, msg: can.Message) -> None:
        self._callback(msg)


# --- command line ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from aeb_hil.hil_runner.transport import add_bus_arguments

    parser = argparse.ArgumentParser(
        prog="aeb-ecu", description="aeb-hil AEB ECU emulator (sees only vehicle.dbc)"
    )
    parser.add_argument("--system", choices=sorted(SYSTEM_NAMES), default="radar")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="realtime")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument(
        "--v2x-key-file",
        default=None,
        help="hex key that authenticates V2X frames (default: $AEB_HIL_V2X_KEY; none: no V2X)",
    )
    add_bus_arguments(parser)
    return parser


def make_params(system: str) -> logic.EcuParams:
    return replace(logic.EcuParams(), system=SYSTEM_NAMES[system])


def main(argv: Sequence[str] | None = None) -> int:
    from aeb_hil.hil_runner.cli import USER_ERRORS, report_error
    from aeb_hil.hil_runner.transport import bus_config_from_args, open_bus

    args = build_parser().parse_args(argv)
    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        codec = Codec()
        node = EcuNode(None, codec, make_params(args.system), v2x_key=load_key(args.v2x_key_file))
        with open_bus(bus_config_from_args(args)) as bus:
            node.bus = bus
            if args.mode == "lockstep":
                return run_lockstep(node, bus, stop)
            return run_realtime(node, bus, stop, MonotonicClock())
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    sys.exit(main())
