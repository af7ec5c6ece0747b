"""AEB merge (paper figures "Summary of Developed System", "Scheme of Upgraded System A/B").

The merge block takes the MAX of the deceleration requests of the commercial radar logic and of
the connected logic, and reports which system drives the request. Ties go to the first request
given (the ECU passes the radar logic first: the commercial system stays the reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeb_hil.dbc.enums import ActiveSystem, AebStage, AebTrigger


@dataclass(frozen=True, slots=True)
class FunctionRequest:
    """The request of one AEB function."""

    system: ActiveSystem
    decel_request_mps2: float  # >= 0; 0 = no request
    stage: AebStage = AebStage.NONE
    trigger: AebTrigger = AebTrigger.NONE


@dataclass(frozen=True, slots=True)
class MergedRequest:
    decel_request_mps2: float
    active_system: ActiveSystem  # NONE when no function requests braking
    stage: AebStage
    trigger: AebTrigger


NO_REQUEST = MergedRequest(0.0, ActiveSystem.NONE, AebStage.NONE, AebTrigger.NONE)


def merge_requests(*requests: FunctionRequest) -> MergedRequest:
    """Larger deceleration wins (MAX block); non-finite or non-positive requests are ignored."""
    best: FunctionRequest | None = None
    for req in requests:
        value = req.decel_request_mps2
        if not math.isfinite(value) or value <= 0.0:
            continue
        if best is None or value > best.decel_request_mps2:
            best = req
    if best is None:
        return NO_REQUEST
    return MergedRequest(best.decel_request_mps2, best.system, best.stage, best.trigger)
