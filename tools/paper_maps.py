"""The paper's two radar-AEB result maps as data (figures ``fig:openfield`` and ``fig:obsfield``).

Source: /work/shared/reference/intersection-aeb-paper.tex, "Description of Open Field Case" and
"Description of Obstructed Field Case". Rows are the ego speed, columns the target speed, both
5, 10, ..., 60 km/h; green = collision avoided by the commercial radar AEB, red = collision.

The open-field figure is one green square: every cell avoided. The obstructed-field figure is
drawn as red rectangles in TikZ coordinates (x = column index 0..12 from target 5 km/h, y = 12
minus the row index from ego 5 km/h at the top):

* ``(5,8)-(12,0)``: target 30..60, ego 25..60;
* ``(4,5)-(5,4)``: target 25, ego 40;
* ``(3,4)-(5,3)``: target 20..25, ego 45;
* ``(2,3)-(5,2)``: target 15..25, ego 50;
* ``(1,2)-(5,1)`` and ``(0,2)-(1,1)``: target 5..25, ego 55;
* ``(1,1)-(5,0)`` and ``(0,1)-(1,0)``: target 5..25, ego 60.
"""

from __future__ import annotations

SPEEDS_KPH: tuple[float, ...] = tuple(float(v) for v in range(5, 61, 5))

Grid = tuple[tuple[bool, ...], ...]  # [ego row][target column], True = collision


def _obstructed_collision(ego_kph: float, target_kph: float) -> bool:
    if ego_kph >= 25 and target_kph >= 30:
        return True
    lowest_collided_target = {40.0: 25.0, 45.0: 20.0, 50.0: 15.0, 55.0: 5.0, 60.0: 5.0}
    low = lowest_collided_target.get(ego_kph)
    return low is not None and low <= target_kph <= 25


#: Open field: all 144 cells avoided.
OPEN_FIELD: Grid = tuple(tuple(False for _ in SPEEDS_KPH) for _ in SPEEDS_KPH)
#: Obstructed field: collision cells as listed in the module docstring.
OBSTRUCTED_FIELD: Grid = tuple(
    tuple(_obstructed_collision(e, t) for t in SPEEDS_KPH) for e in SPEEDS_KPH
)

PAPER_MAPS: dict[str, Grid] = {"open": OPEN_FIELD, "obstructed": OBSTRUCTED_FIELD}


def paper_collision(field: str, ego_kph: float, target_kph: float) -> bool:
    """The paper's verdict for one cell (True = collision)."""
    grid = PAPER_MAPS[field]
    return grid[SPEEDS_KPH.index(float(ego_kph))][SPEEDS_KPH.index(float(target_kph))]
