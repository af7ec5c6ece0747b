"""PI acceleration controller (eq. 5.30-5.321): step tracking on a model plant, saturation and
anti-windup, reset, fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from aeb_hil.ecu_emulator.logic.controller import ControllerParams, PiState, pi_step

G = 9.81
PAPER_FORM = ControllerParams(
    p_gain=0.1,
    i_gain=1.0,
    feedforward=False,
    reference_dead_time_s=0.0,
    reference_time_constant_s=0.0,
)


@dataclass
class BrakePlant:
    """Pedal → deceleration: dead time, first-order lag, gain, friction saturation (1 kHz)."""

    gain_mps2: float = 12.0
    dead_time_s: float = 0.04
    lag_s: float = 0.08
    mu: float = 0.85
    dt_s: float = 0.001
    decel_mps2: float = 0.0
    _line: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._line = [0.0] * round(self.dead_time_s / self.dt_s)

    def advance(self, pedal: float, duration_s: float) -> None:
        for _ in range(round(duration_s / self.dt_s)):
            self._line.append(pedal)
            u = self._line.pop(0)
            target = min(self.gain_mps2 * u, self.mu * G)
            self.decel_mps2 += (target - self.decel_mps2) * (
                1.0 - math.exp(-self.dt_s / self.lag_s)
            )


def _track(
    plant: BrakePlant,
    desired: list[float],
    params: ControllerParams = ControllerParams(),  # noqa: B008 - frozen, immutable
) -> tuple[list[float], list[float], list[PiState]]:
    state = PiState()
    decels, pedals, states = [], [], []
    for d in desired:
        state, pedal = pi_step(state, d, plant.decel_mps2, params)
        plant.advance(pedal, params.ts_s)
        decels.append(plant.decel_mps2)
        pedals.append(pedal)
        states.append(state)
    return decels, pedals, states


def _settling_time_s(decels: list[float], target: float, ts: float, band: float = 0.05) -> float:
    for i in range(len(decels)):
        if all(abs(a - target) <= band * target for a in decels[i:]):
            return (i + 1) * ts
    return math.inf


@pytest.mark.parametrize(
    ("gain", "lag"),
    [(12.0, 0.08), (10.0, 0.08), (14.0, 0.08), (12.0, 0.1)],
)
def test_step_8_mps2_tracked_within_300_ms_without_overshoot(gain: float, lag: float) -> None:
    plant = BrakePlant(gain_mps2=gain, lag_s=lag, mu=1.2)  # friction not limiting
    decels, pedals, _ = _track(plant, [8.0] * 150)
    assert _settling_time_s(decels, 8.0, 0.01) <= 0.30  # within ±5 % from 300 ms on
    assert max(decels) <= 1.10 * 8.0  # overshoot below 10 %
    assert all(0.0 <= p <= 1.0 for p in pedals)


def test_step_on_the_nominal_plant_at_mu_085() -> None:
    decels, _, _ = _track(BrakePlant(), [8.0] * 150)  # μ·g = 8.34, just above the step
    assert _settling_time_s(decels, 8.0, 0.01) <= 0.30
    assert decels[-1] == pytest.approx(8.0, abs=0.05)


def test_integral_is_clamped_and_frozen_while_output_saturates() -> None:
    # Request 14 m/s² on a plant that can only give 12 (gain 12 at full pedal): output saturated.
    plant = BrakePlant(mu=1.5)
    _, pedals, states = _track(plant, [14.0] * 200)
    assert pedals[-1] == 1.0
    p = ControllerParams()
    integrals = [s.integral for s in states]
    assert all(p.integral_min <= i <= p.integral_max for i in integrals)
    saturated_from = pedals.index(1.0)
    # conditional integration: once saturated with positive error the integral does not move
    assert len(set(integrals[saturated_from + 1 :])) == 1


def test_anti_windup_recovers_quickly_after_saturation() -> None:
    plant = BrakePlant(mu=1.5)
    desired = [14.0] * 200 + [4.0] * 60
    decels, _, states = _track(plant, desired)
    after = decels[200:]
    # Nothing wound up: the integral is where it was when the saturation began.
    assert abs(states[199].integral) <= 0.05
    # Recovery is limited by the brake itself (dead time + lag from 12 down to 4 m/s²):
    # 40 ms + 80 ms·ln(8 / 0.2) ≈ 0.34 s to the ±5 % band.
    assert _settling_time_s(after, 4.0, 0.01) <= 0.40


def test_friction_limited_plant_keeps_pedal_bounded() -> None:
    plant = BrakePlant(mu=0.4)  # Type A low-μ case: 5 m/s² requested, 3.92 available
    decels, pedals, states = _track(plant, [5.0] * 300)
    assert decels[-1] == pytest.approx(0.4 * G, abs=0.01)
    assert all(0.0 <= p <= 1.0 for p in pedals)
    assert states[-1].integral <= ControllerParams().integral_max


def test_paper_form_single_step_by_hand() -> None:
    # Δa = 5 − 1 = 4; I = 0 + 1.0·0.01·4 = 0.04; u = 0.1·4 + 0.04 = 0.44 (eq. 5.30)
    state, pedal = pi_step(PiState(), 5.0, 1.0, PAPER_FORM)
    assert state.integral == pytest.approx(0.04)
    assert pedal == pytest.approx(0.44)
    state, pedal = pi_step(state, 5.0, 1.0, PAPER_FORM)
    assert state.integral == pytest.approx(0.08) and pedal == pytest.approx(0.48)


@pytest.mark.parametrize(
    ("desired", "measured", "expected"),
    [(50.0, 0.0, 1.0), (5.0, 30.0, 0.0)],  # outer saturation at both ends
)
def test_output_saturation(desired: float, measured: float, expected: float) -> None:
    _, pedal = pi_step(PiState(), desired, measured, PAPER_FORM)
    assert pedal == expected


def test_reset_when_no_request_and_feedforward_fallback() -> None:
    state, pedal = pi_step(PiState(integral=0.3), 0.0, 2.0, ControllerParams())
    assert state == PiState() and pedal == 0.0
    state, pedal = pi_step(PiState(integral=0.1), 6.0, None, ControllerParams())
    assert pedal == pytest.approx(0.5)  # 6 / 12, feed-forward only
    assert state.integral == 0.1  # held


@pytest.mark.parametrize(
    ("kwargs", "field_name"),
    [
        ({"ts_s": 0.0}, "ts_s"),
        ({"p_gain": -1.0}, "p_gain"),
        ({"integral_min": 2.0}, "integral_min"),
        ({"output_max": 1.5}, "output"),
        ({"reference_dead_time_s": -0.1}, "reference_dead_time_s"),
    ],
)
def test_params_validation(kwargs: dict[str, float], field_name: str) -> None:
    with pytest.raises(ValueError, match=field_name):
        ControllerParams(**kwargs)  # type: ignore[arg-type]
