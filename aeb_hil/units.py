"""Physical constants and unit conversions shared by every layer (one definition each).

Names say the unit. The plant, the ECU emulator and the runner all use these; nothing else in the
package spells ``9.81`` or ``3.6``.
"""

from __future__ import annotations

GRAVITY_MPS2 = 9.81  # the value every model of the paper's set-up uses (not 9.80665)
KPH_PER_MPS = 3.6
MPS_PER_KPH = 1.0 / KPH_PER_MPS  # multiply km/h by this (the logic's thresholds)


def kph_to_mps(speed_kph: float) -> float:
    """km/h -> m/s (a division by 3.6, as the plant and the runner have always computed it)."""
    return speed_kph / KPH_PER_MPS


def mps_to_kph(speed_mps: float) -> float:
    return speed_mps * KPH_PER_MPS
