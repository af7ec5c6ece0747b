"""AEB ECU composition: the pure function the ECU node calls every 10 ms.

``step(state, inputs, params, dt_s)``: snapshot → activation criteria → TTC (radar objects; V2X
remote vehicles) → radar AEB state machine | Type A trigger | Type B profile → AEB merge (max
deceleration) → PI acceleration controller → outputs.

Configured system (``EcuParams.system``):

* ``NONE``   → always OFF, no request;
* ``RADAR``  → commercial radar logic only;
* ``TYPE_A`` → commercial + connected Type A, merged;
* ``TYPE_B`` → commercial + connected Type B, merged.

Availability (documented choices):

* radar function: needs ego speed (valid, no ``SPEED`` flag) and radar (``radar_available``,
  no ``RADAR`` flag);
* connected functions: need ego speed, ego GNSS (present, finite, accuracy within
  ``gnss_accuracy_limit_m``, no ``GNSS`` flag) and V2X (no ``V2X`` flag). A *standalone* fix
  (``FixType`` 1) reports its absolute accuracy, metres, but the connected functions use only
  the ego's position relative to the remote vehicles', which come from standalone receivers
  of the same area (CAM positions are standalone GNSS): the satellite and atmosphere errors
  that make up most of those metres are common to both and cancel (issue 17; the plant's
  ``standalone`` GNSS model). So a standalone fix is accepted up to
  ``standalone_accuracy_limit_m`` (15 m: worse than that is a degraded fix, few satellites or
  heavy multipath, where the errors are no longer common). Assumption, documented in
  docs/dut-contract.md: the remote positions on the bus carry no accuracy, so an RTK ego
  next to a standalone remote is not told apart; remote vehicles
  older than ``v2x_max_age_s`` are ignored one by one (no fault: the vehicle may have left);
* an unavailable function releases its request at once (no braking on stale data);
* state FAULT when every function of the configured system is unavailable; when only some are
  unavailable, the others keep working (degraded) and ``fault_flags`` reports the missing
  input groups. Recovery is automatic when good inputs return;
* the ``E2E`` bit is passed through to the outputs but disables nothing by itself: the node is
  expected to set the bit of the input group whose frames failed the E2E check as well;
* the Cyber Tyre estimate is ignored when the ``TYRE`` flag is set; IMU stale (``IMU`` flag or
  no value) makes the controller fall back to feed-forward.

V2X geometry: the ego speed in the V2V tracks is the CAN vehicle speed (fresher than the 10 Hz
GNSS speed); the ego GNSS centre is dead-reckoned between the 10 Hz fixes with the CAN speed
and corrected by each new fix (``ego_position.py``, a complementary filter), then moved to the
front bumper (+ ``ego_length_m``/2 along the heading); each remote vehicle is extrapolated by
its ``age_s``. The activation criteria use the remote vehicle's velocity rotated into the ego frame.

Outputs are always within the DBC ranges: deceleration 0..15 m/s², pedal 0..1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from aeb_hil.dbc.enums import (
    ActiveSystem,
    AebStage,
    AebState,
    AebTrigger,
    FaultFlag,
    FixType,
    RadarSensor,
)
from aeb_hil.ecu_emulator.logic.activation import (
    ActivationParams,
    activation_criteria_met,
    target_lateral_speed_ok,
    target_path_orthogonal,
)
from aeb_hil.ecu_emulator.logic.controller import ControllerParams, PiState, pi_step
from aeb_hil.ecu_emulator.logic.ego_position import (
    EgoPositionParams,
    EgoPositionState,
    GnssFix,
    step_ego_position,
)
from aeb_hil.ecu_emulator.logic.merge import FunctionRequest, merge_requests
from aeb_hil.ecu_emulator.logic.radar_aeb import (
    RadarAebParams,
    StagedOutputs,
    StagedState,
    step_radar_aeb,
    step_staged,
)
from aeb_hil.ecu_emulator.logic.ttc import (
    Track,
    TtcParams,
    TtcResult,
    ego_front_track,
    extrapolate_global,
    radar_ttc,
    ttc_between,
    velocity_in_frame,
)
from aeb_hil.ecu_emulator.logic.type_a import TypeAParams, type_a_inputs
from aeb_hil.ecu_emulator.logic.type_b import (
    TypeBConflict,
    TypeBInputs,
    TypeBOutputs,
    TypeBParams,
    TypeBState,
    step_type_b,
)

DECEL_REQUEST_MAX_MPS2 = 15.0  # DBC range of the deceleration request
PEDAL_MIN = 0.0
PEDAL_MAX = 1.0


@dataclass(frozen=True, slots=True)
class RadarObject:  # ego frame, origin at ego front-bumper centre, x fwd, y left
    sensor: RadarSensor
    object_id: int
    dx_m: float
    dy_m: float
    vx_rel_mps: float
    vy_rel_mps: float


@dataclass(frozen=True, slots=True)
class RemoteVehicle:  # global frame, vehicle centre
    vehicle_id: int
    x_m: float
    y_m: float
    speed_mps: float
    heading_rad: float
    age_s: float


@dataclass(frozen=True, slots=True)
class EgoGnss:  # global frame, vehicle centre
    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    accuracy_m: float
    age_s: float = 0.0  # time since the fix was received; it is moved forward by it
    fix_type: int = FixType.RTK_FIXED  # GNSS_Position.FixType


@dataclass(frozen=True, slots=True)
class EcuInputs:
    time_s: float
    ego_speed_mps: float | None  # None = stale/corrupted
    ego_accel_mps2: float | None  # IMU ax, positive forward
    radar_objects: tuple[RadarObject, ...]
    radar_available: bool
    ego_gnss: EgoGnss | None
    remote_vehicles: tuple[RemoteVehicle, ...]
    friction_map_mu: float | None
    friction_estimate_mu: float | None  # Cyber Tyre estimator; None = unknown yet
    fault_flags: int = 0  # FaultFlag bits the node detected (stale/E2E)
    friction_upper_bound_mu: float | None = None  # the tyres have shown at most this μ


@dataclass(frozen=True, slots=True)
class EcuOutputs:
    decel_request_mps2: float  # >= 0
    brake_pedal_cmd: float  # 0..1
    state: AebState
    stage: AebStage
    active_system: ActiveSystem
    trigger: AebTrigger
    warning: bool
    throttle_cut: bool
    ttc_s: float | None
    fault_flags: int
    # Diagnostics (for traces and reports)
    radar_ttc_s: float | None = None
    v2x_ttc_s: float | None = None
    braking_distance_m: float | None = None  # Type A, when a V2X conflict exists
    stop_distance_m: float | None = None  # Type B d (after margin), while evaluated/braking
    mu_used: float | None = None  # friction used by the connected function


@dataclass(frozen=True, slots=True)
class EcuParams:
    system: ActiveSystem = ActiveSystem.RADAR  # configured system
    ego_length_m: float = 4.4  # ego front = GNSS centre + length/2 along heading
    activation: ActivationParams = field(default_factory=ActivationParams)
    ttc: TtcParams = field(default_factory=TtcParams)
    radar: RadarAebParams = field(default_factory=RadarAebParams)
    type_a: TypeAParams = field(default_factory=TypeAParams)
    type_b: TypeBParams = field(default_factory=TypeBParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    ego_position: EgoPositionParams = field(default_factory=EgoPositionParams)
    gnss_accuracy_limit_m: float = 2.0  # assumption: RTK fix < 0.5 m (paper); 2 m = degraded
    standalone_accuracy_limit_m: float = 15.0  # a standalone fix: see the module docstring
    v2x_max_age_s: float = 0.5  # assumption: older remote-vehicle states are ignored
    path_half_width_m: float = 2.5  # an object this close to the ego's line is on its path

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ego_length_m) and self.ego_length_m > 0.0):
            raise ValueError("ego_length_m must be finite and > 0")
        for name in ("gnss_accuracy_limit_m", "standalone_accuracy_limit_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        if not (math.isfinite(self.v2x_max_age_s) and self.v2x_max_age_s >= 0.0):
            raise ValueError("v2x_max_age_s must be finite and >= 0")


@dataclass(frozen=True, slots=True)
class EcuState:
    radar: StagedState = field(default_factory=StagedState)
    type_a: StagedState = field(default_factory=StagedState)
    type_b: TypeBState = field(default_factory=TypeBState)
    controller: PiState = field(default_factory=PiState)
    ego_position: EgoPositionState = field(default_factory=EgoPositionState)


def initial_state(params: EcuParams) -> EcuState:
    """State at power-up (all functions in STANDBY, controller reset)."""
    del params  # the initial state does not depend on the configuration
    return EcuState()


def _finite(value: float | None) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return value


def _off_outputs(flags: int) -> EcuOutputs:
    return EcuOutputs(
        decel_request_mps2=0.0,
        brake_pedal_cmd=0.0,
        state=AebState.OFF,
        stage=AebStage.NONE,
        active_system=ActiveSystem.NONE,
        trigger=AebTrigger.NONE,
        warning=False,
        throttle_cut=False,
        ttc_s=None,
        fault_flags=flags,
    )


def _min_opt(values: list[float]) -> float | None:
    return min(values) if values else None


def radar_min_ttc(
    objects: tuple[RadarObject, ...], ego_speed_mps: float, params: EcuParams
) -> float | None:
    """Smallest TTC over the radar objects that meet the activation criteria."""
    ttcs: list[float] = []
    for obj in objects:
        vals = (obj.dx_m, obj.dy_m, obj.vx_rel_mps, obj.vy_rel_mps)
        if not all(math.isfinite(v) for v in vals):
            continue
        vx_abs = obj.vx_rel_mps + ego_speed_mps  # absolute target velocity, ego frame
        vy_abs = obj.vy_rel_mps
        if not activation_criteria_met(ego_speed_mps, vx_abs, vy_abs, params.activation):
            continue
        res = radar_ttc(
            obj.dx_m, obj.dy_m, obj.vx_rel_mps, obj.vy_rel_mps, ego_speed_mps, params.ttc
        )
        if res is not None:
            ttcs.append(res.ttc_s)
    return _min_opt(ttcs)


def radar_threat_present(
    objects: tuple[RadarObject, ...], ego_speed_mps: float, params: EcuParams
) -> bool:
    """Some confirmed radar object still moves across the ego's path, towards it or on it (the
    target part of the activation criteria, orthogonal path and lateral speed, for an object
    that has not cleared the path; the ego's own speed is not asked, it falls while braking)."""
    for obj in objects:
        vx_abs = obj.vx_rel_mps + ego_speed_mps
        vy_abs = obj.vy_rel_mps
        if not all(math.isfinite(v) for v in (vx_abs, vy_abs, obj.dy_m)):
            continue
        crossing = target_path_orthogonal(
            vx_abs, vy_abs, params.activation
        ) and target_lateral_speed_ok(vy_abs, params.activation)
        towards_or_on = obj.dy_m * vy_abs < 0.0 or abs(obj.dy_m) <= params.path_half_width_m
        if crossing and towards_or_on:
            return True
    return False


def v2x_conflicts(
    ego_front: Track,
    ego_speed_mps: float,
    ego_heading_rad: float,
    remotes: tuple[RemoteVehicle, ...],
    params: EcuParams,
) -> list[tuple[RemoteVehicle, TtcResult]]:
    """Remote vehicles that meet the activation criteria and eq. 5.11 against the ego."""
    out: list[tuple[RemoteVehicle, TtcResult]] = []
    for rv in remotes:
        vals = (rv.x_m, rv.y_m, rv.speed_mps, rv.heading_rad, rv.age_s)
        if not all(math.isfinite(v) for v in vals) or not 0.0 <= rv.age_s <= params.v2x_max_age_s:
            continue
        vx, vy = velocity_in_frame(rv.speed_mps, rv.heading_rad, ego_heading_rad)
        if not activation_criteria_met(ego_speed_mps, vx, vy, params.activation):
            continue
        target = extrapolate_global(rv.x_m, rv.y_m, rv.speed_mps, rv.heading_rad, rv.age_s)
        res = ttc_between(ego_front, target, params.ttc)
        if res is not None:
            out.append((rv, res))
    return out


def _valid_mu(value: float | None) -> float | None:
    v = _finite(value)
    return v if v is not None and v > 0.0 else None


@dataclass(frozen=True, slots=True)
class _Availability:
    """Which inputs a function may use this cycle, and the fault flags they leave."""

    flags: int
    ego_speed_mps: float
    measured_decel_mps2: float | None
    radar_ok: bool
    gnss: EgoGnss | None
    connected_ok: bool


def _availability(inputs: EcuInputs, params: EcuParams, connected: bool) -> _Availability:
    flags = int(inputs.fault_flags)
    speed = _finite(inputs.ego_speed_mps)
    speed_ok = speed is not None and not flags & FaultFlag.SPEED
    if speed is None:
        flags |= FaultFlag.SPEED
    ego_speed = max(speed, 0.0) if speed is not None else 0.0
    accel = _finite(inputs.ego_accel_mps2)
    if accel is None:
        flags |= FaultFlag.IMU
    measured_decel = -accel if accel is not None and not flags & FaultFlag.IMU else None
    if not inputs.radar_available:
        flags |= FaultFlag.RADAR
    # degraded, not off: with one radar out (the RADAR flag reports it) the others still serve;
    # only with none left is the radar function unavailable
    radar_ok = speed_ok and inputs.radar_available

    gnss = inputs.ego_gnss
    gnss_valid = gnss is not None and all(
        math.isfinite(v)
        for v in (gnss.x_m, gnss.y_m, gnss.heading_rad, gnss.speed_mps, gnss.accuracy_m, gnss.age_s)
    )
    if gnss is not None and gnss_valid and gnss.accuracy_m > _accuracy_limit_m(gnss, params):
        gnss_valid = False
    if connected and not gnss_valid:
        flags |= FaultFlag.GNSS
    gnss_ok = gnss_valid and not flags & FaultFlag.GNSS
    connected_ok = connected and speed_ok and gnss_ok and not flags & FaultFlag.V2X
    return _Availability(flags, ego_speed, measured_decel, radar_ok, gnss, connected_ok)


def _accuracy_limit_m(gnss: EgoGnss, params: EcuParams) -> float:
    """The reported accuracy a connected function accepts (module docstring)."""
    if gnss.fix_type == FixType.STANDALONE:
        return params.standalone_accuracy_limit_m
    return params.gnss_accuracy_limit_m


@dataclass(frozen=True, slots=True)
class _Connected:
    """One cycle of the connected function (Type A or Type B)."""

    type_a: StagedState
    type_b: TypeBState
    ego_position: EgoPositionState
    request: FunctionRequest
    out: StagedOutputs | TypeBOutputs
    v2x_ttc_s: float | None
    braking_distance_m: float | None
    stop_distance_m: float | None
    mu_used: float


def _connected(
    state: EcuState, inputs: EcuInputs, params: EcuParams, av: _Availability, dt_s: float
) -> _Connected:
    ego_speed = av.ego_speed_mps
    conflicts: list[tuple[RemoteVehicle, TtcResult]] = []
    ego_front = Track(0.0, 0.0, 0.0, 0.0)
    heading = 0.0
    v2x_ttc_s: float | None = None
    gnss = av.gnss
    fix = (
        GnssFix(gnss.x_m, gnss.y_m, gnss.heading_rad, gnss.speed_mps, gnss.age_s)
        if av.connected_ok and gnss is not None
        else None
    )
    position_state, centre = step_ego_position(
        state.ego_position, fix, ego_speed, av.measured_decel_mps2, dt_s, params.ego_position
    )
    if fix is not None and centre is not None:
        heading = fix.heading_rad
        ego_speed = centre[2]  # the CAN speed with the offset learnt from the fixes
        ego_front = ego_front_track(centre[0], centre[1], ego_speed, heading, params.ego_length_m)
        conflicts = v2x_conflicts(ego_front, ego_speed, heading, inputs.remote_vehicles, params)
        v2x_ttc_s = _min_opt([res.ttc_s for _, res in conflicts])
    if params.system == ActiveSystem.TYPE_A:
        mu_map = _valid_mu(inputs.friction_map_mu)
        a_inputs, bd = type_a_inputs(
            av.connected_ok,
            ego_speed,
            v2x_ttc_s,
            [res.ego_distance_m for _, res in conflicts],
            mu_map,
            params.radar,
            params.type_a,
        )
        type_a_state, a_out = step_staged(state.type_a, a_inputs, params.radar, dt_s)
        return _Connected(
            type_a_state,
            state.type_b,
            position_state,
            FunctionRequest(
                ActiveSystem.TYPE_A, a_out.decel_request_mps2, a_out.stage, a_out.trigger
            ),
            a_out,
            v2x_ttc_s,
            bd,
            None,
            mu_map if mu_map is not None else params.type_a.mu_default,
        )
    tyre_ok = not av.flags & FaultFlag.TYRE
    estimate = _valid_mu(inputs.friction_estimate_mu) if tyre_ok else None
    upper = _valid_mu(inputs.friction_upper_bound_mu) if tyre_ok else None
    mu_in = estimate if estimate is not None else _valid_mu(inputs.friction_map_mu)
    if estimate is None and upper is not None:  # the tyres cap an optimistic map
        mu_in = min(mu_in if mu_in is not None else params.type_b.mu_default, upper)
    b_inputs = TypeBInputs(
        available=av.connected_ok,
        ego_speed_mps=ego_speed,
        ego_front_x_m=ego_front.x_m,
        ego_front_y_m=ego_front.y_m,
        ego_heading_rad=heading,
        ego_decel_mps2=av.measured_decel_mps2,
        mu=mu_in,
        conflicts=tuple(
            TypeBConflict(
                rv.vehicle_id, res.crossing_x_m, res.crossing_y_m, res.ego_distance_m, res.ttc_s
            )
            for rv, res in conflicts
        ),
    )
    type_b_state, b_out = step_type_b(state.type_b, b_inputs, params.type_b, dt_s)
    return _Connected(
        state.type_a,
        type_b_state,
        position_state,
        FunctionRequest(ActiveSystem.TYPE_B, b_out.decel_request_mps2, b_out.stage, b_out.trigger),
        b_out,
        v2x_ttc_s,
        None,
        b_out.distance_m,
        mu_in if mu_in is not None else params.type_b.mu_default,
    )


def _overall_state(modes: list[AebState], decel_mps2: float, warning: bool) -> AebState:
    if all(m == AebState.FAULT for m in modes):
        return AebState.FAULT
    if decel_mps2 > 0.0:
        return AebState.BRAKING
    if AebState.HOLD in modes:
        return AebState.HOLD
    if AebState.WARNING in modes or warning:
        return AebState.WARNING
    return AebState.STANDBY


def step(
    state: EcuState, inputs: EcuInputs, params: EcuParams, dt_s: float
) -> tuple[EcuState, EcuOutputs]:
    """One ECU cycle (see module docstring)."""
    system = params.system
    if system == ActiveSystem.NONE:
        return state, _off_outputs(int(inputs.fault_flags))
    connected = system in (ActiveSystem.TYPE_A, ActiveSystem.TYPE_B)
    av = _availability(inputs, params, connected)
    ego_speed = av.ego_speed_mps

    # --- commercial radar logic -----------------------------------------------------------
    radar_ttc_s = radar_min_ttc(inputs.radar_objects, ego_speed, params) if av.radar_ok else None
    radar_state, radar_out = step_radar_aeb(
        state.radar,
        av.radar_ok,
        ego_speed,
        radar_ttc_s,
        params.radar,
        dt_s,
        threat_present=radar_threat_present(inputs.radar_objects, ego_speed, params),
    )
    requests = [
        FunctionRequest(
            ActiveSystem.RADAR, radar_out.decel_request_mps2, radar_out.stage, radar_out.trigger
        )
    ]
    modes = [radar_out.mode]
    warning = radar_out.warning
    throttle_cut = radar_out.throttle_cut
    hold_trigger = radar_out.trigger if radar_out.mode == AebState.HOLD else AebTrigger.NONE
    hold_system = ActiveSystem.RADAR if radar_out.mode == AebState.HOLD else ActiveSystem.NONE

    # --- connected logic ------------------------------------------------------------------
    conn = _connected(state, inputs, params, av, dt_s) if connected else None
    if conn is not None:
        requests.append(conn.request)
        modes.append(conn.out.mode)
        warning = warning or conn.out.warning
        throttle_cut = throttle_cut or conn.out.throttle_cut
        if conn.out.mode == AebState.HOLD and hold_system == ActiveSystem.NONE:
            hold_trigger = conn.out.trigger
            hold_system = system

    # --- merge, overall state -------------------------------------------------------------
    merged = merge_requests(*requests)
    decel = min(max(merged.decel_request_mps2, 0.0), DECEL_REQUEST_MAX_MPS2)
    overall = _overall_state(modes, decel, warning)

    # --- acceleration controller ----------------------------------------------------------
    controller = PiState()
    pedal = 0.0
    stage, active, trigger = AebStage.NONE, ActiveSystem.NONE, AebTrigger.NONE
    if overall == AebState.BRAKING:
        controller, pedal = pi_step(
            state.controller, decel, av.measured_decel_mps2, params.controller
        )
        stage, active, trigger = merged.stage, merged.active_system, merged.trigger
    elif overall == AebState.HOLD:
        pedal = params.radar.hold_pedal_cmd
        active, trigger = hold_system, hold_trigger
    pedal = min(max(pedal, PEDAL_MIN), PEDAL_MAX) if math.isfinite(pedal) else PEDAL_MIN

    v2x_ttc_s = conn.v2x_ttc_s if conn is not None else None
    ttcs = [t for t in (radar_ttc_s, v2x_ttc_s) if t is not None]
    new_state = EcuState(
        radar=radar_state,
        type_a=conn.type_a if conn is not None else state.type_a,
        type_b=conn.type_b if conn is not None else state.type_b,
        controller=controller,
        ego_position=conn.ego_position if conn is not None else state.ego_position,
    )
    outputs = EcuOutputs(
        decel_request_mps2=decel,
        brake_pedal_cmd=pedal,
        state=overall,
        stage=stage,
        active_system=active,
        trigger=trigger,
        warning=warning and overall != AebState.FAULT,
        throttle_cut=throttle_cut,
        ttc_s=_min_opt(ttcs),
        fault_flags=av.flags,
        radar_ttc_s=radar_ttc_s,
        v2x_ttc_s=v2x_ttc_s,
        braking_distance_m=conn.braking_distance_m if conn is not None else None,
        stop_distance_m=conn.stop_distance_m if conn is not None else None,
        mu_used=conn.mu_used if conn is not None else None,
    )
    return new_state, outputs
