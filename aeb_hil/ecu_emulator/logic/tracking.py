"""Radar object confirmation: an object is used only once consecutive updates agree.

A frame passes CRC-8 and the alive-counter window by chance about once in 1,400 random
payloads (1/256 x 3/16), so a single corrupted frame can describe a phantom vehicle on a
collision course; the fuzzer (benchmarks/fuzz_ecu.py) showed exactly that. Production radar
ECUs only act on confirmed tracks. Here an object (sensor, object id) is confirmed after
``confirm_updates`` updates from distinct frames, each consistent with the previous one:

- position: |measured - (previous + relative velocity x dt)| <= ``position_tolerance_m`` per
  axis (generous: the reported point is the target's nearest *visible* point, which jumps from
  one corner to another as the view opens up);
- velocity: |change| <= ``max_rel_accel_mps2`` x dt + ``velocity_tolerance_mps`` per axis.

An inconsistent update of a confirmed track is an outlier: it is counted and ignored (a replay
or a corrupted frame must not break a real track); of an unconfirmed track it starts over. A
track not updated consistently for ``max_age_s`` is dropped. The cost is one radar cycle of
latency when a target first appears.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from aeb_hil.dbc.enums import RadarSensor


@dataclass(frozen=True, slots=True)
class TrackerParams:
    confirm_updates: int = 2  # consistent updates (distinct frames) before an object is used
    position_tolerance_m: float = 5.0  # about a vehicle length: visible-point jumps
    velocity_tolerance_mps: float = 3.0
    max_rel_accel_mps2: float = 20.0  # two vehicles braking/accelerating hard at once
    max_age_s: float = 0.16  # a 50 ms radar: three missed cycles
    use_within_s: float = 0.07  # a confirmed track reaches the logic only this long after its
    # last update (one 50 ms radar cycle and some jitter): an object the radar stopped reporting
    # is not braked for on its last, ageing position (issue 13: a ghost ends with its frames)

    def __post_init__(self) -> None:
        if self.confirm_updates < 1:
            raise ValueError("confirm_updates must be >= 1")
        for name in (
            "position_tolerance_m",
            "velocity_tolerance_mps",
            "max_rel_accel_mps2",
            "max_age_s",
            "use_within_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0")


@dataclass(frozen=True, slots=True)
class Observation:
    """One radar object as a frame reported it (ego frame, see ``ecu.RadarObject``)."""

    sensor: RadarSensor
    object_id: int
    time_s: float  # arrival of the frame
    dx_m: float
    dy_m: float
    vx_rel_mps: float
    vy_rel_mps: float


@dataclass(frozen=True, slots=True)
class Track:
    last: Observation
    hits: int  # consistent updates so far


@dataclass(frozen=True, slots=True)
class TrackerState:
    tracks: tuple[tuple[tuple[int, int], Track], ...] = ()
    outliers: int = 0


def consistent(prev: Observation, obs: Observation, params: TrackerParams) -> bool:
    dt = obs.time_s - prev.time_s
    if dt <= 0.0:
        return False
    px = prev.dx_m + prev.vx_rel_mps * dt
    py = prev.dy_m + prev.vy_rel_mps * dt
    dv = params.max_rel_accel_mps2 * dt + params.velocity_tolerance_mps
    return (
        abs(obs.dx_m - px) <= params.position_tolerance_m
        and abs(obs.dy_m - py) <= params.position_tolerance_m
        and abs(obs.vx_rel_mps - prev.vx_rel_mps) <= dv
        and abs(obs.vy_rel_mps - prev.vy_rel_mps) <= dv
    )


def update_tracks(
    state: TrackerState,
    observations: Iterable[Observation],
    now_s: float,
    params: TrackerParams,
) -> tuple[TrackerState, tuple[Observation, ...]]:
    """Fold the new observations in; return the state and the confirmed objects' latest data."""
    tracks = dict(state.tracks)
    outliers = state.outliers
    for obs in observations:
        key = (int(obs.sensor), obs.object_id)
        track = tracks.get(key)
        if track is None or obs.time_s - track.last.time_s > params.max_age_s:
            tracks[key] = Track(obs, 1)
        elif obs.time_s <= track.last.time_s:
            continue  # the same frame again
        elif consistent(track.last, obs, params):
            tracks[key] = Track(obs, track.hits + 1)
        elif track.hits >= params.confirm_updates:
            outliers += 1  # keep the confirmed track; it ages out if the outliers persist
        else:
            tracks[key] = Track(obs, 1)
    kept = tuple(
        (key, tr)
        for key, tr in sorted(tracks.items())
        if now_s - tr.last.time_s <= params.max_age_s
    )
    confirmed = tuple(
        tr.last
        for _, tr in kept
        if tr.hits >= params.confirm_updates and now_s - tr.last.time_s <= params.use_within_s
    )
    return TrackerState(kept, outliers), confirmed
