"""Property tests of the AEB logic (hypothesis)."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from aeb_hil.dbc.enums import ActiveSystem, AebState, FaultFlag, RadarSensor
from aeb_hil.ecu_emulator.logic.activation import ActivationParams
from aeb_hil.ecu_emulator.logic.ecu import (
    EcuInputs,
    EcuParams,
    EgoGnss,
    RadarObject,
    RemoteVehicle,
    initial_state,
    step,
)
from aeb_hil.ecu_emulator.logic.ttc import (
    Track,
    TtcParams,
    conflict_delta_s,
    crossing_point,
    delta_s,
    ttc_between,
)

KMH = 1.0 / 3.6
DT = 0.01
SETTINGS = settings(
    max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)

coord = st.floats(-200.0, 200.0)
speed = st.floats(0.5, 30.0)
heading = st.floats(-math.pi, math.pi)


def _track(x: float, y: float, v: float, h: float) -> Track:
    return Track(x, y, v * math.cos(h), v * math.sin(h))


def _transform(t: Track, rot: float, tx: float, ty: float) -> Track:
    c, s = math.cos(rot), math.sin(rot)
    return Track(
        c * t.x_m - s * t.y_m + tx,
        s * t.x_m + c * t.y_m + ty,
        c * t.vx_mps - s * t.vy_mps,
        s * t.vx_mps + c * t.vy_mps,
    )


@SETTINGS
@given(coord, coord, speed, heading, coord, coord, speed, heading, heading, coord, coord)
def test_ttc_invariant_under_rotation_and_translation(
    xe: float,
    ye: float,
    ve: float,
    he: float,
    xt: float,
    yt: float,
    vt: float,
    ht: float,
    rot: float,
    tx: float,
    ty: float,
) -> None:
    params = TtcParams()
    ego, tgt = _track(xe, ye, ve, he), _track(xt, yt, vt, ht)
    cross = crossing_point(ego, tgt, params.parallel_sin_tol)
    assume(cross is not None)
    assert cross is not None
    # stay away from the decision edges where rounding may legitimately flip the answer
    assume(abs(math.sin(he - ht)) > 1e-3)
    assume(min(abs(cross.ttr_a_s), abs(cross.ttr_b_s)) > 1e-6)
    assume(abs(abs(cross.ttr_a_s - cross.ttr_b_s) - delta_s(ve, params)) > 1e-6)
    a = ttc_between(ego, tgt, params)
    b = ttc_between(_transform(ego, rot, tx, ty), _transform(tgt, rot, tx, ty), params)
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        scale = 1.0 + abs(a.ttc_s)
        assert math.isclose(a.ttc_s, b.ttc_s, rel_tol=1e-7, abs_tol=1e-7 * scale)
        assert math.isclose(a.ego_distance_m, b.ego_distance_m, rel_tol=1e-7, abs_tol=1e-6)


def _miss_scene(
    params: EcuParams, ve: float, vt: float, ttr_ego: float, ttr_target: float, angle_deg: float
) -> EcuInputs:
    """Ego front at the origin heading +x, crossing point ahead at ttr_ego·ve; the target heads
    at angle_deg to the ego and is ttr_target from the crossing point (negative: already past)."""
    h = math.radians(angle_deg)
    cx = ttr_ego * ve
    tx, ty = cx - vt * math.cos(h) * ttr_target, -vt * math.sin(h) * ttr_target
    return EcuInputs(
        time_s=0.0,
        ego_speed_mps=ve,
        ego_accel_mps2=0.0,
        radar_objects=(
            RadarObject(RadarSensor.FRONT, 1, tx, ty, vt * math.cos(h) - ve, vt * math.sin(h)),
        ),
        radar_available=True,
        ego_gnss=EgoGnss(-params.ego_length_m / 2, 0.0, 0.0, ve, 0.2),
        remote_vehicles=(RemoteVehicle(2, tx, ty, vt, h, 0.0),),
        friction_map_mu=0.4,
        friction_estimate_mu=None,
    )


scene = {
    "ego_kmh": st.floats(5.0, 60.0),
    "target_kmh": st.floats(10.0, 60.0),  # |vy| >= 2.13 m/s at 50°: activation criteria met
    "ttr_ego": st.floats(0.05, 1.45),  # a conflict at this TTR brakes at once (TTC < 1.5 s)
    "system": st.sampled_from([ActiveSystem.RADAR, ActiveSystem.TYPE_A, ActiveSystem.TYPE_B]),
    "angle_deg": st.floats(50.0, 130.0),
}


@SETTINGS
@given(excess=st.floats(1e-3, 3.0), later=st.booleans(), **scene)
def test_no_braking_when_target_misses_the_conflict_point_by_more_than_delta(
    ego_kmh: float,
    target_kmh: float,
    ttr_ego: float,
    excess: float,
    later: bool,
    system: ActiveSystem,
    angle_deg: float,
) -> None:
    params = EcuParams(system=system)
    ve, vt = ego_kmh * KMH, target_kmh * KMH
    ttr_target = ttr_ego + (conflict_delta_s(ve, vt, params.ttc) + excess) * (
        1.0 if later else -1.0
    )
    inputs = _miss_scene(params, ve, vt, ttr_ego, ttr_target, angle_deg)
    _, out = step(initial_state(params), inputs, params, DT)
    assert out.decel_request_mps2 == 0.0
    assert out.state != AebState.BRAKING
    assert out.brake_pedal_cmd == 0.0


@SETTINGS
@given(inside=st.floats(-0.999, 0.999), **scene)
def test_the_same_scenes_brake_when_the_target_is_within_delta(
    ego_kmh: float,
    target_kmh: float,
    ttr_ego: float,
    inside: float,
    system: ActiveSystem,
    angle_deg: float,
) -> None:
    """Companion of the property above: its geometry really is a threat inside the δ window."""
    params = EcuParams(system=system)
    ve, vt = ego_kmh * KMH, target_kmh * KMH
    ttr_target = ttr_ego + inside * conflict_delta_s(ve, vt, params.ttc)
    assume(ttr_target > 1e-3)
    inputs = _miss_scene(params, ve, vt, ttr_ego, ttr_target, angle_deg)
    _, out = step(initial_state(params), inputs, params, DT)
    assert out.state == AebState.BRAKING and out.decel_request_mps2 > 0.0


@SETTINGS
@given(
    xe=coord,
    ye=coord,
    ve=speed,
    he=heading,
    vt=speed,
    crossing_angle=st.floats(0.2, 2.9),
    ttr_ego=st.floats(0.1, 10.0),
    frac=st.floats(-0.9, 0.9),
    rot=heading,
    tx=coord,
    ty=coord,
)
def test_conflict_ttc_invariant_under_rotation_and_translation(
    xe: float,
    ye: float,
    ve: float,
    he: float,
    vt: float,
    crossing_angle: float,
    ttr_ego: float,
    frac: float,
    rot: float,
    tx: float,
    ty: float,
) -> None:
    """Scenes built to be conflicts (|ΔTTR| < δ): same TTC in any global frame."""
    params = TtcParams()
    ttr_t = ttr_ego + frac * delta_s(ve, params)
    assume(ttr_t > 1e-3)
    ego = _track(xe, ye, ve, he)
    px, py = xe + ego.vx_mps * ttr_ego, ye + ego.vy_mps * ttr_ego  # crossing point
    ht = he + crossing_angle
    tgt = _track(px - vt * math.cos(ht) * ttr_t, py - vt * math.sin(ht) * ttr_t, vt, ht)
    a = ttc_between(ego, tgt, params)
    b = ttc_between(_transform(ego, rot, tx, ty), _transform(tgt, rot, tx, ty), params)
    assert a is not None and b is not None
    assert math.isclose(a.ttc_s, min(ttr_ego, ttr_t), rel_tol=1e-6, abs_tol=1e-6)
    assert math.isclose(a.ttc_s, b.ttc_s, rel_tol=1e-7, abs_tol=1e-7)
    assert math.isclose(a.ego_distance_m, b.ego_distance_m, rel_tol=1e-7, abs_tol=1e-6)


def _finite_or_wild() -> st.SearchStrategy[float]:
    return st.one_of(
        st.floats(-100.0, 100.0),
        st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1e12, -1e12]),
    )


radar_object = st.builds(
    RadarObject,
    sensor=st.sampled_from(list(RadarSensor)),
    object_id=st.integers(0, 63),
    dx_m=_finite_or_wild(),
    dy_m=_finite_or_wild(),
    vx_rel_mps=_finite_or_wild(),
    vy_rel_mps=_finite_or_wild(),
)
remote = st.builds(
    RemoteVehicle,
    vehicle_id=st.integers(0, 255),
    x_m=_finite_or_wild(),
    y_m=_finite_or_wild(),
    speed_mps=_finite_or_wild(),
    heading_rad=_finite_or_wild(),
    age_s=st.one_of(st.floats(0.0, 1.0), st.just(math.nan)),
)
gnss = st.builds(
    EgoGnss,
    x_m=_finite_or_wild(),
    y_m=_finite_or_wild(),
    heading_rad=_finite_or_wild(),
    speed_mps=_finite_or_wild(),
    accuracy_m=st.floats(0.0, 5.0),
    age_s=st.floats(0.0, 0.2),
)
opt_mu = st.one_of(st.none(), st.floats(-1.0, 2.0), st.just(math.nan))
ecu_inputs = st.builds(
    EcuInputs,
    time_s=st.just(0.0),
    ego_speed_mps=st.one_of(st.none(), st.floats(0.0, 20.0), _finite_or_wild()),
    ego_accel_mps2=st.one_of(st.none(), _finite_or_wild()),
    radar_objects=st.lists(radar_object, max_size=3).map(tuple),
    radar_available=st.booleans(),
    ego_gnss=st.one_of(st.none(), gnss),
    remote_vehicles=st.lists(remote, max_size=3).map(tuple),
    friction_map_mu=opt_mu,
    friction_estimate_mu=opt_mu,
    fault_flags=st.integers(0, 127),
)


@settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    sequence=st.lists(ecu_inputs, min_size=1, max_size=12),
    system=st.sampled_from(list(ActiveSystem)),
    vy_min=st.sampled_from([2.0, 2.0 * KMH]),
)
def test_requests_always_within_dbc_ranges(
    sequence: list[EcuInputs], system: ActiveSystem, vy_min: float
) -> None:
    params = EcuParams(system=system, activation=ActivationParams(target_vy_min_mps=vy_min))
    state = initial_state(params)
    for inputs in sequence:
        state, out = step(state, inputs, params, DT)
        assert 0.0 <= out.decel_request_mps2 <= 15.0
        assert 0.0 <= out.brake_pedal_cmd <= 1.0
        assert out.ttc_s is None or (math.isfinite(out.ttc_s) and out.ttc_s >= 0.0)
        assert 0 <= out.fault_flags <= 127
        if system == ActiveSystem.NONE:
            assert out.state == AebState.OFF
        if out.state == AebState.FAULT:
            assert out.decel_request_mps2 == 0.0
        if inputs.ego_speed_mps is None:
            assert out.fault_flags & FaultFlag.SPEED or system == ActiveSystem.NONE


@settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    ve=st.floats(5 * KMH, 60 * KMH),
    vt=st.floats(3.0, 20.0),
    d0=st.floats(8.0, 40.0),
    system=st.sampled_from([ActiveSystem.RADAR, ActiveSystem.TYPE_A, ActiveSystem.TYPE_B]),
)
def test_requests_within_ranges_on_a_closed_loop_crossing(
    ve: float, vt: float, d0: float, system: ActiveSystem
) -> None:
    """Collision course, simple plant following the pedal: requests stay in range to standstill."""
    params = EcuParams(system=system)
    state = initial_state(params)
    x, y, v, a = -d0, -vt * d0 / ve, ve, 0.0
    for k in range(400):
        inputs = EcuInputs(
            time_s=k * DT,
            ego_speed_mps=v,
            ego_accel_mps2=-a,
            radar_objects=(RadarObject(RadarSensor.RIGHT, 1, -x, y, -v, vt),),
            radar_available=True,
            ego_gnss=EgoGnss(x - 2.2, 0.0, 0.0, v, 0.2),
            remote_vehicles=(RemoteVehicle(5, 0.0, y, vt, math.pi / 2, 0.0),),
            friction_map_mu=0.6,
            friction_estimate_mu=0.4 if a > 1.0 else None,
        )
        state, out = step(state, inputs, params, DT)
        assert 0.0 <= out.decel_request_mps2 <= 15.0
        assert 0.0 <= out.brake_pedal_cmd <= 1.0
        a += (min(12.0 * out.brake_pedal_cmd, 0.4 * 9.81) - a) * (1.0 - math.exp(-DT / 0.08))
        v = max(v - a * DT, 0.0)
        x += v * DT
        y += vt * DT


@settings(max_examples=200, deadline=None)
@given(
    speed_mps=st.floats(0.0, 60.0),
    mu=st.floats(0.05, 1.5),
    dead_time_s=st.floats(0.0, 0.2),
    tau_s=st.floats(0.0, 0.3),
)
def test_braking_distance_upper_bound_holds(
    speed_mps: float, mu: float, dead_time_s: float, tau_s: float
) -> None:
    from aeb_hil.ecu_emulator.logic.radar_aeb import RadarAebParams
    from aeb_hil.ecu_emulator.logic.type_a import (
        TypeAParams,
        braking_distance_m,
        braking_distance_upper_bound_m,
    )

    radar = RadarAebParams()
    params = TypeAParams(actuator_dead_time_s=dead_time_s, actuator_time_constant_s=tau_s)
    bd = braking_distance_m(speed_mps, mu, radar, params)
    assert bd <= braking_distance_upper_bound_m(speed_mps, mu, radar, params)
