"""Commercial radar AEB: TTC trigger and velocity-staged braking state machine.

Paper, "Current System Architecture": the deceleration request is issued once TTC < 1.5 s;
the requested deceleration depends on the ego speed (figure "Scheme of Commercial AEB Logic"):

* ``v <= v_b``          → Level C,
* ``v_b < v <= v_a``    → Level A for 300 ms, then Level B,
* ``v_a < v <= v_max``  → Level A.

The paper withholds the levels and ``v_a``, ``v_b``. ``v_b`` = 20 km/h and ``v_a`` = 40 km/h are
read from the scheme figure's proportions (axis 0 … v_max = 60 km/h at x = -5 … 5.5: v_b at -1.5,
v_a at 2); the levels are calibrated against the paper's result maps (tools/calibrate.py,
docs/calibration.md): Level A = 3.5, Level B = 8.0, Level C = 10.0 m/s² (the figure's order
A < B < C; Level A is bounded below by the open-field map, ego 60 km/h with a 10-20 km/h
target, and above by the obstructed map; B and C by the obstructed rows 25-40 and 5-20 km/h).

Design choices (documented deviations / additions to the paper):

* The stage is chosen from the speed when braking starts (``stage_from_start_speed=True``);
  with ``False`` it is re-evaluated from the current speed each cycle (the 300 ms Level A of
  stage B is then counted from the start of braking).
* A speed above ``v_max`` (not reachable through the activation criteria) is treated as stage A.
* Once braking has started it continues until standstill even if the TTC is lost (typical
  production behaviour: the target may leave the radar field of view or the TTC condition may
  drop because the ego slowed down), EXCEPT when the function's inputs become unavailable
  (stale/faulty): then the request is released at once (no braking on stale data), and EXCEPT
  when the threat itself is gone: no confirmed object still moving across the ego's path for
  ``release_after_s`` (the radar stopped reporting it: a ghost, a forged object). Then the
  request is released and the function returns to STANDBY (issue 13: two forged radar frames
  used to stop the car from 50 km/h).
* At standstill (``v < standstill_speed_mps``) the request ends → HOLD: deceleration request 0,
  a standstill-hold brake pedal ``hold_pedal_cmd`` for ``hold_time_s``, throttle cut latched
  during BRAKING and HOLD. After the hold time the function returns to STANDBY.
* A warning is requested ahead of braking when TTC < ``ttc_warning_s`` = 2.5 s (assumption; the
  paper shows a "Radar Warning Request" but no threshold), and throughout braking.

The same state machine (:func:`step_staged`) serves the connected Type A function, fed with
other triggers (Type A keeps the radar logic's parameters unchanged, as in the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aeb_hil.dbc.enums import AebStage, AebState, AebTrigger
from aeb_hil.units import MPS_PER_KPH as KMH_TO_MPS

#: Float tolerance on stage timers (accumulated dt), so 30 x 10 ms counts as 300 ms.
_TIME_EPS_S = 1e-9


@dataclass(frozen=True, slots=True)
class RadarAebParams:
    """Commercial AEB parameters (see the module docstring for sources)."""

    ttc_brake_s: float = 1.5  # paper: deceleration request once TTC < 1.5 s
    ttc_warning_s: float = 2.5  # assumption: warning ahead of braking
    speed_b_mps: float = 20.0 * KMH_TO_MPS  # v_b, read from the scheme figure
    speed_a_mps: float = 40.0 * KMH_TO_MPS  # v_a, read from the scheme figure
    speed_max_mps: float = 60.0 * KMH_TO_MPS  # v_max = upper activation speed (paper)
    level_a_mps2: float = 3.5  # calibrated to the paper's result maps (docs/calibration.md)
    level_b_mps2: float = 8.0  # calibrated (obstructed rows 25-40 km/h)
    level_c_mps2: float = 10.0  # calibrated (obstructed rows 5-20 km/h; ~1 g, above mu g)
    stage_a_time_s: float = 0.3  # paper: Level A for 300 ms in stage B
    stage_from_start_speed: bool = False  # stage from the current speed (calibrated reading)
    standstill_speed_mps: float = 0.2  # assumption: "complete stop" threshold
    hold_time_s: float = 2.0  # assumption: standstill hold duration
    hold_pedal_cmd: float = 0.3  # assumption: ~3.6 m/s² of brake capacity at standstill
    release_after_s: float = 0.05  # threat gone this long while braking: release (5 ECU ticks)

    def __post_init__(self) -> None:
        positive = (
            "ttc_brake_s",
            "ttc_warning_s",
            "speed_b_mps",
            "speed_a_mps",
            "speed_max_mps",
            "level_a_mps2",
            "level_b_mps2",
            "level_c_mps2",
            "standstill_speed_mps",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")
        for name in ("stage_a_time_s", "hold_time_s", "release_after_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        if not self.speed_b_mps < self.speed_a_mps <= self.speed_max_mps:
            raise ValueError("speed_a_mps must satisfy speed_b_mps < speed_a_mps <= speed_max_mps")
        if self.ttc_warning_s < self.ttc_brake_s:
            raise ValueError("ttc_warning_s must be >= ttc_brake_s")
        for name in ("level_a_mps2", "level_b_mps2", "level_c_mps2"):
            if getattr(self, name) > 15.0:
                raise ValueError(f"{name} must be <= 15 m/s² (DBC range)")
        if not 0.0 <= self.hold_pedal_cmd <= 1.0:
            raise ValueError("hold_pedal_cmd must be in [0, 1]")


BAND_HIGH, BAND_MIDDLE, BAND_LOW = 0, 1, 2  # above v_a, (v_b, v_a], at or below v_b


def speed_band(speed_mps: float, params: RadarAebParams, previous: int | None = None) -> int:
    """The speed band of the staged scheme. With ``previous`` (the band of the last cycle of the
    same braking) the band only moves towards lower speeds: the ego cannot speed up while the
    AEB brakes with the throttle cut, so a higher reading is the measurement, not the car. The
    ESC's reference speed dips and recovers by up to 7 km/h under ABS on a wet road, which made
    the request flip between levels in 10 ms blips (issue 17: 8 <-> 3.5 m/s^2 at 40 km/h and
    10 <-> 8 at 20 km/h); a hysteresis smaller than that dip would not stop it."""
    band = (
        BAND_LOW
        if speed_mps <= params.speed_b_mps
        else BAND_MIDDLE
        if speed_mps <= params.speed_a_mps
        else BAND_HIGH
    )
    return band if previous is None else max(band, previous)


def band_level(
    band: int, time_since_start_s: float, params: RadarAebParams
) -> tuple[AebStage, float]:
    """Stage and requested deceleration of a speed band (figure "Scheme of Commercial AEB
    Logic"): Level C low, Level A for 300 ms after brake start then B in the middle, A high."""
    if band == BAND_LOW:
        return AebStage.LEVEL_C, params.level_c_mps2
    if band == BAND_MIDDLE:
        if time_since_start_s + _TIME_EPS_S < params.stage_a_time_s:
            return AebStage.LEVEL_A, params.level_a_mps2
        return AebStage.LEVEL_B, params.level_b_mps2
    return AebStage.LEVEL_A, params.level_a_mps2


def staged_level(
    speed_mps: float, time_since_start_s: float, params: RadarAebParams
) -> tuple[AebStage, float]:
    """Stage and requested deceleration of the velocity-staged scheme for a speed (no history:
    the prediction of a braking distance, where the speed only falls)."""
    return band_level(speed_band(speed_mps, params), time_since_start_s, params)


def radar_trigger(ttc_s: float | None, params: RadarAebParams) -> tuple[bool, bool]:
    """(brake, warn) conditions from a TTC: brake when TTC < 1.5 s, warn when TTC < 2.5 s."""
    if ttc_s is None or not math.isfinite(ttc_s):
        return False, False
    return ttc_s < params.ttc_brake_s, ttc_s < params.ttc_warning_s


@dataclass(frozen=True, slots=True)
class StagedState:
    """State of one staged-braking function (radar AEB, or connected Type A)."""

    mode: AebState = AebState.STANDBY  # STANDBY, WARNING, BRAKING or HOLD
    trigger: AebTrigger = AebTrigger.NONE  # what started the current braking
    brake_time_s: float = 0.0  # time since braking started
    start_speed_mps: float = 0.0  # ego speed when braking started
    hold_elapsed_s: float = 0.0  # time spent in HOLD
    absent_s: float = 0.0  # BRAKING: how long the threat has been gone
    band: int | None = None  # BRAKING: the speed band of the last cycle (hysteresis)


@dataclass(frozen=True, slots=True)
class StagedInputs:
    available: bool  # all inputs this function needs are fresh and valid
    ego_speed_mps: float  # only read when available
    trigger: AebTrigger  # AebTrigger.NONE = no brake trigger this cycle
    warning: bool  # warning condition this cycle
    threat_present: bool = True  # the object braked for is still seen (False: it vanished)


@dataclass(frozen=True, slots=True)
class StagedOutputs:
    decel_request_mps2: float
    mode: AebState  # FAULT when the inputs were unavailable
    stage: AebStage
    trigger: AebTrigger
    warning: bool
    throttle_cut: bool


def _idle_outputs(mode: AebState, warning: bool = False) -> StagedOutputs:
    return StagedOutputs(0.0, mode, AebStage.NONE, AebTrigger.NONE, warning, False)


def step_staged(
    state: StagedState, inputs: StagedInputs, params: RadarAebParams, dt_s: float
) -> tuple[StagedState, StagedOutputs]:
    """One cycle of the staged-braking state machine (see module docstring)."""
    if not inputs.available or not math.isfinite(inputs.ego_speed_mps):
        # No braking on stale data: release and reset.
        return StagedState(), _idle_outputs(AebState.FAULT)
    speed = inputs.ego_speed_mps

    if state.mode == AebState.HOLD:
        elapsed = state.hold_elapsed_s + dt_s
        if elapsed + _TIME_EPS_S >= params.hold_time_s:
            return StagedState(), _idle_outputs(AebState.STANDBY)
        new = replace(state, hold_elapsed_s=elapsed)
        return new, StagedOutputs(0.0, AebState.HOLD, AebStage.NONE, state.trigger, False, True)

    if state.mode == AebState.BRAKING:
        brake_time = state.brake_time_s + dt_s
        if speed < params.standstill_speed_mps:
            new = replace(state, mode=AebState.HOLD, brake_time_s=brake_time, hold_elapsed_s=0.0)
            return new, StagedOutputs(0.0, AebState.HOLD, AebStage.NONE, state.trigger, False, True)
        absent = 0.0 if inputs.threat_present else state.absent_s + dt_s
        if absent + _TIME_EPS_S >= params.release_after_s and not inputs.threat_present:
            return StagedState(), _idle_outputs(AebState.STANDBY)  # the threat is gone
        return _braking(replace(state, brake_time_s=brake_time, absent_s=absent), speed, params)

    # STANDBY or WARNING
    if inputs.trigger != AebTrigger.NONE and speed >= params.standstill_speed_mps:
        new = StagedState(
            mode=AebState.BRAKING,
            trigger=inputs.trigger,
            brake_time_s=0.0,
            start_speed_mps=speed,
        )
        return _braking(new, speed, params)
    mode = AebState.WARNING if inputs.warning else AebState.STANDBY
    return StagedState(mode=mode), _idle_outputs(mode, warning=inputs.warning)


def _braking(
    state: StagedState, speed_mps: float, params: RadarAebParams
) -> tuple[StagedState, StagedOutputs]:
    """The braking request of this cycle, and the state with the band it used."""
    select = state.start_speed_mps if params.stage_from_start_speed else speed_mps
    band = speed_band(select, params, state.band)
    stage, decel = band_level(band, state.brake_time_s, params)
    new = replace(state, band=band)
    return new, StagedOutputs(decel, AebState.BRAKING, stage, state.trigger, True, True)


def step_radar_aeb(
    state: StagedState,
    available: bool,
    ego_speed_mps: float,
    ttc_s: float | None,
    params: RadarAebParams,
    dt_s: float,
    threat_present: bool = True,
) -> tuple[StagedState, StagedOutputs]:
    """Commercial radar AEB: TTC trigger (TTC < 1.5 s) + staged braking state machine.
    ``threat_present``: a confirmed object still crosses (see the module docstring)."""
    brake, warn = radar_trigger(ttc_s, params)
    inputs = StagedInputs(
        available=available,
        ego_speed_mps=ego_speed_mps,
        trigger=AebTrigger.TTC_RADAR if brake else AebTrigger.NONE,
        warning=warn,
        threat_present=threat_present,
    )
    return step_staged(state, inputs, params, dt_s)
