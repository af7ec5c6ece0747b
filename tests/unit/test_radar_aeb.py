"""Commercial radar AEB: TTC 1.5 s trigger, v_a / v_b stages, 300 ms Level A, HOLD, release."""

from __future__ import annotations

import pytest

from aeb_hil.dbc.enums import AebStage, AebState, AebTrigger
from aeb_hil.ecu_emulator.logic.radar_aeb import (
    RadarAebParams,
    StagedInputs,
    StagedState,
    radar_trigger,
    staged_level,
    step_radar_aeb,
    step_staged,
)

KMH = 1.0 / 3.6
P = RadarAebParams()
DT = 0.01
EPS = 1e-9
A, B, C = P.level_a_mps2, P.level_b_mps2, P.level_c_mps2


def test_calibrated_levels_keep_the_paper_order_and_speeds() -> None:
    # paper's scheme: Level A < Level B < Level C; v_b = 20, v_a = 40 km/h (figure proportions)
    assert 0.0 < A < B < C <= 10.0
    assert (P.speed_b_mps, P.speed_a_mps) == (pytest.approx(20 * KMH), pytest.approx(40 * KMH))


@pytest.mark.parametrize(
    ("v", "t", "stage", "decel"),
    [
        (5 * KMH, 0.0, AebStage.LEVEL_C, C),
        (20 * KMH, 0.0, AebStage.LEVEL_C, C),  # v = v_b → C (inclusive)
        (20 * KMH + EPS, 0.0, AebStage.LEVEL_A, A),  # just above v_b → stage B, Level A
        (20 * KMH + EPS, 0.299, AebStage.LEVEL_A, A),
        (20 * KMH + EPS, 0.3, AebStage.LEVEL_B, B),  # after 300 ms → Level B
        (40 * KMH, 0.0, AebStage.LEVEL_A, A),  # v = v_a still stage B
        (40 * KMH, 0.3, AebStage.LEVEL_B, B),
        (40 * KMH + EPS, 0.0, AebStage.LEVEL_A, A),  # stage A
        (40 * KMH + EPS, 5.0, AebStage.LEVEL_A, A),  # stage A stays Level A
        (60 * KMH, 5.0, AebStage.LEVEL_A, A),
    ],
)
def test_staged_levels_at_the_boundaries(v: float, t: float, stage: AebStage, decel: float) -> None:
    assert staged_level(v, t, P) == (stage, decel)


@pytest.mark.parametrize(
    ("ttc", "brake", "warn"),
    [
        (1.5, False, True),  # strict at 1.5 s
        (1.5 - 1e-9, True, True),
        (0.0, True, True),
        (2.5, False, False),
        (2.5 - 1e-9, False, True),
        (None, False, False),
        (float("nan"), False, False),
    ],
)
def test_ttc_trigger_threshold(ttc: float | None, brake: bool, warn: bool) -> None:
    assert radar_trigger(ttc, P) == (brake, warn)


def _run(
    speeds: list[float], ttcs: list[float | None], params: RadarAebParams = P
) -> list[tuple[AebState, AebStage, float]]:
    state = StagedState()
    out = []
    for v, ttc in zip(speeds, ttcs, strict=True):
        state, o = step_radar_aeb(state, True, v, ttc, params, DT)
        out.append((o.mode, o.stage, o.decel_request_mps2))
    return out


def test_stage_b_holds_level_a_for_300_ms_then_level_b() -> None:
    n = 50
    res = _run([30 * KMH] * n, [1.0] * n)
    stages = [s for _, s, _ in res]
    assert stages[:30] == [AebStage.LEVEL_A] * 30  # 30 ticks x 10 ms = 300 ms
    assert stages[30:] == [AebStage.LEVEL_B] * (n - 30)
    assert all(m == AebState.BRAKING for m, _, _ in res)


def test_stage_from_start_speed_is_kept_while_slowing_when_configured() -> None:
    params = RadarAebParams(stage_from_start_speed=True)
    speeds = [45 * KMH] * 5 + [30 * KMH] * 40 + [15 * KMH] * 10
    res = _run(speeds, [1.0] + [None] * (len(speeds) - 1), params)
    assert {s for _, s, _ in res} == {AebStage.LEVEL_A}  # started in stage A


def test_stage_reevaluated_from_current_speed_by_default() -> None:
    """Calibrated reading: the request steps A → B → C as the ego slows ("stepped scheme")."""
    assert not P.stage_from_start_speed
    speeds = [45 * KMH] * 5 + [30 * KMH] * 40 + [15 * KMH] * 10
    res = _run(speeds, [1.0] + [None] * (len(speeds) - 1))
    stages = [s for _, s, _ in res]
    assert stages[0] == AebStage.LEVEL_A
    assert stages[44] == AebStage.LEVEL_B  # stage B after 300 ms of braking
    assert stages[-1] == AebStage.LEVEL_C


def test_braking_continues_when_ttc_is_lost_and_ends_in_hold() -> None:
    speeds = [50 * KMH, 40 * KMH, 20 * KMH, 5 * KMH, 0.1, 0.0]
    res = _run(speeds, [1.2, None, None, None, None, None])
    assert [m for m, _, _ in res[:4]] == [AebState.BRAKING] * 4
    assert res[4][0] == AebState.HOLD and res[4][2] == 0.0  # v < 0.2 m/s → HOLD, request 0
    assert res[5][0] == AebState.HOLD


def test_hold_lasts_the_hold_time_then_standby() -> None:
    state = StagedState()
    state, o = step_radar_aeb(state, True, 10.0, 1.0, P, DT)
    assert o.mode == AebState.BRAKING and o.throttle_cut
    state, o = step_radar_aeb(state, True, 0.0, None, P, DT)
    assert o.mode == AebState.HOLD and o.throttle_cut and o.decel_request_mps2 == 0.0
    modes = []
    for _ in range(250):
        state, o = step_radar_aeb(state, True, 0.0, None, P, DT)
        modes.append(o.mode)
    n_hold = modes.index(AebState.STANDBY)
    assert n_hold == pytest.approx(P.hold_time_s / DT - 1, abs=1)  # ~2 s of HOLD in total
    assert modes[n_hold:] == [AebState.STANDBY] * (len(modes) - n_hold)


def test_stale_inputs_release_braking_immediately() -> None:
    state = StagedState()
    state, o = step_radar_aeb(state, True, 12.0, 1.0, P, DT)
    assert o.decel_request_mps2 > 0.0
    state, o = step_radar_aeb(state, False, 12.0, 1.0, P, DT)
    assert o.mode == AebState.FAULT and o.decel_request_mps2 == 0.0 and not o.throttle_cut
    assert state == StagedState()
    # recovery: good inputs, a new trigger brakes again from scratch
    state, o = step_radar_aeb(state, True, 12.0, 1.0, P, DT)
    assert o.mode == AebState.BRAKING and state.brake_time_s == 0.0


def test_warning_before_braking() -> None:
    state, o = step_radar_aeb(StagedState(), True, 12.0, 2.0, P, DT)
    assert o.mode == AebState.WARNING and o.warning and o.decel_request_mps2 == 0.0
    state, o = step_radar_aeb(state, True, 12.0, 3.0, P, DT)
    assert o.mode == AebState.STANDBY and not o.warning


def test_generic_trigger_is_reported() -> None:
    inp = StagedInputs(True, 12.0, AebTrigger.BRAKING_DISTANCE, False)
    _, o = step_staged(StagedState(), inp, P, DT)
    assert o.trigger == AebTrigger.BRAKING_DISTANCE and o.mode == AebState.BRAKING


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"ttc_brake_s": 0.0}, "ttc_brake_s"),
        ({"level_a_mps2": 16.0}, "level_a_mps2"),
        ({"speed_a_mps": 1.0}, "speed_a_mps"),
        ({"ttc_warning_s": 1.0}, "ttc_warning_s"),
        ({"hold_pedal_cmd": 1.5}, "hold_pedal_cmd"),
        ({"hold_time_s": -1.0}, "hold_time_s"),
    ],
)
def test_params_validation(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RadarAebParams(**kwargs)  # type: ignore[arg-type]


# --- issue 17: the speed band only moves towards lower speeds within one braking -----------
def _braking_request(speeds_kmh: list[float]) -> list[float]:
    """The deceleration request at each cycle of one braking with the given speed readings."""
    state, out = step_staged(
        StagedState(),
        StagedInputs(True, speeds_kmh[0] * KMH, AebTrigger.TTC_RADAR, True),
        P,
        DT,
    )
    requests = [out.decel_request_mps2]
    for v in speeds_kmh[1:]:
        state, out = step_staged(state, StagedInputs(True, v * KMH, AebTrigger.NONE, True), P, DT)
        requests.append(out.decel_request_mps2)
    return requests


@pytest.mark.parametrize(
    ("speeds_kmh", "expected"),
    [
        # the reading dips under v_b (20 km/h) and comes back: Level C stays
        ([30.0] * 31 + [19.5, 26.8, 25.0], [A] * 30 + [B, C, C, C]),
        # under ABS the reading wobbles about v_a (40 km/h): Level B stays once it began
        ([45.0, 45.0] + [39.0] * 30 + [41.0, 39.5, 42.0], [A] * 30 + [B] * 5),
    ],
    ids=["dip-under-v_b", "wobble-about-v_a"],
)
def test_a_speed_reading_that_rises_does_not_drop_the_stage(
    speeds_kmh: list[float], expected: list[float]
) -> None:
    assert _braking_request(speeds_kmh) == expected


def test_a_new_braking_starts_from_the_speed_again() -> None:
    state, _ = step_staged(
        StagedState(), StagedInputs(True, 15 * KMH, AebTrigger.TTC_RADAR, True), P, DT
    )
    assert state.band is not None  # braking in the low band ...
    state, _ = step_staged(state, StagedInputs(True, 0.0, AebTrigger.NONE, False), P, DT)
    while state.mode == AebState.HOLD:
        state, _ = step_staged(state, StagedInputs(True, 0.0, AebTrigger.NONE, False), P, DT)
    # ... a later braking at 50 km/h is Level A of the high band, not Level C
    _, out = step_staged(state, StagedInputs(True, 50 * KMH, AebTrigger.TTC_RADAR, True), P, DT)
    assert (out.stage, out.decel_request_mps2) == (AebStage.LEVEL_A, A)
