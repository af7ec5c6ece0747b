"""Ground truth of a run, and the rules that end it (pure; the plant node feeds them).

:class:`TruthRecorder` keeps one sample per plant step of what really happened (poses, speeds,
what the ECU commanded and what the brakes did), plus scalar metadata, and writes it as
``.npz`` for the runner, which judges the run from it (:mod:`aeb_hil.hil_runner.verdict`).

:func:`end_reason` says when a run is over: on collision; on the ego at rest where nothing can
hit it; once either vehicle has cleared the other's path while the AEB is not braking (a
braking ego is followed to standstill, so that where it stopped is known); at the end of a
nuisance case; or at the time limit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.world import collided, target_cleared
from aeb_hil.plant.world import ego_cleared as _ego_cleared

STOP_SPEED_MPS = 0.05  # the ego counts as stopped at or below this speed
NUISANCE_EXTRA_S = 3.0  # nuisance runs last the lead time plus this

TRUTH_KEYS = (
    "t_s",
    "ego_x_m",
    "ego_y_m",
    "ego_heading_rad",
    "ego_speed_mps",
    "ego_accel_mps2",
    "target_x_m",
    "target_y_m",
    "target_heading_rad",
    "target_speed_mps",
    "ego_front_to_conflict_m",
    "ego_front_to_path_m",
    "brake_request_active",
    "decel_request_mps2",
    "brake_pedal_cmd",
    "brake_pedal_applied",
    "throttle",
    "throttle_cut",
    "master_pressure_bar",
    "front_slip",
    "dut_brake_demand",  # the part of the brake demand (0..1) the DUT caused
    "ecu_state",  # AebState of the DUT's latest valid AEB_BrakeRequest (0 before any)
    "ecu_stage",  # AebStage of it
    "ecu_ttc_s",  # AEB_Status.Ttc of the latest valid status while TtcValid, else NaN
)


class TruthRecorder:
    """Samples of :data:`TRUTH_KEYS`, one per plant step, in order (kept as rows: one append
    per step, turned into columns once, at the end)."""

    def __init__(self) -> None:
        self._rows: list[tuple[float, ...]] = []

    def record(self, *values: float) -> None:
        """One sample: the values of :data:`TRUTH_KEYS`, in that order."""
        if len(values) != len(TRUTH_KEYS):
            raise ValueError(f"a sample has {len(TRUTH_KEYS)} values, got {len(values)}")
        self._rows.append(values)

    def __len__(self) -> int:
        return len(self._rows)

    def arrays(self) -> dict[str, np.ndarray]:
        table = np.asarray(self._rows, dtype=float).reshape(len(self._rows), len(TRUTH_KEYS))
        return {key: np.ascontiguousarray(table[:, i]) for i, key in enumerate(TRUTH_KEYS)}

    def save(self, path: Path, meta: Mapping[str, Any], *, compress: bool = True) -> None:
        """An ``.npz``; uncompressed for a file the runner reads at once (a tenth of the time,
        three times the size)."""
        data: dict[str, Any] = self.arrays()
        data["meta"] = np.asarray(json.dumps(dict(meta)))
        (np.savez_compressed if compress else np.savez)(path, **data)


def load_truth(path: Path) -> dict[str, Any]:
    """What :meth:`TruthRecorder.save` wrote: the arrays plus the metadata keys."""
    with np.load(path, allow_pickle=False) as data:
        truth: dict[str, Any] = {k: data[k] for k in data.files if k != "meta"}
        meta = json.loads(str(data["meta"]))
    truth.update(meta)
    return truth


@dataclass(frozen=True, slots=True)
class EndCheck:
    """What :func:`end_reason` looks at, at one step."""

    now_s: float
    ego_x_m: float
    ego_y_m: float
    target_x_m: float
    target_y_m: float
    poses: Callable[[], tuple[Pose, Pose]]  # (ego, target) rectangles, built only when needed
    ego_speed_mps: float
    ego_front_to_path_m: float  # > 0: the ego front is before the target's path
    aeb_engaged: bool  # the ECU requests braking (or a fresh pedal command is applied)
    tick: bool  # a tick of the ECU period: the clearance rules are checked at this rate
    nuisance: bool  # a variant that is not a collision course
    nuisance_end_s: float
    max_duration_s: float
    near_m: float  # centres further apart than this cannot touch


def end_reason(c: EndCheck) -> str | None:
    """Why the run ends at this step, or None to go on."""
    near = math.hypot(c.ego_x_m - c.target_x_m, c.ego_y_m - c.target_y_m) <= c.near_m
    stopped = c.ego_speed_mps <= STOP_SPEED_MPS
    if near and collided(*c.poses()):
        return "collision"
    if c.nuisance:
        # nuisance cases: no course to clear; watch until everything has played out
        return "scenario-end" if c.now_s >= c.nuisance_end_s else None
    if stopped and (c.ego_front_to_path_m > 0.0 or target_cleared(*c.poses())):
        return "ego-stopped"
    if c.tick and not c.aeb_engaged and target_cleared(*c.poses()):
        return "target-cleared"
    if c.tick and not c.aeb_engaged and _ego_cleared(*c.poses()):
        return "ego-cleared"
    if c.now_s >= c.max_duration_s:
        return "timeout"
    return None
