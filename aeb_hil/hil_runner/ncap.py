"""Euro NCAP 2026 CCCscp (car-to-car crossing, straight crossing path) as the protocol draws it.

Every number comes from the public scenario's own definitions (Vector's Euro NCAP 2026 set,
``OpenSCENARIO/NCAP/CA-FC_2026/CCCscp.xosc``, MPL-2.0), read as the OpenSCENARIO standard
defines its elements; the reader in :mod:`aeb_hil.hil_runner.xosc` turns the file itself into
the same world (tests/unit/test_ncap.py checks both against each other):

- lanes 3.5 m wide; the ego 4.358 x 1.815 m, the global vehicle target 4.023 x 1.712 m (the
  plant's vehicles are their bounding boxes, so the boxes' centres behind the front are what
  places them: the ego's front bumper and the target's side meet at the synchronisation point);
- synchronisation: the ego's front-bumper centre meets the target's near side 25 % of the
  target's length behind its front (``_Target_syncS``: the target's front is L/4 past the ego's
  lane centre), with the target in its lane centre;
- initial TTC 8 s (``Ego_initTTC``, the bench's default ``--lead-s``): the ego starts 8 s from
  the synchronisation point at its test speed; the target starts 80 % of ``v_target * 8 s``
  away (``_Target_initS``) and is synchronised to arrive with the ego, at its final speed for
  the last 3.5 s (``Target_steadyStateTTC``): :func:`aeb_hil.plant.world.target_profile`;
- impact side (``ImpactSide``): farside, the target from the ego's left, in the crossing
  road's near lane; nearside, from the right, in its far lane (right-hand traffic);
- the obstruction row on the target's side of the ego's road: one large parked car (4.418 x
  1.82 m) with its front 22.5 m - 1.5 m (farside) or + 1.5 m (nearside) before the target's
  path, two small ones (4.316 x 1.79 m) behind it, 1 m apart, their road-side edges in line,
  each 2 m plus half its width from the adjacent lane's centre line (0.25 m outside the lane);
  removed when either speed is above 60 km/h (the protocol's extended range).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from aeb_hil.plant.world import Side

LANE_WIDTH_M = 3.5
EGO_SIZE_M = (4.358, 1.815)  # length, width (Ego_length, Ego_width)
TARGET_SIZE_M = (4.023, 1.712)  # NCAP global vehicle target
LARGE_CAR_M = (4.418, 1.82)  # ObstructionVehicle_Large
SMALL_CAR_M = (4.316, 1.79)  # ObstructionVehicle_Small
INITIAL_TTC_S = 8.0
TARGET_STEADY_S = 3.5
TARGET_START_SHARE = 0.8  # "using 80% to reduce accelerations by SynchronizeAction"
IMPACT_FRACTION = 0.25
ROW_FRONT_BEFORE_PATH_M = 22.5  # the large car's front, before the target's path
ROW_SIDE_SHIFT_M = 1.5  # ... minus this for farside, plus for nearside
ROW_GAP_M = 1.0  # between the parked cars
ROW_LATERAL_M = 2.0  # from the adjacent lane's centre line to a parked car's near edge
OBSTRUCTION_MAX_KPH = 60.0  # the row is removed when either speed is above this

SIDES = ("farside", "nearside")
_IMPACT_SIDE = {"farside": 1, "nearside": -1}  # the file's ImpactSide


@dataclass(frozen=True, slots=True)
class ParkedCar:
    """One car of the obstruction row: its box centre (our frame), heading 0, size."""

    name: str
    x_m: float
    y_m: float
    length_m: float
    width_m: float

    def box(self) -> list[float]:
        """The plant's obstruction: [x, y, heading, length, width]."""
        return [self.x_m, self.y_m, 0.0, self.length_m, self.width_m]


def obstruction_row(side: str) -> tuple[ParkedCar, ...]:
    """The three parked cars of ``side`` in the plant's frame (the ego on y = 0 along +x, the
    target's path through the origin)."""
    impact = _impact_side(side)
    lane = LANE_WIDTH_M
    large_l, large_w = LARGE_CAR_M
    small_l, small_w = SMALL_CAR_M
    # LanePosition on the ego's lane: offset lane/2 + IS (lane/2 + 2 + W/2) from its centre
    y_large = 0.5 * lane + impact * (0.5 * lane + ROW_LATERAL_M + 0.5 * large_w)
    y_small = y_large + impact * (-0.5 * large_w + 0.5 * small_w)  # road-side edges in line
    front = -ROW_FRONT_BEFORE_PATH_M + impact * ROW_SIDE_SHIFT_M
    small_front = front - large_l - ROW_GAP_M
    small2_front = small_front - small_l - ROW_GAP_M
    return (
        ParkedCar("ObstructionVehicle_Large", front - 0.5 * large_l, y_large, large_l, large_w),
        ParkedCar("ObstructionVehicle_Small", small_front - 0.5 * small_l, y_small, *SMALL_CAR_M),
        ParkedCar("ObstructionVehicle_Small2", small2_front - 0.5 * small_l, y_small, *SMALL_CAR_M),
    )


def cccscp_world(ego_kph: float, target_kph: float, side: str) -> dict[str, Any]:
    """The plant's world of one CCCscp cell (:class:`aeb_hil.plant.config.PlantConfig` keys)."""
    impact = _impact_side(side)
    row: tuple[ParkedCar, ...] = ()
    if ego_kph <= OBSTRUCTION_MAX_KPH and target_kph <= OBSTRUCTION_MAX_KPH:
        row = obstruction_row(side)
    return {
        "target_from": str(Side.LEFT if impact > 0 else Side.RIGHT),
        "impact_fraction": IMPACT_FRACTION,
        "lane_width_m": LANE_WIDTH_M,
        "ego_length_m": EGO_SIZE_M[0],
        "ego_width_m": EGO_SIZE_M[1],
        "target_length_m": TARGET_SIZE_M[0],
        "target_width_m": TARGET_SIZE_M[1],
        "obstructions": [car.box() for car in row],
        "target_steady_s": TARGET_STEADY_S,
        "target_start_share": TARGET_START_SHARE,
    }


def _impact_side(side: str) -> int:
    try:
        return _IMPACT_SIDE[side]
    except KeyError:
        raise ValueError(f"impact_side: {side!r} is not one of {', '.join(SIDES)}") from None
