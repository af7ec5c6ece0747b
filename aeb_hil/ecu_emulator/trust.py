"""What the ECU takes from the Cyber Tyre friction estimate (pure).

The estimator's confidence includes identifiability (``friction.py``): below the tyre's peak
the reference shapes cannot be told apart and the confidence is 0 however well one of them
fits. So the ECU takes:

* the **estimate** in place of the map once it has been confident (``min_confidence``) and
  stable (within 10 %) for ``hold_s``. (Before the identifiability term an extra gate, "ABS
  active within the last 2 s", was what kept a confident 0.41 on a 0.85 road out; issue 17.)
* the **upper bound** (``FrictionEstimate.mu_upper_bound``, the largest μ any reference shape
  allows given the slips seen) whenever the tyres have been excited enough for an estimate to
  be known: it caps the map. A map that promises 0.6 on a road whose tyres have shown at most
  0.5 is wrong, whether or not the exact value is identified yet (the paper's map-0.6-on-0.4
  case). It never raises the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeb_hil.ecu_emulator.friction import FrictionEstimate

STABLE_WITHIN = 0.1  # relative change of the estimate that still counts as stable


@dataclass(frozen=True, slots=True)
class TrustParams:
    min_confidence: float = 0.8  # FrictionEstimate.confidence to override the map
    hold_s: float = 0.2  # ... held this long, stable within 10 %

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_confidence) and 0.0 < self.min_confidence <= 1.0):
            raise ValueError("min_confidence must be in (0, 1]")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError("hold_s must be finite and >= 0")


@dataclass(frozen=True, slots=True)
class TrustState:
    since_s: float | None = None  # since when the estimate has been confident and stable
    ref_mu: float | None = None  # the value it is stable around


@dataclass(frozen=True, slots=True)
class TrustedFriction:
    mu: float | None  # the estimate, when it may replace the map
    upper_bound_mu: float | None  # the tyres have shown at most this (caps the map)


def trusted_mu(
    state: TrustState, estimate: FrictionEstimate | None, now_s: float, params: TrustParams
) -> tuple[TrustState, TrustedFriction]:
    """What of the estimate the functions may use now, and the new state."""
    if estimate is None or not estimate.known or estimate.mu is None:
        return TrustState(), TrustedFriction(None, None)
    upper = estimate.mu_upper_bound
    if upper is not None and not (math.isfinite(upper) and upper > 0.0):
        upper = None
    if estimate.confidence < params.min_confidence:
        return TrustState(), TrustedFriction(None, upper)
    ref = state.ref_mu
    if state.since_s is None or ref is None or abs(estimate.mu - ref) > STABLE_WITHIN * ref:
        return TrustState(now_s, estimate.mu), TrustedFriction(None, upper)
    mu = estimate.mu if now_s - state.since_s >= params.hold_s else None
    return state, TrustedFriction(mu, upper)
