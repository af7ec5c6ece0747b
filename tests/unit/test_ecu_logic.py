"""ECU composition: scenario tests from constant-speed kinematics, faults, merge, HOLD."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from aeb_hil.dbc.enums import (
    ActiveSystem,
    AebStage,
    AebState,
    AebTrigger,
    FaultFlag,
    FixType,
    RadarSensor,
)
from aeb_hil.ecu_emulator.logic.ecu import (
    EcuInputs,
    EcuOutputs,
    EcuParams,
    EgoGnss,
    RadarObject,
    RemoteVehicle,
    initial_state,
    step,
)
from aeb_hil.ecu_emulator.logic.merge import FunctionRequest, merge_requests
from aeb_hil.ecu_emulator.logic.type_a import braking_distance_m

KMH = 1.0 / 3.6
DT = 0.01
HALF_LEN = 2.2  # ego length 4.4 m / 2


def scene_inputs(
    k: int,
    ego_speed: float,
    target_speed: float,
    d0_m: float,
    target_lead_s: float = 0.0,
    mu: float = 0.85,
    **overrides: object,
) -> EcuInputs:
    """Ego heads +x, its front starts d0 before the crossing at the origin; the target heads +y
    from the ego's right and reaches the origin ``target_lead_s`` before the ego front does."""
    t = k * DT
    x_front = -d0_m + ego_speed * t
    t_ego_arrives = d0_m / ego_speed
    y_target = -target_speed * (t_ego_arrives - target_lead_s) + target_speed * t
    inputs = EcuInputs(
        time_s=t,
        ego_speed_mps=ego_speed,
        ego_accel_mps2=0.0,
        radar_objects=(
            RadarObject(RadarSensor.RIGHT, 3, -x_front, y_target, -ego_speed, target_speed),
        ),
        radar_available=True,
        ego_gnss=EgoGnss(x_front - HALF_LEN, 0.0, 0.0, ego_speed, 0.3),
        remote_vehicles=(RemoteVehicle(11, 0.0, y_target, target_speed, math.pi / 2, 0.0),),
        friction_map_mu=mu,
        friction_estimate_mu=None,
    )
    return replace(inputs, **overrides)  # type: ignore[arg-type]


def run(params: EcuParams, n: int, make: object) -> list[EcuOutputs]:
    state = initial_state(params)
    outs = []
    for k in range(n):
        state, out = step(state, make(k), params, DT)  # type: ignore[operator]
        outs.append(out)
    return outs


def first_braking(outs: list[EcuOutputs]) -> int | None:
    for k, o in enumerate(outs):
        if o.state == AebState.BRAKING:
            return k
    return None


def test_radar_braking_starts_when_ttc_drops_below_1_5_s() -> None:
    v, d0 = 40 * KMH, 40.03
    outs = run(EcuParams(system=ActiveSystem.RADAR), 300, lambda k: scene_inputs(k, v, v, d0))
    # constant-speed kinematics: TTC(k) = TTR_ego(k) = (d0 - v·k·dt) / v
    expected = next(k for k in range(300) if (d0 - v * k * DT) / v < 1.5)
    k0 = first_braking(outs)
    assert k0 == expected
    assert outs[k0 - 1].state == AebState.WARNING  # warned before (TTC < 2.5 s)
    assert outs[k0].ttc_s == pytest.approx((d0 - v * k0 * DT) / v, abs=1e-9)
    assert outs[k0].trigger == AebTrigger.TTC_RADAR
    assert outs[k0].active_system == ActiveSystem.RADAR
    # 40 km/h = v_a → stage B: Level A for 300 ms, then Level B
    assert [o.stage for o in outs[k0 : k0 + 30]] == [AebStage.LEVEL_A] * 30
    assert outs[k0 + 30].stage == AebStage.LEVEL_B
    radar = EcuParams().radar
    assert outs[k0].decel_request_mps2 == radar.level_a_mps2
    assert outs[k0 + 30].decel_request_mps2 == radar.level_b_mps2
    assert all(o.throttle_cut and 0.0 < o.brake_pedal_cmd <= 1.0 for o in outs[k0:])
    assert all(o.decel_request_mps2 == 0.0 for o in outs[:k0])


@pytest.mark.parametrize("system", [ActiveSystem.RADAR, ActiveSystem.TYPE_A, ActiveSystem.TYPE_B])
@pytest.mark.parametrize("lead_s", [2.0, -2.0])
def test_no_braking_when_target_passes_well_before_or_after(
    system: ActiveSystem, lead_s: float
) -> None:
    v = 50 * KMH
    outs = run(EcuParams(system=system), 350, lambda k: scene_inputs(k, v, v, 50.0, lead_s))
    assert first_braking(outs) is None
    assert all(o.decel_request_mps2 == 0.0 and o.brake_pedal_cmd == 0.0 for o in outs)


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_type_a_braking_distance_trigger_before_the_radar(mu: float) -> None:
    v, d0 = 60 * KMH, 60.0
    params = EcuParams(system=ActiveSystem.TYPE_A)
    outs = run(params, 300, lambda k: scene_inputs(k, v, v, d0, mu=mu))
    k0 = first_braking(outs)
    assert k0 is not None
    o = outs[k0]
    assert o.trigger == AebTrigger.BRAKING_DISTANCE and o.active_system == ActiveSystem.TYPE_A
    distance = d0 - v * k0 * DT
    bd = braking_distance_m(v, mu, params.radar, params.type_a)
    expected = params.type_a.safety_factor * bd + params.type_a.margin_m
    assert expected - v * DT < distance <= expected  # first tick with k·BD + margin >= distance
    assert distance > 1.5 * v  # earlier than the radar TTC trigger (25 m)
    assert o.braking_distance_m == pytest.approx(bd)


def test_type_b_profile_trigger() -> None:
    v, d0, mu = 60 * KMH, 80.0, 0.85
    params = EcuParams(system=ActiveSystem.TYPE_B)
    outs = run(params, 300, lambda k: scene_inputs(k, v, v, d0, mu=mu))
    k0 = first_braking(outs)
    assert k0 is not None
    o = outs[k0]
    assert o.trigger == AebTrigger.TYPE_B and o.stage == AebStage.TYPE_B_PROFILE
    assert o.active_system == ActiveSystem.TYPE_B
    # the profile starts at k_min·μ·g, reached within the jerk limit (0.25 m/s^2 per tick)
    step = params.type_b.jerk_limit_mps3 * DT
    assert o.decel_request_mps2 == pytest.approx(step)
    start = params.type_b.k_min * mu * 9.81
    ramp = math.ceil(start / step)
    assert outs[k0 + ramp].decel_request_mps2 == pytest.approx(start, rel=0.02)
    assert o.mu_used == mu
    # the request grows along the exponential profile
    assert outs[k0 + 50].decel_request_mps2 > o.decel_request_mps2


def test_type_b_uses_the_cyber_tyre_estimate_when_known() -> None:
    params = EcuParams(system=ActiveSystem.TYPE_B)
    inp = scene_inputs(0, 16.0, 16.0, 80.0, mu=0.6, friction_estimate_mu=0.4)
    _, out = step(initial_state(params), inp, params, DT)
    assert out.mu_used == 0.4
    inp = replace(inp, fault_flags=int(FaultFlag.TYRE))
    _, out = step(initial_state(params), inp, params, DT)
    assert out.mu_used == 0.6


def test_system_none_is_always_off() -> None:
    outs = run(
        EcuParams(system=ActiveSystem.NONE), 300, lambda k: scene_inputs(k, 11.0, 11.0, 30.0)
    )
    assert all(o.state == AebState.OFF and o.decel_request_mps2 == 0.0 for o in outs)


def test_stale_speed_faults_and_recovers() -> None:
    params = EcuParams(system=ActiveSystem.RADAR)
    state = initial_state(params)
    state, out = step(state, scene_inputs(0, 11.0, 11.0, 60.0, ego_speed_mps=None), params, DT)
    assert out.state == AebState.FAULT and out.fault_flags & FaultFlag.SPEED
    assert out.decel_request_mps2 == 0.0 and out.brake_pedal_cmd == 0.0
    state, out = step(state, scene_inputs(1, 11.0, 11.0, 60.0), params, DT)
    assert out.state == AebState.STANDBY and out.fault_flags == 0


def test_stale_radar_during_braking_releases() -> None:
    params = EcuParams(system=ActiveSystem.RADAR)
    state = initial_state(params)
    state, out = step(state, scene_inputs(0, 11.0, 11.0, 12.0), params, DT)
    assert out.state == AebState.BRAKING
    # every radar stale (the node saw none of them: radar_available False)
    stale = scene_inputs(
        1, 11.0, 11.0, 12.0, fault_flags=int(FaultFlag.RADAR), radar_available=False
    )
    state, out = step(state, stale, params, DT)
    assert out.state == AebState.FAULT and out.decel_request_mps2 == 0.0
    assert not out.throttle_cut and out.fault_flags & FaultFlag.RADAR


def test_one_radar_out_degrades_the_radar_function_it_does_not_switch_it_off() -> None:
    """Issue 13.7: the RADAR flag with other radars still reporting: braking goes on, the
    degradation is reported."""
    params = EcuParams(system=ActiveSystem.RADAR)
    state = initial_state(params)
    degraded = scene_inputs(0, 11.0, 11.0, 12.0, fault_flags=int(FaultFlag.RADAR))
    state, out = step(state, degraded, params, DT)
    assert out.state == AebState.BRAKING and out.fault_flags & FaultFlag.RADAR


def test_type_a_degrades_without_gnss_and_faults_without_anything() -> None:
    params = EcuParams(system=ActiveSystem.TYPE_A)
    _, out = step(
        initial_state(params), scene_inputs(0, 11.0, 11.0, 12.0, ego_gnss=None), params, DT
    )
    assert out.state == AebState.BRAKING and out.active_system == ActiveSystem.RADAR
    assert out.fault_flags & FaultFlag.GNSS
    inp = scene_inputs(0, 11.0, 11.0, 12.0, ego_gnss=None, radar_available=False)
    _, out = step(initial_state(params), inp, params, DT)
    assert out.state == AebState.FAULT
    assert out.fault_flags & FaultFlag.GNSS and out.fault_flags & FaultFlag.RADAR


def test_connected_works_without_radar() -> None:
    params = EcuParams(system=ActiveSystem.TYPE_A)
    inp = scene_inputs(0, 11.0, 11.0, 12.0, radar_available=False, radar_objects=())
    _, out = step(initial_state(params), inp, params, DT)
    assert out.state == AebState.BRAKING and out.active_system == ActiveSystem.TYPE_A
    assert out.trigger == AebTrigger.TTC_V2X


def test_old_v2x_state_is_ignored_and_inaccurate_gnss_is_a_fault() -> None:
    params = EcuParams(system=ActiveSystem.TYPE_A)
    base = scene_inputs(0, 11.0, 11.0, 12.0, radar_available=False, radar_objects=())
    old = replace(base, remote_vehicles=(replace(base.remote_vehicles[0], age_s=0.6),))
    _, out = step(initial_state(params), old, params, DT)
    assert out.state == AebState.STANDBY and out.v2x_ttc_s is None
    assert base.ego_gnss is not None
    bad = replace(base, ego_gnss=replace(base.ego_gnss, accuracy_m=5.0))
    _, out = step(initial_state(params), bad, params, DT)
    assert out.state == AebState.FAULT and out.fault_flags & FaultFlag.GNSS


@pytest.mark.parametrize(
    ("fix_type", "accuracy_m", "usable"),
    [
        (FixType.RTK_FIXED, 1.9, True),
        (FixType.RTK_FIXED, 5.0, False),
        (FixType.STANDALONE, 8.8, True),  # the plant's standalone model: metres, common-mode
        (FixType.STANDALONE, 15.1, False),  # degraded: the errors are no longer common
        (FixType.DGNSS, 5.0, False),
    ],
)
def test_the_gnss_accuracy_gate_depends_on_the_fix_type(
    fix_type: FixType, accuracy_m: float, usable: bool
) -> None:
    """Issue 17: a standalone fix reports metres of absolute error, most of it common to the
    remote vehicles' standalone fixes; the connected geometry is relative, so it is accepted up
    to 15 m (it used to fault at the 2 m RTK limit and leave Type A colliding at 57.8 km/h)."""
    params = EcuParams(system=ActiveSystem.TYPE_A)
    base = scene_inputs(0, 11.0, 11.0, 12.0, radar_available=False, radar_objects=())
    assert base.ego_gnss is not None
    gnss = replace(base.ego_gnss, accuracy_m=accuracy_m, fix_type=int(fix_type))
    _, out = step(initial_state(params), replace(base, ego_gnss=gnss), params, DT)
    assert bool(out.fault_flags & FaultFlag.GNSS) == (not usable)


def test_v2x_message_age_is_extrapolated() -> None:
    params = EcuParams(system=ActiveSystem.TYPE_A)
    base = scene_inputs(0, 11.0, 11.0, 30.0, radar_available=False, radar_objects=())
    rv = base.remote_vehicles[0]
    # The same vehicle reported 0.2 s ago from 0.2 s further back gives the same TTC.
    aged = replace(rv, y_m=rv.y_m - 0.2 * rv.speed_mps, age_s=0.2)
    _, a = step(initial_state(params), base, params, DT)
    _, b = step(initial_state(params), replace(base, remote_vehicles=(aged,)), params, DT)
    assert a.v2x_ttc_s is not None and b.v2x_ttc_s == pytest.approx(a.v2x_ttc_s)


def test_e2e_flag_passes_through_without_disabling() -> None:
    params = EcuParams(system=ActiveSystem.RADAR)
    inp = scene_inputs(0, 11.0, 11.0, 12.0, fault_flags=int(FaultFlag.E2E))
    _, out = step(initial_state(params), inp, params, DT)
    assert out.state == AebState.BRAKING and out.fault_flags == FaultFlag.E2E


def test_hold_after_standstill() -> None:
    params = EcuParams(system=ActiveSystem.RADAR)
    state = initial_state(params)
    state, out = step(state, scene_inputs(0, 11.0, 11.0, 12.0), params, DT)
    assert out.state == AebState.BRAKING
    stopped = scene_inputs(1, 11.0, 11.0, 12.0, ego_speed_mps=0.0, radar_objects=())
    state, out = step(state, stopped, params, DT)
    assert out.state == AebState.HOLD and out.decel_request_mps2 == 0.0
    assert out.brake_pedal_cmd == params.radar.hold_pedal_cmd and out.throttle_cut
    assert out.active_system == ActiveSystem.RADAR and out.trigger == AebTrigger.TTC_RADAR
    for _ in range(round(params.radar.hold_time_s / DT) + 1):
        state, out = step(state, stopped, params, DT)
    assert out.state == AebState.STANDBY and out.brake_pedal_cmd == 0.0 and not out.throttle_cut


def test_merge_takes_the_larger_request() -> None:
    radar = FunctionRequest(ActiveSystem.RADAR, 5.0, AebStage.LEVEL_A, AebTrigger.TTC_RADAR)
    conn = FunctionRequest(ActiveSystem.TYPE_B, 6.0, AebStage.TYPE_B_PROFILE, AebTrigger.TYPE_B)
    m = merge_requests(radar, conn)
    assert (m.decel_request_mps2, m.active_system, m.trigger) == (
        6.0,
        ActiveSystem.TYPE_B,
        AebTrigger.TYPE_B,
    )
    tie = merge_requests(radar, replace(conn, decel_request_mps2=5.0))
    assert tie.active_system == ActiveSystem.RADAR
    none = merge_requests(
        replace(radar, decel_request_mps2=0.0), replace(conn, decel_request_mps2=math.nan)
    )
    assert none.active_system == ActiveSystem.NONE and none.decel_request_mps2 == 0.0
