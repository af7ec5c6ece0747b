"""The part of OpenDRIVE 1.x a LanePosition needs: straight roads with constant-width lanes.

A road's reference line is a sequence of planView geometries; only ``line`` is evaluated. Arcs,
spirals and polynomials are read but refused when a position actually lies on one, so a junction
full of arcs is fine as long as nothing is placed on it. Lane widths must be constant (only the
``a`` coefficient of ``width``); so must a ``laneOffset``. Elevation and superelevation are ignored
(the scenario is planar).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from aeb_hil.hil_runner.xosc.tree import Node, XoscError, parse_file

_S_TOLERANCE_M = 1e-6


def normalize_angle(angle: float) -> float:
    """``angle`` in [-pi, pi]."""
    return math.remainder(angle, math.tau)


@dataclass(frozen=True, slots=True)
class LanePoint:
    """A point on a lane: global position, the road's reference heading there, the lane width."""

    x_m: float
    y_m: float
    road_heading_rad: float
    lane_width_m: float


@dataclass(frozen=True, slots=True)
class _Geometry:
    s: float
    x: float
    y: float
    hdg: float
    length: float
    kind: str
    node: Node


@dataclass(frozen=True, slots=True)
class _Road:
    id: str
    length: float
    geometries: tuple[_Geometry, ...]
    lane_offsets: tuple[Node, ...]
    sections: tuple[tuple[float, Node], ...]
    node: Node


def _float(node: Node, attr: str, default: float | None = None) -> float:
    text = node.attrib.get(attr)
    if text is None:
        if default is None:
            raise node.error(f"missing attribute {attr!r}")
        return default
    try:
        value = float(text)
    except ValueError:
        raise node.error(f"{attr}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise node.error(f"{attr}={text!r} is not finite")
    return value


def _constant(node: Node, what: str) -> float:
    """The ``a`` of a cubic ``a + b ds + c ds^2 + d ds^3`` record whose b, c, d must be 0."""
    if any(_float(node, k, 0.0) != 0.0 for k in ("b", "c", "d")):
        raise node.error(f"only constant {what} is supported (b, c and d must be 0)")
    return _float(node, "a")


class RoadNetwork:
    """The roads of one .xodr file, evaluated lazily where positions use them."""

    def __init__(self, path: Path, referrer: Node | None = None) -> None:
        self.path = path
        root = parse_file(path, referrer)
        if root.tag != "OpenDRIVE":
            raise root.error("not an OpenDRIVE file (root element is not <OpenDRIVE>)")
        self.roads: dict[str, _Road] = {}
        for road in root.findall("road"):
            self.roads[road.attrib.get("id", "")] = self._road(road)

    @staticmethod
    def _road(road: Node) -> _Road:
        plan = road.require("planView")
        geometries = []
        for geo in plan.findall("geometry"):
            shapes = [c.tag for c in geo.children]
            if len(shapes) != 1:
                raise geo.error("expected exactly one geometry shape element")
            geometries.append(
                _Geometry(
                    _float(geo, "s"),
                    _float(geo, "x"),
                    _float(geo, "y"),
                    _float(geo, "hdg"),
                    _float(geo, "length"),
                    shapes[0],
                    geo,
                )
            )
        if not geometries:
            raise plan.error("road has no geometry")
        lanes = road.require("lanes")
        sections = tuple((_float(sec, "s"), sec) for sec in lanes.findall("laneSection"))
        if not sections:
            raise lanes.error("road has no laneSection")
        return _Road(
            road.attrib.get("id", ""),
            _float(road, "length"),
            tuple(sorted(geometries, key=lambda g: g.s)),
            tuple(lanes.findall("laneOffset")),
            tuple(sorted(sections, key=lambda p: p[0])),
            road,
        )

    def lane_point(
        self, road_id: str, lane_id: int, s: float, offset: float, at: Node
    ) -> LanePoint:
        """The point ``offset`` metres left of the centre of lane ``lane_id`` at ``s`` of a road.

        ``at`` is the OpenSCENARIO element asking (its file and line locate errors of the query;
        errors of the road itself point into the .xodr).
        """
        road = self.roads.get(road_id)
        if road is None:
            known = ", ".join(sorted(self.roads, key=lambda r: (len(r), r)))
            raise at.error(f"road {road_id!r} not in {self.path} (roads: {known})")
        if not -_S_TOLERANCE_M <= s <= road.length + _S_TOLERANCE_M:
            raise at.error(f"s={s:g} is outside road {road_id} (length {road.length:g} m)")
        t_center, width = self._lane_center(road, lane_id, s, at)
        x, y, hdg = self._reference(road, s, at)
        t = t_center + offset
        return LanePoint(x - t * math.sin(hdg), y + t * math.cos(hdg), hdg, width)

    def _reference(self, road: _Road, s: float, at: Node) -> tuple[float, float, float]:
        """The reference line's point and heading at ``s``."""
        geo = next(g for g in reversed(road.geometries) if g.s <= s + _S_TOLERANCE_M)
        if geo.kind != "line":
            where = f"{at.file}:{at.line}"
            raise XoscError(
                geo.node.file,
                geo.node.line,
                f"road {road.id} geometry <{geo.kind}>",
                f"only straight <line> geometry is supported (used by {at.tag} at {where})",
            )
        ds = s - geo.s
        return geo.x + ds * math.cos(geo.hdg), geo.y + ds * math.sin(geo.hdg), geo.hdg

    @staticmethod
    def _lane_center(road: _Road, lane_id: int, s: float, at: Node) -> tuple[float, float]:
        """Lateral position (t) of the centre of ``lane_id`` and its width, at ``s``."""
        if lane_id == 0:
            raise at.error("laneId 0 is the centre lane, which has no width")
        offset = 0.0
        for lane_offset in road.lane_offsets:
            if _float(lane_offset, "s") <= s + _S_TOLERANCE_M:
                offset = _constant(lane_offset, "laneOffset")
        section_s, section = next(p for p in reversed(road.sections) if p[0] <= s + _S_TOLERANCE_M)
        side = section.find("right" if lane_id < 0 else "left")
        lanes = {} if side is None else {int(_float(n, "id")): n for n in side.findall("lane")}
        sign = -1 if lane_id < 0 else 1
        t = offset
        for k in range(1, abs(lane_id) + 1):
            lane = lanes.get(sign * k)
            if lane is None:
                raise at.error(f"road {road.id} has no lane {sign * k} at s={s:g}")
            width = RoadNetwork._width(lane, s - section_s)
            if k < abs(lane_id):
                t += sign * width
        return t + sign * width / 2, width

    @staticmethod
    def _width(lane: Node, ds: float) -> float:
        records = [
            w for w in lane.findall("width") if _float(w, "sOffset", 0.0) <= ds + _S_TOLERANCE_M
        ]
        if not records:
            raise lane.error("lane has no width record here")
        return _constant(records[-1], "lane width")
