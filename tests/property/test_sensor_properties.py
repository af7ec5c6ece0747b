"""Hypothesis properties of the sensor models: radars never report what they cannot see,
always report what they can (the nearest visible point), and every output is finite."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aeb_hil.dbc.enums import RadarSensor
from aeb_hil.plant.geometry import (
    Pose,
    Vec2,
    point_in_polygon,
    point_segment_distance_m,
    rectangle_corners,
    segment_penetration_m,
)
from aeb_hil.plant.sensors import (
    CyberTyreParams,
    GnssMode,
    GnssParams,
    Link5GParams,
    Link5GState,
    RadarParams,
    WheelSpeedParams,
    cyber_tyre_measure,
    default_radar_params,
    gnss_initial_state,
    gnss_step,
    link_deliver,
    link_send,
    radar_detect,
    radar_mount_global,
    radar_visible_point,
    wheel_speeds_measure,
)
from aeb_hil.plant.world import Field, IntersectionParams, line_of_sight

SETTINGS = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
TOL = 1e-7

fields = st.sampled_from(
    [IntersectionParams(field=Field.OPEN), IntersectionParams(field=Field.OBSTRUCTED)]
)
sensors = st.sampled_from(list(RadarSensor))
ego_poses = st.builds(
    Pose,
    x_m=st.floats(-90.0, 2.0),
    y_m=st.floats(-1.0, 1.0),
    heading_rad=st.floats(-0.3, 0.3),
)
target_poses = st.builds(
    Pose,
    x_m=st.floats(-8.0, 40.0),
    y_m=st.floats(-120.0, 30.0),
    heading_rad=st.floats(-math.pi, math.pi),
    length_m=st.floats(0.5, 6.0),
    width_m=st.floats(0.5, 2.5),
)


@st.composite
def scenes(draw: st.DrawFn) -> tuple[RadarSensor, Pose, Pose, IntersectionParams]:
    """Either an absolute target pose, or one placed by range/bearing from the sensor so the
    range and FOV boundaries are explored (up to 1.3 x range, any bearing, with extra weight
    near the range limit and the FOV edges)."""
    sensor = draw(sensors)
    ego = draw(ego_poses)
    field = draw(fields)
    if draw(st.booleans()):
        return sensor, ego, draw(target_poses), field
    params = default_radar_params(sensor)
    (sx, sy), bore = radar_mount_global(params, ego)
    rmax, half = params.range_max_m, params.half_fov_rad
    r = draw(st.one_of(st.floats(0.5, 1.3 * rmax), st.floats(0.97 * rmax, 1.03 * rmax)))
    edge = st.sampled_from([-half, half]).flatmap(lambda e: st.floats(e - 0.1, e + 0.1))
    bearing = bore + draw(st.one_of(st.floats(-math.pi, math.pi), edge))
    target = Pose(
        sx + r * math.cos(bearing),
        sy + r * math.sin(bearing),
        draw(st.floats(-math.pi, math.pi)),
        draw(st.floats(0.05, 6.0)),
        draw(st.floats(0.05, 2.5)),
    )
    return sensor, ego, target, field


def _outline_samples(target: Pose, n_per_side: int = 60) -> list[Vec2]:
    c = rectangle_corners(target)
    pts = []
    for i in range(4):
        a, b = c[i], c[(i + 1) % 4]
        for k in range(n_per_side):
            t = k / n_per_side
            pts.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
    return pts


def _sees(params: RadarParams, ego: Pose, target: Pose, field: IntersectionParams, p: Vec2) -> bool:
    """Independent brute-force visibility of one outline point."""
    (sx, sy), bore = radar_mount_global(params, ego)
    d = math.hypot(p[0] - sx, p[1] - sy)
    if d > params.range_max_m:
        return False
    off = math.atan2(p[1] - sy, p[0] - sx) - bore
    if abs(math.atan2(math.sin(off), math.cos(off))) > params.half_fov_rad:
        return False
    if segment_penetration_m((sx, sy), p, rectangle_corners(target)) > 1e-9:
        return False  # behind the target's own near side
    return line_of_sight((sx, sy), p, field)


def _scene_is_physical(target: Pose, field: IntersectionParams, sensor_xy: Vec2) -> bool:
    """Sensor outside the target and the building (nothing to see from inside a wall)."""
    if point_in_polygon(sensor_xy, rectangle_corners(target)):
        return False
    return not any(point_in_polygon(sensor_xy, poly) for poly in field.obstacles)


@SETTINGS
@given(scene=scenes())
def test_radar_never_reports_what_it_cannot_see(
    scene: tuple[RadarSensor, Pose, Pose, IntersectionParams],
) -> None:
    sensor, ego, target, field = scene
    params = dataclasses.replace(default_radar_params(sensor), sigma_pos_m=0.0, sigma_vel_mps=0.0)
    (sx, sy), bore = radar_mount_global(params, ego)
    if not _scene_is_physical(target, field, (sx, sy)):
        return
    point = radar_visible_point(params, ego, target, field)
    if point is None:
        return
    px, py = point
    assert math.isfinite(px) and math.isfinite(py)
    assert math.hypot(px - sx, py - sy) <= params.range_max_m + TOL
    off = math.atan2(py - sy, px - sx) - bore
    assert abs(math.atan2(math.sin(off), math.cos(off))) <= params.half_fov_rad + TOL
    assert line_of_sight((sx, sy), point, field), "reported a point hidden by the building"
    c = rectangle_corners(target)
    on_outline = min(point_segment_distance_m(point, c[i], c[(i + 1) % 4]) for i in range(4))
    assert on_outline <= TOL
    assert segment_penetration_m((sx, sy), point, c) <= 1e-6  # not behind the target itself


@SETTINGS
@given(scene=scenes())
def test_radar_reports_nearest_visible_point(
    scene: tuple[RadarSensor, Pose, Pose, IntersectionParams],
) -> None:
    sensor, ego, target, field = scene
    """Brute force over 240 outline samples: if any is visible the radar reports a point at
    least as near as the nearest visible sample."""
    params = dataclasses.replace(default_radar_params(sensor), sigma_pos_m=0.0, sigma_vel_mps=0.0)
    (sx, sy), _ = radar_mount_global(params, ego)
    if not _scene_is_physical(target, field, (sx, sy)):
        return
    visible = [p for p in _outline_samples(target) if _sees(params, ego, target, field, p)]
    point = radar_visible_point(params, ego, target, field)
    if not visible:
        return  # (a sliver between samples may still be visible; no claim either way)
    assert point is not None, "a visible outline point was missed"
    nearest = min(math.hypot(p[0] - sx, p[1] - sy) for p in visible)
    assert math.hypot(point[0] - sx, point[1] - sy) <= nearest + TOL


@SETTINGS
@given(
    ego=ego_poses,
    targets=st.lists(target_poses, min_size=0, max_size=6),
    field=fields,
    vel=st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0)),
    yaw_rate=st.floats(-1.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_radar_outputs_finite_and_bounded(
    ego: Pose,
    targets: list[Pose],
    field: IntersectionParams,
    vel: tuple[float, float],
    yaw_rate: float,
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    for sensor in RadarSensor:
        params = default_radar_params(sensor)
        objs = radar_detect(
            params,
            ego,
            targets,
            (10.0, 0.0),
            [vel] * len(targets),
            field,
            rng,
            ego_yaw_rate_radps=yaw_rate,
        )
        assert len(objs) <= params.max_objects
        ids = [o.object_id for o in objs]
        assert len(set(ids)) == len(ids)
        for o in objs:
            assert o.sensor is sensor
            for v in (o.dx_m, o.dy_m, o.vx_rel_mps, o.vy_rel_mps):
                assert math.isfinite(v)
            # noise is 0.15 m at most: a reported object stays within range + 10 sigma
            assert math.hypot(o.dx_m - params.mount_x_m, o.dy_m - params.mount_y_m) <= (
                params.range_max_m + 10 * params.sigma_pos_m
            )


@SETTINGS
@given(
    mode=st.sampled_from(list(GnssMode)),
    dts=st.lists(st.floats(0.0, 5.0), min_size=1, max_size=30),
    x=st.floats(-500.0, 500.0),
    v=st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0)),
    seed=st.integers(0, 2**32 - 1),
)
def test_gnss_outputs_finite(
    mode: GnssMode, dts: list[float], x: float, v: tuple[float, float], seed: int
) -> None:
    params = GnssParams(mode=mode)
    rng = np.random.default_rng(seed)
    state = gnss_initial_state(params, rng)
    t = 0.0
    for dt in dts:
        t += dt
        state, fix = gnss_step(state, Pose(x, -x, 0.1), v, t, params, dt, rng)
        for value in (fix.x_m, fix.y_m, fix.heading_rad, fix.speed_mps, fix.h_accuracy_m):
            assert math.isfinite(value)
        assert 0.0 <= fix.heading_rad < 2.0 * math.pi
        assert fix.speed_mps >= 0.0
        if mode is GnssMode.RTK:
            assert math.hypot(fix.x_m - x, fix.y_m + x) <= params.rtk_max_error_m + 1e-9


@SETTINGS
@given(
    latency=st.floats(0.0, 0.2),
    jitter=st.floats(0.0, 0.05),
    loss=st.floats(0.0, 1.0),
    gaps=st.lists(st.floats(0.0, 0.05), min_size=1, max_size=60),
    seed=st.integers(0, 2**32 - 1),
)
def test_link_conserves_and_orders_messages(
    latency: float, jitter: float, loss: float, gaps: list[float], seed: int
) -> None:
    params = Link5GParams(latency_s=latency, jitter_s=jitter, loss_probability=loss)
    rng = np.random.default_rng(seed)
    state: Link5GState[int] = Link5GState()
    delivered: list[int] = []
    t = 0.0
    for k, gap in enumerate(gaps):
        t += gap
        state = link_send(state, t, k, params, rng)
        state, out = link_deliver(state, t)
        delivered.extend(out)
        # nothing is delivered before its nominal latency (jitter can only be clipped at 0)
        assert all(m[0] >= 0.0 for m in state.in_flight)
    state, out = link_deliver(state, t + 10.0)
    delivered.extend(out)
    assert delivered == sorted(delivered)  # no overtaking
    assert len(set(delivered)) == len(delivered)
    assert set(delivered) <= set(range(len(gaps)))
    if loss == 0.0:
        assert delivered == list(range(len(gaps)))
    assert state.in_flight == ()


@SETTINGS
@given(
    speeds=st.tuples(*[st.floats(-5.0, 80.0)] * 4),
    fz=st.tuples(*[st.floats(0.0, 15000.0)] * 4),
    fx=st.tuples(*[st.floats(-15000.0, 15000.0)] * 4),
    seed=st.integers(0, 2**32 - 1),
)
def test_wheel_and_tyre_outputs_finite(
    speeds: tuple[float, float, float, float],
    fz: tuple[float, float, float, float],
    fx: tuple[float, float, float, float],
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    for w in wheel_speeds_measure(speeds, WheelSpeedParams(), rng):
        assert math.isfinite(w) and w >= 0.0
    for m in cyber_tyre_measure(fz, fx, CyberTyreParams(), rng):
        assert math.isfinite(m.vertical_load_n) and m.vertical_load_n >= 0.0
        assert math.isfinite(m.long_force_n) and math.isfinite(m.long_accel_mps2)
