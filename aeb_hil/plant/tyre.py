"""Longitudinal tyre-road friction: Burckhardt μ-slip curve scaled by the road's friction potential.

Sign conventions (used everywhere in :mod:`plant`):

* braking slip ``λ = (v − ω r) / max(|v|, v_min)``, clipped to ``[−1, 1]``; positive when braking
  (wheel slower than the vehicle), negative under traction;
* the tyre force ``Fx`` on the vehicle is positive forward and negative when braking, so
  ``Fx = −Fz · μ_x(λ)``.

The curve shape is the Burckhardt model with the dry-asphalt coefficients (Burckhardt, *Fahrwerk-
technik: Radschlupf-Regelsysteme*, Vogel 1993; reproduced in Kiencke & Nielsen, *Automotive Control
Systems*, 2nd ed., Springer 2005, table 7.1)::

    f(s) = c1 (1 − exp(−c2 s)) − c3 s                          (Burckhardt)

normalised by its maximum so that the peak of the scaled curve equals the road potential μ::

    μ_x(s) = μ · f(s) / max_s f(s)                              (project issue, requirement 2)

The ECU's friction estimator fits the same family, so :func:`burckhardt_normalised` and
:func:`peak_slip` are public.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "BURCKHARDT_DRY_ASPHALT",
    "TyreParams",
    "burckhardt",
    "burckhardt_normalised",
    "burckhardt_normalised_slope",
    "longitudinal_force",
    "mu_x",
    "peak_slip",
    "peak_value",
    "slip_ratio",
]


@dataclass(frozen=True, slots=True)
class TyreParams:
    """Burckhardt coefficients and the low-speed slip regularisation.

    Defaults: c1, c2, c3 are Burckhardt's dry-asphalt values (Kiencke & Nielsen 2005, table 7.1).
    ``v_min_mps`` is the speed below which the slip denominator is held constant so that slip (and
    its stiffness) stays bounded at standstill; 0.2 m/s is a common choice in vehicle-dynamics codes
    (the force then fades out linearly below it, which only affects the last centimetres of a stop).
    """

    c1: float = 1.2801
    c2: float = 23.99
    c3: float = 0.52
    v_min_mps: float = 0.2

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "c3", "v_min_mps"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if self.c1 * self.c2 <= self.c3:
            raise ValueError(
                f"c1*c2 must exceed c3 for the curve to have a peak inside (0, 1), got "
                f"c1={self.c1!r}, c2={self.c2!r}, c3={self.c3!r}"
            )


DEFAULT_TYRE = TyreParams()
BURCKHARDT_DRY_ASPHALT: tuple[float, float, float] = (
    DEFAULT_TYRE.c1,
    DEFAULT_TYRE.c2,
    DEFAULT_TYRE.c3,
)


def burckhardt(slip: float, c1: float, c2: float, c3: float) -> float:
    """Raw Burckhardt curve ``f(s) = c1 (1 − e^{−c2 s}) − c3 s`` for ``s ≥ 0`` (Burckhardt 1993)."""
    return c1 * (1.0 - math.exp(-c2 * slip)) - c3 * slip


def peak_slip(params: TyreParams = DEFAULT_TYRE) -> float:
    """Slip at the curve's maximum: ``df/ds = 0  ⇒  s* = ln(c1 c2 / c3) / c2`` (≈ 0.170 dry)."""
    return math.log(params.c1 * params.c2 / params.c3) / params.c2


def peak_value(params: TyreParams = DEFAULT_TYRE) -> float:
    """``max_s f(s) = f(s*)`` of the raw curve (≈ 1.170 for dry asphalt)."""
    return burckhardt(peak_slip(params), params.c1, params.c2, params.c3)


def _constants(params: TyreParams) -> tuple[float, float, float, float]:
    f_max = peak_value(params)
    return params.c1 / f_max, params.c2, params.c3 / f_max, params.c1 * params.c2 / f_max


# Precomputed for the default curve; the hot path in plant.vehicle uses these directly.
_DEFAULT_CONSTANTS = _constants(DEFAULT_TYRE)


def burckhardt_normalised(slip: float, params: TyreParams = DEFAULT_TYRE) -> float:
    """Normalised curve ``f(|s|)/max f`` with the sign of ``s``; peak value exactly 1.

    The curve is odd in slip (traction slip gives the mirrored force); ``|s|`` is clipped to 1.
    """
    a1, c2, a3, _ = _DEFAULT_CONSTANTS if params is DEFAULT_TYRE else _constants(params)
    s = abs(slip)
    if s > 1.0:
        s = 1.0
    value = a1 * (1.0 - math.exp(-c2 * s)) - a3 * s
    return value if slip >= 0.0 else -value


def burckhardt_normalised_slope(slip: float, params: TyreParams = DEFAULT_TYRE) -> float:
    """``d/ds`` of :func:`burckhardt_normalised` (even in slip; 0 at and beyond ``|s| = 1``)."""
    _, c2, a3, a12 = _DEFAULT_CONSTANTS if params is DEFAULT_TYRE else _constants(params)
    s = abs(slip)
    if s >= 1.0:
        return 0.0
    return a12 * math.exp(-c2 * s) - a3


def mu_x(slip: float, mu: float, params: TyreParams = DEFAULT_TYRE) -> float:
    """Utilised friction ``μ_x(s) = μ f(s) / max f`` (project issue, requirement 2)."""
    return mu * burckhardt_normalised(slip, params)


def slip_ratio(speed_mps: float, wheel_speed_mps: float, v_min_mps: float) -> float:
    """Braking slip ``λ = (v − ω r) / max(|v|, v_min)`` clipped to ``[−1, 1]``."""
    denominator = abs(speed_mps)
    if denominator < v_min_mps:
        denominator = v_min_mps
    slip = (speed_mps - wheel_speed_mps) / denominator
    if slip > 1.0:
        return 1.0
    if slip < -1.0:
        return -1.0
    return slip


def longitudinal_force(
    speed_mps: float,
    wheel_speed_mps: float,
    fz_n: float,
    mu: float,
    params: TyreParams = DEFAULT_TYRE,
) -> tuple[float, float]:
    """Tyre force on the vehicle ``Fx = −Fz μ_x(λ)`` and the slip: returns ``(fx_n, slip)``."""
    slip = slip_ratio(speed_mps, wheel_speed_mps, params.v_min_mps)
    return -fz_n * mu_x(slip, mu, params), slip
