"""Unit tests of plant.sensors: radars (range, FOV, occlusion), wheel speeds, IMU, GNSS,
5G link, V2V, friction map, Cyber Tyre."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aeb_hil.dbc.enums import FixType, RadarSensor, TyreStatus
from aeb_hil.plant.geometry import Pose, global_to_ego
from aeb_hil.plant.sensors import (
    CORRELATED_GNSS_TERMS,
    DEFAULT_RADARS,
    PAPER_GNSS_TERMS,
    CyberTyreParams,
    FrictionMapParams,
    GnssMode,
    GnssParams,
    GnssState,
    ImuParams,
    Link5GParams,
    Link5GState,
    RadarParams,
    WheelSpeedParams,
    common_draws,
    cyber_tyre_measure,
    default_radar_params,
    esc_vehicle_speed_mps,
    friction_map_entries,
    gauss_markov_step,
    gnss_initial_state,
    gnss_step,
    imu_measure,
    link_deliver,
    link_send,
    message_age_s,
    radar_detect,
    radar_mount_global,
    radar_visible_point,
    v2v_message,
    wheel_speeds_measure,
)
from aeb_hil.plant.world import Field, IntersectionParams

OPEN = IntersectionParams(field=Field.OPEN)
# the corner of the paper's sketch (-7, -3.5): the occlusion tables below are built for it
OBSTRUCTED = IntersectionParams(
    field=Field.OBSTRUCTED, building_corner_x_m=-7.0, building_corner_y_m=-3.5
)
EGO_AT_ORIGIN = Pose(-2.2, 0.0, 0.0)  # front-bumper centre at the global origin


def noiseless(params: RadarParams) -> RadarParams:
    return dataclasses.replace(params, sigma_pos_m=0.0, sigma_vel_mps=0.0)


def radar(sensor: RadarSensor) -> RadarParams:
    return noiseless(default_radar_params(sensor))


def tiny_target_at(
    sensor_params: RadarParams, range_m: float, angle_from_boresight_rad: float
) -> Pose:
    """A 2 cm square target whose nearest point is ~range_m from the sensor on the ray."""
    (sx, sy), bore = radar_mount_global(sensor_params, EGO_AT_ORIGIN)
    a = bore + angle_from_boresight_rad
    r = range_m + 0.01
    return Pose(sx + r * math.cos(a), sy + r * math.sin(a), a, 0.02, 0.02)


def detect(
    params: RadarParams, target: Pose, field: IntersectionParams = OPEN, seed: int = 0
) -> tuple:
    return radar_detect(
        params, EGO_AT_ORIGIN, target, (0.0, 0.0), (0.0, 0.0), field, np.random.default_rng(seed)
    )


# ---------------------------------------------------------------------------------------------
# Radar configuration, range and FOV
# ---------------------------------------------------------------------------------------------


def test_default_radar_layout() -> None:
    front, left, right = DEFAULT_RADARS
    assert (front.sensor, left.sensor, right.sensor) == tuple(RadarSensor)
    assert front.range_max_m == 200.0 and front.half_fov_rad == pytest.approx(math.radians(15))
    assert (left.mount_y_m, right.mount_y_m) == (0.9, -0.9)
    assert left.boresight_rad == pytest.approx(math.radians(45))
    assert right.boresight_rad == pytest.approx(math.radians(-45))
    assert left.range_max_m == right.range_max_m == 80.0
    assert all(r.max_objects == 4 for r in DEFAULT_RADARS)


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"range_max_m": 0.0}, "range_max_m"),
        ({"half_fov_rad": 0.0}, "half_fov_rad"),
        ({"half_fov_rad": math.pi / 2}, "half_fov_rad"),
        ({"sigma_pos_m": -0.1}, "sigma_pos_m"),
        ({"max_objects": 0}, "max_objects"),
    ],
)
def test_radar_params_validation(changes: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        RadarParams(**changes)  # type: ignore[arg-type]


@pytest.mark.parametrize("sensor", list(RadarSensor))
@pytest.mark.parametrize(
    ("range_fraction", "expected"), [(0.5, True), (0.999, True), (1.001, False), (1.5, False)]
)
def test_radar_range_boundary(sensor: RadarSensor, range_fraction: float, expected: bool) -> None:
    p = radar(sensor)
    objs = detect(p, tiny_target_at(p, range_fraction * p.range_max_m, 0.0))
    assert (len(objs) == 1) is expected
    if expected:
        dist = math.hypot(objs[0].dx_m - p.mount_x_m, objs[0].dy_m - p.mount_y_m)
        assert dist == pytest.approx(range_fraction * p.range_max_m, abs=0.02)


@pytest.mark.parametrize("sensor", list(RadarSensor))
@pytest.mark.parametrize(
    ("offset_deg", "expected"),
    [(-5.0, True), (-0.2, True), (0.2, False), (5.0, False)],
)
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_radar_fov_boundary(
    sensor: RadarSensor, offset_deg: float, expected: bool, side: float
) -> None:
    """A tiny target just inside / outside each FOV edge (offset relative to the edge)."""
    p = radar(sensor)
    angle = side * (p.half_fov_rad + math.radians(offset_deg))
    objs = detect(p, tiny_target_at(p, 30.0, angle))
    assert (len(objs) == 1) is expected
    if expected:
        assert objs[0].sensor is sensor
        assert objs[0].object_id == 1


def test_reported_point_is_nearest_visible_point_and_velocity_is_relative() -> None:
    p = radar(RadarSensor.FRONT)
    target = Pose(40.0, 0.0, math.pi / 2)  # 40 m ahead, side-on: its right side x = 39.1 faces us
    objs = radar_detect(
        p, EGO_AT_ORIGIN, target, (10.0, 0.0), (0.0, 8.0), OPEN, np.random.default_rng(0)
    )
    assert len(objs) == 1
    o = objs[0]
    assert (o.dx_m, o.dy_m) == pytest.approx((39.1, 0.0))
    assert (o.vx_rel_mps, o.vy_rel_mps) == pytest.approx((-10.0, 8.0))


def test_relative_velocity_rotated_into_ego_frame() -> None:
    p = radar(RadarSensor.FRONT)
    ego = Pose(0.0, 0.0, math.pi / 2)  # heading +y
    target = Pose(0.0, 30.0, 0.0)  # ahead, moving +x (to the ego's right)
    objs = radar_detect(p, ego, target, (0.0, 5.0), (3.0, 0.0), OPEN, np.random.default_rng(0))
    assert len(objs) == 1
    assert objs[0].dx_m == pytest.approx(30.0 - 0.9 - 2.2)
    assert objs[0].dy_m == pytest.approx(0.0, abs=1e-9)
    assert (objs[0].vx_rel_mps, objs[0].vy_rel_mps) == pytest.approx((-5.0, -3.0))


def test_yaw_rate_term_for_stationary_target() -> None:
    p = radar(RadarSensor.FRONT)
    w = 0.2
    target = Pose(20.0 + 2.2, 0.0, 0.0)  # rear face 20 m ahead of the bumper
    objs = radar_detect(
        p, EGO_AT_ORIGIN, target, (0.0, 0.0), (0.0, 0.0), OPEN, np.random.default_rng(0),
        ego_yaw_rate_radps=w,
    )  # fmt: skip
    assert len(objs) == 1
    # a fixed point at r = 20 m + L/2 ahead of the rotation centre appears to move right
    assert objs[0].vy_rel_mps == pytest.approx(-w * (20.0 + 2.2))
    assert objs[0].vx_rel_mps == pytest.approx(0.0, abs=1e-12)


def test_multiple_targets_nearest_first_and_at_most_four() -> None:
    p = radar(RadarSensor.FRONT)
    targets = [Pose(10.0 * (k + 1) + 2.2, 0.3 * ((-1) ** k), 0.0) for k in range(6)][::-1]
    ids = [100 + k for k in range(6)]
    objs = radar_detect(
        p, EGO_AT_ORIGIN, targets, (0.0, 0.0), [(0.0, 0.0)] * 6, OPEN, np.random.default_rng(0),
        object_ids=ids,
    )  # fmt: skip
    assert len(objs) == 4
    assert [o.object_id for o in objs] == [105, 104, 103, 102]
    assert [o.dx_m for o in objs] == pytest.approx([10.0, 20.0, 30.0, 40.0])
    with pytest.raises(ValueError, match="target_velocities_mps"):
        radar_detect(
            p, EGO_AT_ORIGIN, targets, (0.0, 0.0), [(0.0, 0.0)], OPEN, np.random.default_rng(0)
        )


def test_radar_noise_statistics() -> None:
    p = default_radar_params(RadarSensor.FRONT)
    rng = np.random.default_rng(42)
    target = Pose(50.0 + 2.2, 0.0, 0.0)
    samples = np.array(
        [
            (o.dx_m, o.dy_m, o.vx_rel_mps, o.vy_rel_mps)
            for _ in range(4000)
            for o in radar_detect(p, EGO_AT_ORIGIN, target, (5.0, 0.0), (5.0, 0.0), OPEN, rng)
        ]
    )
    assert samples.shape == (4000, 4)
    assert samples.mean(axis=0) == pytest.approx([50.0, 0.0, 0.0, 0.0], abs=0.01)
    assert samples.std(axis=0) == pytest.approx(
        [p.sigma_pos_m, p.sigma_pos_m, p.sigma_vel_mps, p.sigma_vel_mps], rel=0.06
    )


def test_seeded_radar_is_reproducible() -> None:
    p = default_radar_params(RadarSensor.RIGHT)
    target = Pose(5.0, -20.0, math.pi / 2)
    a = detect(p, target, seed=7)
    b = detect(p, target, seed=7)
    assert a == b and len(a) == 1


# ---------------------------------------------------------------------------------------------
# Occlusion by the building: the RIGHT radar at the ego's front-right corner
# ---------------------------------------------------------------------------------------------
# Ego front-bumper centre at (x_front, 0), so the RIGHT radar sits at (x_front, -0.9). The
# 4.4 x 1.8 target drives along x = 0 (heading +y), centre at (0, y_target), front edge at
# y_target + 2.2. Building corner (-7, -3.5). Expected values by hand: a target point P is
# visible iff the sight line crosses x = -7 at y >= -3.5 (or the sensor is already past
# x = -7); the best candidate is the target's front-right corner (0.9, y_front):
#   y(x=-7) = -0.9 + (y_front + 0.9) * (-7 - x_front) / (0.9 - x_front).
OCCLUSION_TABLE = [
    # x_front, y_target, visible_obstructed, visible_open
    (-30.0, -30.0, False, True),  # y(-7) = -20.9
    (-30.0, -10.0, False, True),  # y(-7) = -6.04
    (-30.0, -7.0, False, True),  # y(-7) = -3.80
    (-30.0, -6.0, True, True),  # y(-7) = -3.06
    (-20.0, -7.4, False, True),  # y(-7) = -3.57 (front-right corner 7 cm hidden)
    (-20.0, -7.2, True, True),  # y(-7) = -3.45
    (-10.0, -20.0, False, True),  # y(-7) = -5.55
    (-10.0, -10.0, True, True),  # y(-7) = -2.80
    (-6.5, -40.0, True, True),  # past the building line: nothing in between
    (-6.5, -90.0, False, False),  # ... but 87 m away: beyond the 80 m SRR range
    (-30.0, 1.0, True, True),  # target already in the ego lane
]


@pytest.mark.parametrize(
    ("x_front", "y_target", "visible_obstructed", "visible_open"), OCCLUSION_TABLE
)
def test_occlusion_table_right_radar(
    x_front: float, y_target: float, visible_obstructed: bool, visible_open: bool
) -> None:
    p = radar(RadarSensor.RIGHT)
    ego = Pose(x_front - 2.2, 0.0, 0.0)
    target = Pose(0.0, y_target, math.pi / 2)
    for field, expected in ((OBSTRUCTED, visible_obstructed), (OPEN, visible_open)):
        objs = radar_detect(p, ego, target, (8.0, 0.0), (0.0, 8.0), field, np.random.default_rng(0))
        assert (len(objs) == 1) is expected, f"field={field.field}"


def test_partly_hidden_target_reports_its_nearest_visible_point() -> None:
    """Front-left corner hidden, front-right corner visible: the report is on the front edge."""
    p = radar(RadarSensor.RIGHT)
    ego = Pose(-20.0 - 2.2, 0.0, 0.0)
    target = Pose(0.0, -7.15, math.pi / 2)  # front edge y = -4.95
    open_point = radar_visible_point(p, ego, target, OPEN)
    hidden_point = radar_visible_point(p, ego, target, OBSTRUCTED)
    assert open_point == pytest.approx((-0.9, -4.95))  # the front-left corner
    assert hidden_point is not None
    x, y = hidden_point
    assert y == pytest.approx(-4.95)
    assert -0.9 < x < 0.9
    # exactly on the sight line through the building corner (-7, -3.5)
    sensor = (-20.0, -0.9)
    cross = (x - sensor[0]) * (-3.5 - sensor[1]) - (y - sensor[1]) * (-7.0 - sensor[0])
    assert cross == pytest.approx(0.0, abs=1e-9)
    # in the ego frame the report is ahead and to the right
    dx, dy = global_to_ego(hidden_point, ego)
    assert dx > 19.0 and dy < -4.0


def test_no_radar_sees_a_hidden_target() -> None:
    ego = Pose(-30.0 - 2.2, 0.0, 0.0)
    target = Pose(0.0, -30.0, math.pi / 2)
    for p in DEFAULT_RADARS:
        assert radar_visible_point(noiseless(p), ego, target, OBSTRUCTED) is None


def test_target_behind_sensor_is_not_seen_self_occlusion_of_target() -> None:
    p = radar(RadarSensor.FRONT)
    assert detect(p, Pose(-10.0, 0.0, 0.0)) == ()
    # a target straddling the boresight: reported point on its near (rear) face
    objs = detect(p, Pose(30.0, 0.0, 0.0))
    assert objs[0].dx_m == pytest.approx(30.0 - 2.2)


# ---------------------------------------------------------------------------------------------
# Wheel speeds, ESC speed, IMU
# ---------------------------------------------------------------------------------------------


def test_wheel_speeds_quantised_nonnegative_and_noisy() -> None:
    params = WheelSpeedParams()
    rng = np.random.default_rng(3)
    samples = np.array(
        [wheel_speeds_measure((10.0, 10.0, 9.0, 0.01), params, rng) for _ in range(3000)]
    )
    steps = samples / params.quantisation_mps
    assert np.allclose(steps, np.round(steps), atol=1e-6)
    assert (samples >= 0.0).all()
    assert (samples[:, 3] == 0.0).all()  # below the minimum detectable speed
    assert samples[:, 0].mean() == pytest.approx(10.0, abs=0.003)
    expected_std = math.sqrt(params.sigma_mps**2 + params.quantisation_mps**2 / 12.0)
    assert samples[:, 0].std() == pytest.approx(expected_std, rel=0.08)
    with pytest.raises(ValueError, match="4 entries"):
        wheel_speeds_measure((1.0, 2.0), params, rng)


@pytest.mark.parametrize(
    ("wheels", "braking", "expected"),
    [
        ((10.2, 10.2, 10.0, 10.0), False, 10.0),  # driven front wheels spin a bit: rear mean
        ((10.0, 10.0, 9.8, 10.2), False, 10.0),
        ((6.0, 7.5, 8.9, 8.1), True, 8.9),  # braking / ABS: select-high
        ((0.0, 0.0, 0.0, 0.0), True, 0.0),
    ],
)
def test_esc_vehicle_speed_rule(wheels: tuple[float, ...], braking: bool, expected: float) -> None:
    assert esc_vehicle_speed_mps(wheels, braking) == pytest.approx(expected)


def test_imu_bias_and_noise() -> None:
    params = ImuParams()
    rng = np.random.default_rng(5)
    m = np.array(
        [
            (r.long_accel_mps2, r.lat_accel_mps2, r.yaw_rate_radps)
            for r in (imu_measure(-6.0, 0.5, 0.01, params, rng) for _ in range(5000))
        ]
    )
    assert m.mean(axis=0) == pytest.approx(
        [-6.0 + params.bias_ax_mps2, 0.5 + params.bias_ay_mps2, 0.01 + params.bias_yaw_rate_radps],
        abs=3e-3,
    )
    assert m.std(axis=0) == pytest.approx(
        [params.sigma_ax_mps2, params.sigma_ay_mps2, params.sigma_yaw_rate_radps], rel=0.06
    )


# ---------------------------------------------------------------------------------------------
# GNSS
# ---------------------------------------------------------------------------------------------


def test_paper_gnss_terms() -> None:
    assert [(t.name, t.sigma_m, t.tau_s) for t in PAPER_GNSS_TERMS] == [
        ("receiver_clock", 5.0, 3.6),
        ("ephemeris", 3.0, 1.8),
        ("ionosphere", 5.0, 3.6),
        ("troposphere", 2.0, 1.8),
    ]
    p = GnssParams(mode=GnssMode.STANDALONE_PAPER)
    assert p.terms == PAPER_GNSS_TERMS
    assert p.receiver_noise_m == 0.1
    assert p.horizontal_accuracy_m == pytest.approx(math.sqrt(2.0 * (25 + 9 + 25 + 4 + 0.01)))


def test_gauss_markov_exact_discretisation() -> None:
    assert gauss_markov_step(2.0, 5.0, 3.6, 0.0, 1.0) == 2.0  # dt = 0 keeps the state
    phi = math.exp(-0.1 / 3.6)
    assert gauss_markov_step(2.0, 5.0, 3.6, 0.1, 0.5) == pytest.approx(
        phi * 2.0 + 5.0 * math.sqrt(1 - phi**2) * 0.5
    )


def test_gnss_standalone_error_statistics_long_run() -> None:
    """1 h at 10 Hz: stationary sigma of each GM term within 10 %, lag-tau correlation ~ 1/e."""
    params = GnssParams(mode=GnssMode.STANDALONE_PAPER)
    rng = np.random.default_rng(2024)
    state = gnss_initial_state(params, rng)
    dt = 0.1
    n_steps = 36_000
    pose = Pose(10.0, -5.0, 0.3)
    hist = np.empty((n_steps, len(params.terms), 2))
    pos_err = np.empty((n_steps, 2))
    for k in range(n_steps):
        state, fix = gnss_step(state, pose, (3.0, 1.0), k * dt, params, dt, rng)
        hist[k] = state.errors_m
        pos_err[k] = (fix.x_m - pose.x_m, fix.y_m - pose.y_m)
    for i, term in enumerate(params.terms):
        for axis in range(2):
            x = hist[:, i, axis]
            assert x.std() == pytest.approx(term.sigma_m, rel=0.10), f"{term.name} axis {axis}"
            lag = round(term.tau_s / dt)
            rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
            assert rho == pytest.approx(math.exp(-1.0), abs=0.08), term.name
    total = math.sqrt(sum(t.sigma_m**2 for t in params.terms) + params.receiver_noise_m**2)
    assert pos_err.std(axis=0) == pytest.approx([total, total], rel=0.10)
    # the error terms are independent: x and y of the clock term uncorrelated
    assert abs(np.corrcoef(hist[:, 0, 0], hist[:, 0, 1])[0, 1]) < 0.1


def test_gnss_initial_state_is_stationary() -> None:
    params = GnssParams(mode=GnssMode.STANDALONE_PAPER)
    rng = np.random.default_rng(11)
    draws = np.array([gnss_initial_state(params, rng).errors_m for _ in range(4000)])
    for i, term in enumerate(params.terms):
        assert draws[:, i, :].std() == pytest.approx(term.sigma_m, rel=0.05)
        assert abs(draws[:, i, :].mean()) < 0.1 * term.sigma_m


def test_gnss_rtk_errors_below_half_metre_and_fix_fields() -> None:
    params = GnssParams(mode=GnssMode.RTK)
    rng = np.random.default_rng(9)
    state = gnss_initial_state(params, rng)
    assert state == GnssState()
    pose = Pose(-30.0, 0.0, 0.0)
    worst = 0.0
    speeds = []
    for k in range(20_000):
        state, fix = gnss_step(state, pose, (12.0, 0.0), k * 0.1, params, 0.1, rng)
        worst = max(worst, math.hypot(fix.x_m - pose.x_m, fix.y_m - pose.y_m))
        speeds.append(fix.speed_mps)
    assert worst < 0.5
    assert worst > 0.2  # the error model is not trivially zero
    assert fix.fix_type is FixType.RTK_FIXED
    assert fix.heading_valid
    assert fix.time_s == pytest.approx(1999.9)
    assert np.mean(speeds) == pytest.approx(12.0, abs=0.005)
    assert np.std(speeds) == pytest.approx(params.velocity_noise_mps, rel=0.05)


def test_gnss_heading_of_motion() -> None:
    params = GnssParams(mode=GnssMode.RTK, velocity_noise_mps=0.0)
    rng = np.random.default_rng(0)
    _, fix = gnss_step(GnssState(), Pose(0.0, 0.0, 0.0), (0.0, -8.0), 0.0, params, 0.1, rng)
    assert fix.heading_rad == pytest.approx(1.5 * math.pi)  # DBC range [0, 2 pi)
    assert fix.speed_mps == pytest.approx(8.0)
    _, still = gnss_step(GnssState(), Pose(0.0, 0.0, 0.0), (0.1, 0.0), 0.0, params, 0.1, rng)
    assert not still.heading_valid


def test_gnss_validation() -> None:
    with pytest.raises(ValueError, match="mode"):
        GnssParams(mode="dgps")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rtk_max_error_m"):
        GnssParams(rtk_max_error_m=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        gnss_step(
            GnssState(), Pose(0, 0, 0), (0, 0), 0.0, GnssParams(), -0.1, np.random.default_rng(0)
        )


# ---------------------------------------------------------------------------------------------
# 5G link
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("latency_s", [0.0, 0.010, 0.050, 0.200])
def test_link_latency(latency_s: float) -> None:
    params = Link5GParams(latency_s=latency_s)
    rng = np.random.default_rng(0)
    state: Link5GState[str] = link_send(Link5GState(), 1.0, "msg", params, rng)
    if latency_s > 0.0:
        state, out = link_deliver(state, 1.0 + latency_s - 1e-6)
        assert out == ()
    state, out = link_deliver(state, 1.0 + latency_s + 1e-9)
    assert out == ("msg",)
    assert state.in_flight == ()
    assert link_deliver(state, 10.0)[1] == ()


def test_link_loss_probability() -> None:
    params = Link5GParams(latency_s=0.01, loss_probability=0.3)
    rng = np.random.default_rng(1)
    state: Link5GState[int] = Link5GState()
    received: list[int] = []
    for k in range(10_000):
        t = k * 0.001
        state = link_send(state, t, k, params, rng)
        state, out = link_deliver(state, t)
        received.extend(out)
    state, out = link_deliver(state, 100.0)
    received.extend(out)
    assert len(received) / 10_000 == pytest.approx(0.7, abs=0.015)
    assert received == sorted(received)
    assert link_deliver(Link5GState(), 0.0)[1] == ()
    lossless = link_send(Link5GState(), 0.0, 1, Link5GParams(loss_probability=1.0), rng)
    assert lossless.in_flight == ()


def test_link_jitter_preserves_order_and_mean_latency() -> None:
    params = Link5GParams(latency_s=0.020, jitter_s=0.015)
    rng = np.random.default_rng(2)
    state: Link5GState[float] = Link5GState()
    delays: list[float] = []
    sent_at = {}
    for k in range(5000):
        t = k * 0.01
        state = link_send(state, t, float(k), params, rng)
        sent_at[float(k)] = t
        state, out = link_deliver(state, t)
        delays.extend(t - sent_at[m] for m in out)
        assert list(out) == sorted(out)
    state, out = link_deliver(state, 1e9)
    order_ok = all(a < b for a, b in zip(list(sent_at)[:-1], list(sent_at)[1:], strict=True))
    assert order_ok
    # delivery was checked at 10 ms ticks, so observed delays are quantised upwards
    assert 0.020 <= float(np.mean(delays)) <= 0.040
    assert min(delays) >= 0.0


def test_link_never_overtakes() -> None:
    params = Link5GParams(latency_s=0.05, jitter_s=0.05)
    rng = np.random.default_rng(4)
    state: Link5GState[int] = Link5GState()
    for k in range(200):
        state = link_send(state, k * 0.001, k, params, rng)
    times = [m[0] for m in state.in_flight]
    assert times == sorted(times)
    _, out = link_deliver(state, 10.0)
    assert list(out) == list(range(len(out)))


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"latency_s": -0.001}, "latency_s"),
        ({"jitter_s": math.nan}, "jitter_s"),
        ({"loss_probability": 1.1}, "loss_probability"),
    ],
)
def test_link_params_validation(changes: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Link5GParams(**changes)


# ---------------------------------------------------------------------------------------------
# V2V message, friction map, Cyber Tyre
# ---------------------------------------------------------------------------------------------


def test_v2v_message_from_fix_and_age_through_the_link() -> None:
    rng = np.random.default_rng(0)
    params = GnssParams(mode=GnssMode.RTK)
    _, fix = gnss_step(
        GnssState(), Pose(0.0, -30.0, math.pi / 2), (0.0, 8.0), 2.0, params, 0.1, rng
    )
    msg = v2v_message(7, fix)
    assert msg.vehicle_id == 7
    assert msg.generation_time_s == 2.0
    assert (msg.x_m, msg.y_m) == (fix.x_m, fix.y_m)
    assert msg.speed_mps == fix.speed_mps and msg.heading_rad == fix.heading_rad
    state = link_send(Link5GState(), 2.0, msg, Link5GParams(latency_s=0.030), rng)
    _, out = link_deliver(state, 2.04)
    assert message_age_s(out[0], 2.04) == pytest.approx(0.04)


def test_friction_map_entries() -> None:
    params = FrictionMapParams(mu_map=1.0, confidence=0.8, age_at_start_s=60.0, segment_ids=(3, 4))
    entries = friction_map_entries(params, 2.5)
    assert [e.segment_id for e in entries] == [3, 4]
    assert all(e.mu_potential == 1.0 and e.confidence == 0.8 for e in entries)
    assert entries[0].age_s == pytest.approx(62.5)
    with pytest.raises(ValueError, match="mu_map"):
        FrictionMapParams(mu_map=2.0)
    with pytest.raises(ValueError, match="confidence"):
        FrictionMapParams(confidence=-0.1)


def test_cyber_tyre_noise_and_status() -> None:
    params = CyberTyreParams()
    rng = np.random.default_rng(8)
    fz = (4500.0, 4500.0, 3000.0, 3000.0)
    fx = (-3000.0, -3000.0, -1500.0, -1500.0)
    m = np.array(
        [
            [(w.vertical_load_n, w.long_force_n) for w in cyber_tyre_measure(fz, fx, params, rng)]
            for _ in range(4000)
        ]
    )
    assert m[:, 0, 0].mean() == pytest.approx(4500.0, rel=0.003)
    assert m[:, 0, 0].std() == pytest.approx(math.hypot(0.02 * 4500.0, 20.0), rel=0.06)
    assert m[:, 2, 1].std() == pytest.approx(math.hypot(0.03 * 1500.0, 30.0), rel=0.06)
    broken = dataclasses.replace(
        params, status=(TyreStatus.OK, TyreStatus.NOT_AVAILABLE, TyreStatus.OK, TyreStatus.FAULT)
    )
    out = cyber_tyre_measure(fz, fx, broken, rng)
    assert [w.status for w in out] == list(broken.status)
    assert out[1].vertical_load_n == 0.0 and out[3].long_force_n == 0.0
    assert out[0].vertical_load_n > 0.0
    light = cyber_tyre_measure((0.0,) * 4, (0.0,) * 4, params, rng)
    assert all(w.vertical_load_n >= 0.0 for w in light)


def _two_receivers(seconds: float, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Absolute errors of an ego and a target receiver 50 m apart, sharing the area's draws."""
    params = GnssParams(mode=GnssMode.STANDALONE)
    rng_a, rng_b, rng_c = (np.random.default_rng(seed + i) for i in range(3))
    common = common_draws(params, rng_c)
    a = gnss_initial_state(params, rng_a, common)
    b = gnss_initial_state(params, rng_b, common)
    ego, tgt = Pose(0.0, 0.0, 0.0), Pose(50.0, 20.0, 1.5)
    err_a, err_b = [], []
    for k in range(round(seconds / 0.1)):
        common = common_draws(params, rng_c)
        dt = 0.0 if k == 0 else 0.1
        a, fa = gnss_step(a, ego, (10.0, 0.0), k * 0.1, params, dt, rng_a, common)
        b, fb = gnss_step(b, tgt, (0.0, 10.0), k * 0.1, params, dt, rng_b, common)
        err_a.append((fa.x_m - ego.x_m, fa.y_m - ego.y_m))
        err_b.append((fb.x_m - tgt.x_m, fb.y_m - tgt.y_m))
    return np.array(err_a), np.array(err_b)


def test_correlated_standalone_is_a_slow_bias_common_to_both_receivers() -> None:
    """Issue 17, finding 5: the paper's terms read as milliseconds made each fix jump ~2 m per
    axis; physically they change over minutes and are shared by nearby receivers, so a 15 s run
    sees a near-constant bias of metres, and the ego-target geometry is good to about a metre."""
    err_a, err_b = _two_receivers(15.0)
    paper = GnssParams(mode=GnssMode.STANDALONE_PAPER)
    assert GnssParams(mode=GnssMode.STANDALONE).terms == CORRELATED_GNSS_TERMS
    step = np.abs(np.diff(err_a, axis=0))
    assert float(np.percentile(step, 95)) < 0.5  # fix to fix (was ~2 m)
    relative = err_a - err_b
    assert float(np.sqrt((relative**2).mean())) < 1.2  # common errors cancel
    assert float(np.sqrt((err_a**2).mean())) > 1.5  # while the absolute fix is metres off
    assert GnssParams(mode=GnssMode.STANDALONE).horizontal_accuracy_m < paper.horizontal_accuracy_m


def test_common_terms_are_identical_across_receivers_and_individual_ones_are_not() -> None:
    params = GnssParams(mode=GnssMode.STANDALONE)
    common = common_draws(params, np.random.default_rng(1))
    a = gnss_initial_state(params, np.random.default_rng(2), common)
    b = gnss_initial_state(params, np.random.default_rng(3), common)
    for i, term in enumerate(params.terms):
        assert (a.errors_m[i] == b.errors_m[i]) == term.common, term.name
    paper = GnssParams(mode=GnssMode.STANDALONE_PAPER)
    assert common_draws(paper, np.random.default_rng(1)) is None
    with pytest.raises(ValueError, match="common draws"):
        gnss_initial_state(params, np.random.default_rng(2), [0.0])
