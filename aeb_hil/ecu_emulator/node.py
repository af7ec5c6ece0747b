"""The AEB ECU emulator's bus shell: receiver -> input snapshot -> ``logic.step`` -> encode.

The node sees the world only through ``vehicle.dbc``. :meth:`EcuNode.receive` only decodes and
stores (in the node's :class:`~aeb_hil.bus.receiver.Receiver`: E2E status, SecOC, receive
time); the logic runs only in :meth:`EcuNode.tick`, once per ``AEB_BrakeRequest`` period
(10 ms). An input older than ``timeout_cycles`` of its DBC period, or one whose frames failed
their E2E check, is not used: the function that needs it becomes unavailable and
``AEB_Status.FaultFlags`` says which input is missing.

Which clock drives it is not its business (:mod:`aeb_hil.ecu_emulator.cli`): the inprocess loop
calls ``receive``/``tick`` directly, lockstep serves ``HIL_Tick`` (:mod:`aeb_hil.bus.lockstep`),
realtime ticks on the monotonic clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import can

from aeb_hil.bus.clock import NS_PER_S, ns_to_s
from aeb_hil.bus.receiver import Entry, Receiver
from aeb_hil.bus.schedule import period_steps
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import (
    RADAR_PREFIX,
    SYSTEM_NAMES,
    ActiveSystem,
    ActuationMode,
    AebState,
    FaultFlag,
)
from aeb_hil.dbc.secoc import FreshnessStore, SecOcReceiver
from aeb_hil.ecu_emulator import inputs
from aeb_hil.ecu_emulator.friction import FrictionEstimate, FrictionEstimator
from aeb_hil.ecu_emulator.logic import ecu as logic
from aeb_hil.ecu_emulator.logic import type_b
from aeb_hil.ecu_emulator.logic.tracking import TrackerParams, TrackerState, update_tracks
from aeb_hil.ecu_emulator.trust import TrustParams, TrustState, trusted_mu

CONNECTED = frozenset({ActiveSystem.TYPE_A, ActiveSystem.TYPE_B})


@dataclass(frozen=True, slots=True)
class EcuNodeParams:
    """Bus-side parameters of the ECU node."""

    timeout_cycles: float = 3.0  # an input is stale after this many of its DBC periods
    e2e_fault_hold_s: float = 0.5  # FaultFlags E2E/SECURITY stay set this long after an event
    tracker: TrackerParams = field(default_factory=TrackerParams)  # act on confirmed tracks only
    trust: TrustParams = field(default_factory=TrustParams)  # when the tyre estimate counts
    # Start-up: until the first input frame is stored, for at most this long after the first
    # tick, a missing input is "not yet received", not a fault (the plant has not started).
    # Before, every trace began with AebState=Fault, FaultFlags=31 and every clean run listed
    # speed, imu, radar, gnss, v2x in ecu_fault_flags (issue 15). The functions are
    # unavailable all the same: no input, no braking.
    startup_s: float = 0.3


class _Latest:
    """``"V2X_RemotePos" in node.latest``: read-only view of what the receiver holds."""

    def __init__(self, receiver: Receiver) -> None:
        self._rx = receiver

    def __contains__(self, name: object) -> bool:
        return name in self._rx

    def get(self, name: str) -> Entry | None:
        return self._rx.latest(name)


class EcuNode:
    """The ECU's bus shell. Not thread-safe by itself: the realtime loop serialises access."""

    def __init__(
        self,
        bus: can.BusABC | None,
        codec: Codec,
        params: logic.EcuParams,
        node_params: EcuNodeParams | None = None,
        estimator: FrictionEstimator | None = None,
        v2x_key: bytes | None = None,
        actuation: str = "pedal",
        freshness: FreshnessStore | None = None,
    ) -> None:
        """``freshness``: SecOC freshness across restarts, for a key that is configuration."""
        self.bus = bus
        self.on_sent: Callable[[can.Message], None] | None = None  # after each frame is sent
        self.codec = codec
        self.params = params
        try:
            self.actuation = ActuationMode[actuation.upper()]
        except KeyError:
            raise ValueError(f"actuation: {actuation!r} is not one of pedal, decel") from None
        self.node_params = node_params or EcuNodeParams()
        self.estimator = estimator or FrictionEstimator()
        self.state = logic.initial_state(params)
        # V2X frames wait in the receiver until their authenticator verifies (SecOC-style);
        # without a key nothing verifies, so V2X data is never used
        self.secoc = SecOcReceiver(v2x_key, store=freshness)
        self.receiver = Receiver(
            codec, timeout_periods=self.node_params.timeout_cycles, secoc=self.secoc
        )
        self.latest = _Latest(self.receiver)
        self.outputs: logic.EcuOutputs | None = None
        self.friction: FrictionEstimate | None = None
        self.ticks = 0
        self._last_tick_ns: int | None = None
        self._first_tick_ns: int | None = None
        self._starting = True  # until the first input frame is stored (startup_s at most)
        tick_steps = period_steps(codec, "AEB_BrakeRequest")
        self.tick_period_steps = tick_steps
        self.tick_period_s: float = codec.cycle_time_s("AEB_BrakeRequest") or 0.0
        self.tick_period_ns = round(self.tick_period_s * NS_PER_S)
        self._every = {
            name: max(1, period_steps(codec, name) // tick_steps)
            for name in ("AEB_Status", "AEB_FrictionEstimate")
        }
        self._e2e_hold_ns = round(self.node_params.e2e_fault_hold_s * NS_PER_S)
        self._hold_decel_mps2 = (
            params.radar.hold_pedal_cmd * params.controller.decel_per_unit_pedal_mps2
        )
        if params.system == ActiveSystem.TYPE_B:
            type_b.warm_up()  # its solver's import, before the first tick rather than in it
        self.tracks = TrackerState()
        self._trust = TrustState()
        self._last_tyre_rx_ns: int | None = None

    @property
    def rejected(self) -> Any:
        """Rejected frames by reason (E2E status, SecOC status, unknown)."""
        return self.receiver.rejected

    # --- receive: decode and store only ------------------------------------------------------
    def receive(self, msg: can.Message, now_ns: int) -> None:
        self.receiver.receive(msg, now_ns)

    # --- tick: snapshot -> logic -> outputs ---------------------------------------------------
    def snapshot(self, now_ns: int) -> logic.EcuInputs:
        """The logic's inputs at ``now_ns`` (updates the radar tracks and the trust gate)."""
        rx = self.receiver
        now_s = ns_to_s(now_ns)
        ego = inputs.ego_motion(rx, now_ns)
        flags = ego.flags
        observations, radars_seen = inputs.radar_observations(rx, now_ns)
        # only confirmed tracks reach the logic: a lone frame that passed CRC and counter by
        # chance must not describe a vehicle (ecu_emulator/logic/tracking.py)
        self.tracks, confirmed = update_tracks(
            self.tracks, observations, now_s, self.node_params.tracker
        )
        objects = tuple(
            logic.RadarObject(
                sensor=o.sensor,
                object_id=o.object_id,
                dx_m=o.dx_m,
                dy_m=o.dy_m,
                vx_rel_mps=o.vx_rel_mps,
                vy_rel_mps=o.vy_rel_mps,
            )
            for o in confirmed
        )
        if len(radars_seen) < len(RADAR_PREFIX):
            flags |= FaultFlag.RADAR
        gnss = inputs.ego_gnss(rx, now_ns)
        if gnss is None:
            flags |= FaultFlag.GNSS
        remotes = inputs.remote_vehicles(rx, now_ns)
        map_mu = inputs.friction_map_mu(rx, now_ns)
        if self.params.system in CONNECTED and (not remotes or map_mu is None):
            flags |= FaultFlag.V2X
        if rx.e2e_error_within(now_ns, self._e2e_hold_ns):
            flags |= FaultFlag.E2E
        if rx.security_event_within(now_ns, self._e2e_hold_ns):
            flags |= FaultFlag.SECURITY  # reported; the forged data was never used
        self._trust, tyre = trusted_mu(self._trust, self.friction, now_s, self.node_params.trust)
        return logic.EcuInputs(
            time_s=now_s,
            ego_speed_mps=ego.speed_mps,
            ego_accel_mps2=ego.accel_mps2,
            radar_objects=objects,
            radar_available=bool(radars_seen),
            ego_gnss=gnss,
            remote_vehicles=remotes,
            friction_map_mu=map_mu,
            friction_estimate_mu=tyre.mu,
            friction_upper_bound_mu=tyre.upper_bound_mu,
            fault_flags=int(flags),
        )

    def _update_friction(self, now_ns: int) -> None:
        measurement, self._last_tyre_rx_ns = inputs.friction_measurement(
            self.receiver, now_ns, self._last_tyre_rx_ns
        )
        if measurement is not None:
            self.friction = self.estimator.update(measurement)

    def tick(self, now_ns: int) -> list[can.Message]:
        """Run the logic once at ``now_ns`` and send (and return) the frames due."""
        now_s = ns_to_s(now_ns)
        last = self._last_tick_ns
        dt_s = self.tick_period_s if last is None else now_s - ns_to_s(last)
        self._last_tick_ns = now_ns
        self._update_friction(now_ns)
        self.state, out = logic.step(self.state, self.snapshot(now_ns), self.params, dt_s)
        if self._first_tick_ns is None:
            self._first_tick_ns = now_ns
        if self._starting:
            started = any(name.startswith(INPUT_PREFIXES) for name in self.receiver.names())
            elapsed = now_ns - self._first_tick_ns >= round(self.node_params.startup_s * NS_PER_S)
            self._starting = not (started or elapsed)
        if self._starting:
            out = _starting_up(out)
        self.outputs = out
        # the brake request goes out first, before the other frames are even encoded
        frames = [self._send(self._brake_request(out, now_s))]
        if self.ticks % self._every["AEB_Status"] == 0:
            frames.append(self._send(self._status(out, now_s)))
        if self.ticks % self._every["AEB_FrictionEstimate"] == 0:
            frames.append(self._send(self._friction_frame(now_s)))
        self.ticks += 1
        return frames

    def _send(self, frame: can.Message) -> can.Message:
        if self.bus is not None:
            self.bus.send(frame)
            if self.on_sent is not None:
                self.on_sent(frame)
        return frame

    # --- encode (values clip to the DBC ranges in the codec) ----------------------------------
    def _brake_request(self, out: logic.EcuOutputs, now_s: float) -> can.Message:
        # Pedal: the plant applies our PI controller's pedal; Decel: the ESC tracks the request,
        # and holds the car at standstill (state HOLD) with the hold pedal's deceleration
        decel_mode = self.actuation == ActuationMode.DECEL
        decel = out.decel_request_mps2
        if decel_mode and out.state == AebState.HOLD:
            decel = max(decel, self._hold_decel_mps2)
        return self.codec.encode(
            "AEB_BrakeRequest",
            {
                "BrakeRequestActive": int(decel > 0.0),
                "ThrottleCut": int(out.throttle_cut),
                "WarningRequest": int(out.warning),
                "DecelRequest": decel,
                "BrakePedalCmd": 0.0 if decel_mode else out.brake_pedal_cmd,
                "AebState": int(out.state),
                "AebStage": int(out.stage),
                "ActiveSystem": int(out.active_system),
                "ActuationMode": int(self.actuation),
            },
            timestamp=now_s,
            saturate=True,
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
                "FaultFlags": int(out.fault_flags),
                "Ttc": ttc if valid and ttc is not None else 0.0,
            },
            timestamp=now_s,
            saturate=True,
        )

    def _friction_frame(self, now_s: float) -> can.Message:
        est = self.friction
        known = est is not None and est.known and est.mu is not None
        return self.codec.encode(
            "AEB_FrictionEstimate",
            {
                "EstimateKnown": int(known),
                "MuEstimate": est.mu if known and est and est.mu else 0.0,
                "Confidence": est.confidence if est is not None else 0.0,
            },
            timestamp=now_s,
            saturate=True,
        )


#: the frames whose arrival ends the start-up: the inputs the functions use
INPUT_PREFIXES = ("ESC_VehicleSpeed", "ACU_IMU", "Radar", "GNSS_", "V2X_Remote", "V2X_Friction")

#: the fault bits that mean "an input group is missing or stale" (not E2E or SECURITY events)
MISSING_INPUT_FLAGS = (
    FaultFlag.SPEED | FaultFlag.IMU | FaultFlag.RADAR | FaultFlag.GNSS | FaultFlag.V2X
) | FaultFlag.TYRE


def _starting_up(out: logic.EcuOutputs) -> logic.EcuOutputs:
    """The outputs during start-up: inputs not received yet are not reported as faults."""
    flags = int(out.fault_flags) & ~int(MISSING_INPUT_FLAGS)
    state = AebState.STANDBY if out.state == AebState.FAULT else out.state
    return replace(out, fault_flags=flags, state=state)


def make_params(system: str) -> logic.EcuParams:
    """The ECU's parameters for a ``--system`` name (none, radar, type-a, type-b)."""
    try:
        return replace(logic.EcuParams(), system=SYSTEM_NAMES[system])
    except KeyError:
        raise ValueError(f"system: {system!r} is not one of {', '.join(SYSTEM_NAMES)}") from None
