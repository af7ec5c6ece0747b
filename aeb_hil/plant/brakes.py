"""Brake hydraulics and a per-wheel threshold ABS (pure functions over frozen dataclasses).

Signal path (one call of :func:`step` per plant step, 1 kHz)::

    pedal 0..1 ─► demand = pedal · p_max ─► dead time (delay line) ─► first-order lag with a rate
    limit ─► master-cylinder pressure ─► per-wheel inlet/outlet valves (ABS) ─► wheel pressure
    ─► brake torque = gain · wheel pressure   (front/rear split of the gain)

* The pedal input is what the plant passes: ``max(driver pedal, ECU command)``.
* Dead time: a delay line of ``round(dead_time_s / dt_s)`` samples kept as a tuple in the frozen
  state (resized automatically if the step size changes).
* Pressure build-up (eq. B1): ``p[k+1] = p[k] + clip((p_d − p[k]) (1 − e^{−dt/τ}), ±R dt)``, with
  ``p_d`` the delayed demand, ``τ`` the time constant and ``R`` the rate limit (bar/s); the
  exponential factor is the exact zero-order-hold discretisation of ``τ ṗ = p_d − p``.
* Wheel pressure never exceeds master pressure (the inlet valve only lets pressure through; a
  released pedal draws the wheel cylinders down with it).
* Brake torque (eq. B2): ``T_b = k_axle · p_wheel`` with ``k_front = k_total · split / 2`` and
  ``k_rear = k_total · (1 − split) / 2`` per wheel. The torque is the friction capacity of the
  brake: the wheel model applies it against the rotation and holds a locked wheel with it.

ABS (per wheel, Bosch-style threshold logic on wheel slip and circumferential wheel acceleration;
cf. Burton et al., "Anti-lock braking systems", in *Robert Bosch: Automotive Handbook*, and
Kiencke & Nielsen, *Automotive Control Systems*, 2005, sec. 7.2):

A per-wheel state machine (the classic phase sequence build-up → release → hold → slow re-apply):

* ``PASSIVE``/``APPLY`` → ``DUMP`` when the slip exceeds ``abs_slip_upper`` (the wheel passed the
  peak of the μ-slip curve, 0.17); ``DUMP``: outlet valve open, pressure falls at the dump rate;
* ``DUMP`` → ``HOLD`` once the wheel re-accelerates (``r dω/dt > abs_reaccel_mps2``); ``HOLD``:
  both valves closed;
* ``HOLD`` → ``APPLY`` when the re-acceleration is over (or the slip fell below
  ``abs_slip_lower``), back to ``DUMP`` if the re-acceleration ends with the slip still above the
  upper threshold; ``APPLY``: inlet valve pulsed, pressure rises at the reduced re-apply rate up
  to the master pressure.

Electronic brake-force distribution (EBD, part of every ABS unit since the late 1990s): the
fixed 70/30 split gives the rear axle more than its share of the braking force above about
4.7 m/s² (the ideal front share is the front axle load, 0.6 + (h/L)·a/g = 0.70 at 4.7 m/s²), so
the rear wheels slipped first (closed loop, Type A at μ 0.85: rear slip p90 0.24 against 0.10
front). The ABS unit closes a rear wheel's inlet valve while its slip exceeds the mean front slip
by more than ``ebd_slip_margin`` (0.02) and releases it at the re-apply rate while it exceeds
it by twice that: the rear pressure is held or lowered, the front keeps following the master
cylinder. ABS dumps are unaffected; EBD acts only while ABS regulates (above
``abs_min_speed_mps``).

Before the first dump of a stop the wheel pressure simply follows the master pressure
(``PASSIVE``); after the ABS stops regulating it refills at the hydraulic rate limit.

The controller decides once per ABS control cycle (``abs_cycle_s``, 5 ms, the loop time of
production ABS/ESC units); the valves keep their last command in between. It sees the true wheel
slip (the plant's stand-in for the ESC's reference-speed estimate) and is switched off below
``abs_min_speed_mps`` (real ABS stops regulating at a few km/h), so the wheels lock in the last
metre and the vehicle stays at rest. With the defaults it cycles at about 6–8 Hz (slip
up-crossings of the mid level in closed-loop 60 km/h stops at μ = 0.4: median 7.9 Hz, single
cycles 5.2–12.7 Hz, Type A; 6.3 Hz, radar; issue 17 had counted 5.0–5.4 Hz) with the slip
between ≈ 0.07 and 0.35 and uses ≈ 95–97 % of the friction potential (MFDD 8.07 m/s² at μ = 0.85
and 3.88 m/s² at μ = 0.4 from 60 km/h, rolling resistance and drag included; 8.16 and 3.90
before EBD held the rear back); production ABS
reaches 85–97 % (UN ECE R13-H annex 6 only demands an adhesion utilisation ε ≥ 0.75).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

__all__ = [
    "ABS_APPLY",
    "ABS_DUMP",
    "ABS_HOLD",
    "ABS_PASSIVE",
    "BrakeInputs",
    "BrakeOutputs",
    "BrakeParams",
    "BrakeState",
    "initial_state",
    "step",
]

Quad = tuple[float, float, float, float]
QuadInt = tuple[int, int, int, int]

ABS_PASSIVE: Final = 0
"""Wheel pressure follows the master pressure (ABS not regulating this wheel)."""
ABS_APPLY: Final = 1
"""ABS re-applies pressure at the reduced rate."""
ABS_HOLD: Final = 2
"""ABS holds the wheel pressure."""
ABS_DUMP: Final = 3
"""ABS releases the wheel pressure."""

_PASSIVE4: QuadInt = (ABS_PASSIVE, ABS_PASSIVE, ABS_PASSIVE, ABS_PASSIVE)
_INACTIVE4: tuple[bool, bool, bool, bool] = (False, False, False, False)


@dataclass(frozen=True, slots=True)
class BrakeParams:
    """Hydraulic and ABS parameters (defaults: a compact car with an ESC hydraulic unit).

    Sources of the defaults:

    * ``max_pressure_bar`` 120: master-cylinder pressure of a boosted panic stop / brake-assist
      stop on a compact car (typically 100–150 bar); about twice the ~65 bar that locks the front
      wheels on μ = 0.85, so a pedal of 1.0 locks the wheels without ABS (requirement 3).
    * ``dead_time_s`` 40 ms: booster/ESC-pump response plus fluid transport, within the 30–60 ms
      of the project issue and of published AEB actuator measurements.
    * ``time_constant_s`` 80 ms and ``rate_limit_bar_per_s`` 800: pressure build-up of an active
      (ECU-requested) ESC/booster stop; on μ = 0.85 the deceleration reaches 8 m/s² about
      0.11 s after the dead time (0.15 s after the pedal step), a jerk of ≈ 70 m/s³ as seen in
      AEB tests.
    * ``torque_gain_nm_per_bar`` 60 and ``front_split`` 0.70: per-wheel gains of 21 N·m/bar front
      (54 mm caliper piston, pad μ 0.4, 0.115 m effective disc radius: 2·0.4·0.115·22.9 cm²·0.1)
      and 9 N·m/bar rear (38 mm piston, 0.11 m radius), typical of a 1.4 t hatchback (Breuer &
      Bill, *Brake Technology Handbook*, SAE 2008, ch. 5 and 7).
    * ABS: dump above 25 % slip (peak 17 %), hold while the wheel re-accelerates, re-apply at
      300 bar/s once the re-acceleration is over or the slip fell below 8 %; dump 1500 bar/s
      (5× the re-apply rate, as the outlet valves of production hydraulic units release much
      faster than the pulsed inlet re-apply; Bosch Automotive Handbook, "Antilock braking
      system"); control cycle 5 ms; cut-off 1 m/s (3.6 km/h). Thresholds and rates were chosen
      on this plant (a small grid over thresholds, rates and cycle time, evaluated on 30–100 km/h
      stops at μ 0.2–1.2) for realistic cycling and an adhesion utilisation of ≈ 95 %.
    """

    max_pressure_bar: float = 120.0
    dead_time_s: float = 0.040
    time_constant_s: float = 0.080
    rate_limit_bar_per_s: float = 800.0
    torque_gain_nm_per_bar: float = 60.0
    front_split: float = 0.70
    abs_enabled: bool = True
    abs_slip_upper: float = 0.25
    abs_slip_lower: float = 0.08
    abs_reaccel_mps2: float = 0.0
    abs_dump_rate_bar_per_s: float = 1500.0
    abs_apply_rate_bar_per_s: float = 300.0
    abs_min_speed_mps: float = 1.0
    abs_cycle_s: float = 0.005
    ebd_enabled: bool = True
    ebd_slip_margin: float = 0.02

    def __post_init__(self) -> None:
        positive = (
            "max_pressure_bar",
            "time_constant_s",
            "rate_limit_bar_per_s",
            "torque_gain_nm_per_bar",
            "abs_dump_rate_bar_per_s",
            "abs_apply_rate_bar_per_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in (
            "dead_time_s",
            "abs_min_speed_mps",
            "abs_reaccel_mps2",
            "abs_cycle_s",
            "ebd_slip_margin",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.dead_time_s > 1.0:
            raise ValueError(f"dead_time_s must be <= 1 s, got {self.dead_time_s!r}")
        if not 0.0 <= self.front_split <= 1.0:
            raise ValueError(f"front_split must be within [0, 1], got {self.front_split!r}")
        if not 0.0 < self.abs_slip_lower < self.abs_slip_upper < 1.0:
            raise ValueError(
                "abs_slip_lower and abs_slip_upper must satisfy 0 < lower < upper < 1, got "
                f"abs_slip_lower={self.abs_slip_lower!r}, abs_slip_upper={self.abs_slip_upper!r}"
            )

    @property
    def front_gain_nm_per_bar(self) -> float:
        """Brake torque per bar of one front wheel (eq. B2)."""
        return 0.5 * self.torque_gain_nm_per_bar * self.front_split

    @property
    def rear_gain_nm_per_bar(self) -> float:
        """Brake torque per bar of one rear wheel (eq. B2)."""
        return 0.5 * self.torque_gain_nm_per_bar * (1.0 - self.front_split)


@dataclass(frozen=True, slots=True)
class BrakeState:
    """Hydraulic state: delay line of the pressure demand, master and wheel pressures, ABS modes."""

    delay_line_bar: tuple[float, ...]
    master_pressure_bar: float
    wheel_pressure_bar: Quad
    abs_mode: QuadInt
    abs_active: tuple[bool, bool, bool, bool]
    abs_timer_s: float = 0.0


@dataclass(frozen=True, slots=True)
class BrakeInputs:
    """Pedal (0..1, already ``max(driver, ECU)``), wheel slips and wheel accelerations, FL FR RL RR.

    ``wheel_accel_mps2`` is the circumferential acceleration ``r dω/dt`` of each wheel.
    """

    pedal: float
    wheel_slip: Quad
    wheel_accel_mps2: Quad
    speed_mps: float


@dataclass(frozen=True, slots=True)
class BrakeOutputs:
    """Pressures (bar) and brake torque capacities (N·m), wheels in FL FR RL RR order.

    ``front_pressure_bar``/``rear_pressure_bar`` are the mean wheel-cylinder pressures of the axle
    (equal to the master pressure unless the ABS is modulating).
    """

    master_pressure_bar: float
    front_pressure_bar: float
    rear_pressure_bar: float
    wheel_pressure_bar: Quad
    brake_torque_nm: Quad
    abs_mode: QuadInt


def _delay_samples(params: BrakeParams, dt_s: float) -> int:
    return round(params.dead_time_s / dt_s)


def initial_state(params: BrakeParams, dt_s: float = 0.001) -> BrakeState:
    """Brakes released; the delay line is sized for ``dt_s`` (and resized by :func:`step`)."""
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    return BrakeState(
        delay_line_bar=(0.0,) * _delay_samples(params, dt_s),
        master_pressure_bar=0.0,
        wheel_pressure_bar=(0.0, 0.0, 0.0, 0.0),
        abs_mode=_PASSIVE4,
        abs_active=_INACTIVE4,
    )


def _master_pressure(
    state: BrakeState, pedal: float, params: BrakeParams, dt_s: float
) -> tuple[tuple[float, ...], float]:
    """Dead time (FIFO delay line, oldest first), then eq. B1: first-order lag with rate limit.
    Returns the new delay line and master-cylinder pressure."""
    if pedal < 0.0:
        pedal = 0.0
    elif pedal > 1.0:
        pedal = 1.0
    demand = pedal * params.max_pressure_bar
    line = state.delay_line_bar
    n = _delay_samples(params, dt_s)
    if len(line) != n:
        fill = line[0] if line else 0.0
        line = (fill,) * (n - len(line)) + line if len(line) < n else line[len(line) - n :]
    if n:
        delayed = line[0]
        line = (*line[1:], demand)
    else:
        delayed = demand
    p = state.master_pressure_bar
    dp = (delayed - p) * (1.0 - math.exp(-dt_s / params.time_constant_s))
    max_dp = params.rate_limit_bar_per_s * dt_s
    if dp > max_dp:
        dp = max_dp
    elif dp < -max_dp:
        dp = -max_dp
    p_master = p + dp
    if p_master < 0.0:
        p_master = 0.0
    elif p_master > params.max_pressure_bar:
        p_master = params.max_pressure_bar
    return line, p_master


def _abs_mode(mode: int, slip: float, accel_mps2: float, params: BrakeParams) -> tuple[int, bool]:
    """The ABS decision of one wheel at a control cycle: (new mode, newly activated)."""
    if mode == ABS_DUMP:
        # Release until the wheel spins up again.
        return (ABS_HOLD if accel_mps2 > params.abs_reaccel_mps2 else mode), False
    if mode == ABS_HOLD:
        if accel_mps2 <= params.abs_reaccel_mps2:
            # Re-acceleration is over: release more if the slip is still too high, otherwise
            # start the slow re-apply.
            return (ABS_DUMP if slip > params.abs_slip_upper else ABS_APPLY), False
        return (ABS_APPLY if slip < params.abs_slip_lower else mode), False
    if slip > params.abs_slip_upper:
        # PASSIVE or APPLY: the wheel passed the peak of the μ-slip curve.
        return ABS_DUMP, True
    return mode, False


def _abs_wheels(
    state: BrakeState,
    inputs: BrakeInputs,
    params: BrakeParams,
    p_master: float,
    regulate: bool,
    decide: bool,
    dt_s: float,
    ebd_hold: tuple[bool, bool, bool, bool] = (False, False, False, False),
    ebd_release: tuple[bool, bool, bool, bool] = (False, False, False, False),
) -> tuple[Quad, QuadInt, tuple[bool, bool, bool, bool]]:
    """Wheel-cylinder pressures, ABS modes and activity when some wheel is under ABS control."""
    dump_dp = params.abs_dump_rate_bar_per_s * dt_s
    apply_dp = params.abs_apply_rate_bar_per_s * dt_s
    max_dp = params.rate_limit_bar_per_s * dt_s
    pressures: list[float] = [0.0, 0.0, 0.0, 0.0]
    modes: list[int] = [ABS_PASSIVE, ABS_PASSIVE, ABS_PASSIVE, ABS_PASSIVE]
    actives: list[bool] = [False, False, False, False]
    for i in range(4):
        pw = state.wheel_pressure_bar[i]
        if pw > p_master:
            pw = p_master
        active = state.abs_active[i] and regulate and p_master > 0.0
        mode = state.abs_mode[i] if active else ABS_PASSIVE
        if regulate and decide:
            mode, activated = _abs_mode(
                mode, inputs.wheel_slip[i], inputs.wheel_accel_mps2[i], params
            )
            active = active or activated
        if mode == ABS_DUMP:
            pw -= dump_dp
            if pw < 0.0:
                pw = 0.0
        elif ebd_release[i]:  # EBD: the rear wheel slips well ahead of the front, release
            pw -= apply_dp
            if pw < 0.0:
                pw = 0.0
        elif mode == ABS_APPLY and not ebd_hold[i]:
            pw += apply_dp
            if pw > p_master:
                pw = p_master
        elif mode == ABS_PASSIVE and pw < p_master and not ebd_hold[i]:
            # PASSIVE: the inlet valve is open; the wheel cylinder fills at the hydraulic rate
            # (after an ABS cycle it may lag the master cylinder, otherwise it equals it).
            pw += max_dp
            if pw > p_master:
                pw = p_master
        pressures[i] = pw
        modes[i] = mode
        actives[i] = active
    return (
        (pressures[0], pressures[1], pressures[2], pressures[3]),
        (modes[0], modes[1], modes[2], modes[3]),
        (actives[0], actives[1], actives[2], actives[3]),
    )


_NO_WHEEL = (False, False, False, False)


def _ebd(
    inputs: BrakeInputs, params: BrakeParams, regulate: bool
) -> tuple[tuple[bool, bool, bool, bool], tuple[bool, bool, bool, bool]]:
    """EBD: which rear wheels hold their pressure, and which release it (module docstring)."""
    if not (params.ebd_enabled and regulate):
        return _NO_WHEEL, _NO_WHEEL
    slip = inputs.wheel_slip
    hold = 0.5 * (slip[0] + slip[1]) + params.ebd_slip_margin
    release = hold + params.ebd_slip_margin
    return (
        (False, False, slip[2] > hold, slip[3] > hold),
        (False, False, slip[2] > release, slip[3] > release),
    )


def step(
    state: BrakeState, inputs: BrakeInputs, params: BrakeParams, dt_s: float
) -> tuple[BrakeState, BrakeOutputs]:
    """Advance the hydraulics and the ABS by ``dt_s``."""
    line, p_master = _master_pressure(state, inputs.pedal, params, dt_s)

    # ABS, per wheel.
    regulate = params.abs_enabled and inputs.speed_mps >= params.abs_min_speed_mps
    # The ABS controller decides once per control cycle; the valves keep their state between.
    timer = state.abs_timer_s + dt_s
    decide = timer >= params.abs_cycle_s - 1e-9
    if decide:
        timer = 0.0
    wp = state.wheel_pressure_bar
    p_prev = state.master_pressure_bar
    act = state.abs_active
    ebd_hold, ebd_release = _ebd(inputs, params, regulate)
    if (
        not (ebd_hold[2] or ebd_hold[3])
        and not (act[0] or act[1] or act[2] or act[3])
        and wp[0] == p_prev
        and wp[1] == p_prev
        and wp[2] == p_prev
        and wp[3] == p_prev
        and (not (regulate and decide) or max(inputs.wheel_slip) <= params.abs_slip_upper)
    ):
        # Fast path: no wheel under ABS control; the wheel cylinders follow the master cylinder.
        wheel_p: Quad = (p_master, p_master, p_master, p_master)
        mode_t: QuadInt = _PASSIVE4
        active_t = _INACTIVE4
    else:
        wheel_p, mode_t, active_t = _abs_wheels(
            state, inputs, params, p_master, regulate, decide, dt_s, ebd_hold, ebd_release
        )

    kf = params.front_gain_nm_per_bar
    kr = params.rear_gain_nm_per_bar
    new_state = BrakeState(
        delay_line_bar=line,
        master_pressure_bar=p_master,
        wheel_pressure_bar=wheel_p,
        abs_mode=mode_t,
        abs_active=active_t,
        abs_timer_s=timer,
    )
    outputs = BrakeOutputs(
        master_pressure_bar=p_master,
        front_pressure_bar=0.5 * (wheel_p[0] + wheel_p[1]),
        rear_pressure_bar=0.5 * (wheel_p[2] + wheel_p[3]),
        wheel_pressure_bar=wheel_p,
        brake_torque_nm=(kf * wheel_p[0], kf * wheel_p[1], kr * wheel_p[2], kr * wheel_p[3]),
        abs_mode=mode_t,
    )
    return new_state, outputs
