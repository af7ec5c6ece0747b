"""When the ECU trusts the Cyber Tyre friction estimate over the map (pure).

At low slip several reference shapes fit the data equally (0.41 at the peak of a wet curve, or
0.85 in the linear part of a dry one) and the estimator can be confident and wrong; the
potential friction is identified only once the tyres reach the curve's peak, which the ESC
reports as ABS intervention. So the estimate replaces the map only while ABS has been active
within ``abs_memory_s`` and after it has been confident and stable (within 10 %) for
``hold_s``.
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
    abs_memory_s: float = 2.0  # ... with ABS active within this time (tyres at their peak)


@dataclass(frozen=True, slots=True)
class TrustState:
    abs_active_s: float = -math.inf  # last time ABS was seen active
    since_s: float | None = None  # since when the estimate has been confident and stable
    ref_mu: float | None = None  # the value it is stable around


def trusted_mu(
    state: TrustState,
    estimate: FrictionEstimate | None,
    abs_active: bool,
    now_s: float,
    params: TrustParams,
) -> tuple[TrustState, float | None]:
    """The estimate if it may replace the map now (else None), and the new state."""
    abs_s = now_s if abs_active else state.abs_active_s
    at_peak = now_s - abs_s <= params.abs_memory_s
    if (
        estimate is None
        or not estimate.known
        or estimate.mu is None
        or estimate.confidence < params.min_confidence
        or not at_peak
    ):
        return TrustState(abs_s, None, state.ref_mu), None
    ref = state.ref_mu
    if state.since_s is None or ref is None or abs(estimate.mu - ref) > STABLE_WITHIN * ref:
        return TrustState(abs_s, now_s, estimate.mu), None
    mu = estimate.mu if now_s - state.since_s >= params.hold_s else None
    return TrustState(abs_s, state.since_s, ref), mu
