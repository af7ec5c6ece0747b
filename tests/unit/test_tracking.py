"""Radar object confirmation: real targets confirm after two updates, noise never does."""

from __future__ import annotations

import numpy as np
import pytest

from aeb_hil.dbc.enums import RadarSensor
from aeb_hil.ecu_emulator.logic.tracking import (
    Observation,
    TrackerParams,
    TrackerState,
    update_tracks,
)

P = TrackerParams()


def obs(
    t: float, dx: float = 30.0, dy: float = -10.0, vx: float = -10.0, vy: float = 5.0, oid: int = 1
) -> Observation:
    return Observation(RadarSensor.RIGHT, oid, t, dx, dy, vx, vy)


def moving(t: float) -> Observation:
    return obs(t, 30.0 - 10.0 * t, -10.0 + 5.0 * t)


def test_a_real_target_is_confirmed_on_its_second_consistent_update() -> None:
    state, confirmed = update_tracks(TrackerState(), [moving(0.0)], 0.0, P)
    assert confirmed == ()
    state, confirmed = update_tracks(state, [moving(0.05)], 0.05, P)
    assert confirmed == (moving(0.05),)
    state, confirmed = update_tracks(state, [moving(0.10)], 0.10, P)
    assert confirmed == (moving(0.10),)


def test_the_same_frame_twice_does_not_confirm() -> None:
    state, _ = update_tracks(TrackerState(), [moving(0.0)], 0.0, P)
    state, confirmed = update_tracks(state, [moving(0.0)], 0.01, P)
    assert confirmed == ()


@pytest.mark.parametrize(
    ("field", "jump"),
    [("dx", 5.5), ("dy", -5.5), ("vx", 4.5), ("vy", -4.5)],
)
def test_inconsistent_second_update_does_not_confirm(field: str, jump: float) -> None:
    second = moving(0.05)
    kwargs = {
        "dx": second.dx_m,
        "dy": second.dy_m,
        "vx": second.vx_rel_mps,
        "vy": second.vy_rel_mps,
    }
    kwargs[field] += jump
    state, _ = update_tracks(TrackerState(), [moving(0.0)], 0.0, P)
    _, confirmed = update_tracks(state, [obs(0.05, **kwargs)], 0.05, P)
    assert confirmed == ()


def test_an_outlier_does_not_break_a_confirmed_track() -> None:
    state = TrackerState()
    for t in (0.0, 0.05, 0.10):
        state, _ = update_tracks(state, [moving(t)], t, P)
    state, confirmed = update_tracks(state, [obs(0.15, dx=200.0)], 0.15, P)
    assert confirmed == (moving(0.10),) and state.outliers == 1
    state, confirmed = update_tracks(state, [moving(0.20)], 0.20, P)
    assert confirmed == (moving(0.20),)


def test_a_track_ages_out() -> None:
    state = TrackerState()
    for t in (0.0, 0.05):
        state, _ = update_tracks(state, [moving(t)], t, P)
    state, confirmed = update_tracks(state, [], 0.05 + P.max_age_s + 0.01, P)
    assert confirmed == () and state.tracks == ()


def test_visible_point_jump_of_a_car_length_is_still_consistent() -> None:
    state, _ = update_tracks(TrackerState(), [moving(0.0)], 0.0, P)
    jumped = moving(0.05)
    _, confirmed = update_tracks(state, [obs(0.05, jumped.dx_m + 4.4, jumped.dy_m)], 0.05, P)
    assert len(confirmed) == 1


def test_random_frames_almost_never_confirm() -> None:
    rng = np.random.default_rng(5)
    state = TrackerState()
    confirmations = 0
    for k in range(20_000):
        t = 0.05 * k
        o = Observation(
            RadarSensor(int(rng.integers(0, 3))),
            int(rng.integers(0, 32)),
            t,
            float(rng.uniform(-50, 250)),
            float(rng.uniform(-102, 102)),
            float(rng.uniform(-102, 102)),
            float(rng.uniform(-102, 102)),
        )
        state, confirmed = update_tracks(state, [o], t, P)
        confirmations += len(confirmed)
    assert confirmations == 0


def test_params_validated() -> None:
    with pytest.raises(ValueError, match="confirm_updates"):
        TrackerParams(confirm_updates=0)
    with pytest.raises(ValueError, match="max_age_s"):
        TrackerParams(max_age_s=0.0)
