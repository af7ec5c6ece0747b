"""The ego position the connected functions use: GNSS fixes, dead-reckoned in between.

The GNSS fix comes at 10 Hz, the functions run at 100 Hz. Used as it arrives, the ego position
stood still for 100 ms and then jumped by the distance driven (up to 1.7 m at 60 km/h) plus the
fix's own error; Type B re-solves its profile every cycle, and each jump made the end of a stop
look infeasible (issue 17: the request latched to the ceiling with 1.3-3 m to go; Type A's
braking-distance trigger fired 1-2 m late).

This is the usual wheel-speed / GNSS fusion of a low-cost navigation unit:

* every cycle the estimate moves by (CAN vehicle speed + speed offset) x dt along the GNSS
  heading. The ESC speed is at 100 Hz but reads low while braking: its reference is the
  fastest wheel, and even that wheel slips by 1-3 %. Uncorrected, a 2 % low speed made Type B's
  plan look behind all the way to the stop and its request climb from the planned 68 % to the
  80 % cap (pure-logic loop in ``tests/unit/test_type_b.py``);
* the speed offset is learnt from the GNSS Doppler speed (unbiased, 0.05 m/s noise per axis),
  brought to now with the measured deceleration x the fix's age: at each new fix the offset
  moves towards (GNSS speed now - CAN speed) with time constant ``offset_time_constant_s``
  (0.3 s: about 0.02 m/s of noise left, a bias learnt within the first second of braking). It
  is bounded to ``max_offset_ratio`` of the speed (a wheel slipping more than that is ABS's
  business, not a bias). The fix positions themselves are too noisy for it (0.1 m per fix is
  1 m/s over one fix interval);
* when a new fix arrives (its position differs from the last one seen), the fix, moved forward
  by its age with the same speed, corrects the position by ``fix_gain`` of the difference. A fix
  error σ leaves σ·sqrt(k / (2 - k)) on the estimate (0.33·σ at k = 0.2);
* a difference above ``reset_m`` (a jump of the fix, a first fix after an outage) is not noise:
  the estimate is reset to the fix.

Without a fix (``None``: stale, no fix, not finite) the state is dropped, so an outage cannot be
bridged by dead reckoning alone (the connected functions are unavailable then anyway).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class EgoPositionParams:
    fix_gain: float = 0.2  # share of a new fix's difference taken (module docstring)
    offset_time_constant_s: float = 0.3  # learning of the speed offset (module docstring)
    max_offset_ratio: float = 0.1  # |speed offset| <= this x speed
    reset_m: float = 3.0  # a larger difference resets the estimate to the fix

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fix_gain) and 0.0 < self.fix_gain <= 1.0):
            raise ValueError("fix_gain must be in (0, 1]")
        if not (math.isfinite(self.max_offset_ratio) and 0.0 <= self.max_offset_ratio <= 1.0):
            raise ValueError("max_offset_ratio must be in [0, 1]")
        if not (math.isfinite(self.offset_time_constant_s) and self.offset_time_constant_s > 0):
            raise ValueError("offset_time_constant_s must be finite and > 0")
        if not (math.isfinite(self.reset_m) and self.reset_m > 0.0):
            raise ValueError("reset_m must be finite and > 0")


@dataclass(frozen=True, slots=True)
class EgoPositionState:
    x_m: float = math.nan  # estimate of the vehicle centre, global frame
    y_m: float = math.nan
    fix_x_m: float = math.nan  # the last fix seen (as received), to tell a new one
    fix_y_m: float = math.nan
    speed_offset_mps: float = 0.0  # learnt correction of the CAN speed (module docstring)
    since_fix_s: float = 0.0  # time since the last new fix


@dataclass(frozen=True, slots=True)
class GnssFix:
    """A fix as the functions get it: the vehicle centre, global frame."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float  # GNSS (Doppler) speed of the fix
    age_s: float  # time since the fix was taken (at least since it was received)


def step_ego_position(
    state: EgoPositionState,
    fix: GnssFix | None,
    speed_mps: float,
    decel_mps2: float | None,
    dt_s: float,
    params: EgoPositionParams,
) -> tuple[EgoPositionState, tuple[float, float, float] | None]:
    """One cycle: the new state and (centre x, centre y, speed) to use now (None without a
    fix). The speed is the CAN speed corrected by the learnt offset; ``decel_mps2`` (measured,
    None = unknown, taken as 0) brings the fix's speed to now."""
    if fix is None or not all(
        math.isfinite(q)
        for q in (fix.x_m, fix.y_m, fix.heading_rad, fix.speed_mps, fix.age_s, speed_mps)
    ):
        return EgoPositionState(), None
    cos_h, sin_h = math.cos(fix.heading_rad), math.sin(fix.heading_rad)
    age = max(fix.age_s, 0.0)
    bound = params.max_offset_ratio * max(speed_mps, 0.0)
    offset = min(max(state.speed_offset_mps, -bound), bound)
    if math.isnan(state.x_m):
        now_x = fix.x_m + speed_mps * age * cos_h  # the fix moved forward to now
        now_y = fix.y_m + speed_mps * age * sin_h
        return EgoPositionState(now_x, now_y, fix.x_m, fix.y_m), (now_x, now_y, speed_mps)
    since = state.since_fix_s + dt_s
    new_fix = fix.x_m != state.fix_x_m or fix.y_m != state.fix_y_m
    if new_fix:
        decel = decel_mps2 if decel_mps2 is not None and math.isfinite(decel_mps2) else 0.0
        doppler_now = max(fix.speed_mps - decel * age, 0.0)
        gain = 1.0 - math.exp(-since / params.offset_time_constant_s)
        offset = min(max(offset + gain * (doppler_now - speed_mps - offset), -bound), bound)
    speed = speed_mps + offset
    x = state.x_m + speed * dt_s * cos_h
    y = state.y_m + speed * dt_s * sin_h
    if new_fix:
        now_x = fix.x_m + speed * age * cos_h
        now_y = fix.y_m + speed * age * sin_h
        dx, dy = now_x - x, now_y - y
        if math.hypot(dx, dy) > params.reset_m:
            x, y = now_x, now_y
        else:
            x += params.fix_gain * dx
            y += params.fix_gain * dy
        since = 0.0
    return EgoPositionState(x, y, fix.x_m, fix.y_m, offset, since), (x, y, speed)
