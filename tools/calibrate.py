"""Calibrate the simulated commercial radar AEB against the paper's result maps.

The paper tuned its undisclosed parameters (δ(v), Level A/B/C, v_a, v_b) so that its simulated
radar AEB reproduced the real system's open- and obstructed-field result maps (figures
``fig:openfield`` and ``fig:obsfield``, data in :mod:`tools.paper_maps`). This script does the
same for the emulator and prints how well the committed defaults agree.

Usage (from the repository root)::

    python tools/calibrate.py                 # closed-loop agreement of the committed defaults
    python tools/calibrate.py --seeds 0 1 2   # ... for several seeds (cells that flip are listed)
    python tools/calibrate.py --connected     # also Type A / Type B obstructed maps, mu 0.85/0.4
    python tools/calibrate.py --search        # screen a parameter grid, verify the best ones

The agreement is always measured closed-loop: the same runs ``hil sweep --grid paper --system
radar`` makes (``hil_runner.sweep``, inprocess mode, one process per core). ``--search`` first
screens candidates with a fast model (below) and then verifies the best ones closed-loop, with
the candidate parameters installed in each worker process (``EcuNode`` parameters and the
plant's building corner); the committed defaults are whatever was chosen and written into the
parameter dataclasses, never read from this script.

Screening model (search only, documented approximation): the trigger time of every cell is
computed exactly as in the loop but noise-free and at constant speed: the plant's own radar
models (``plant.sensors.radar_detect`` with the default radars, the intersection's building)
every 50 ms radar cycle, fed to the ECU's own ``radar_min_ttc`` (activation criteria, eq.
5.7-5.11); the braking after the trigger is a dead time of 45 ms plus a first-order lag of 55 ms
on the staged request, limited to 0.96·μ·g (fitted to the plant's brake response in the closed
loop), and the collision test is the two rectangles on the constant-speed target. It agrees
with the closed loop on all but a few borderline cells, which is why the final word is the loop.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from aeb_hil.ecu_emulator.logic.activation import ActivationParams  # noqa: E402
from aeb_hil.ecu_emulator.logic.ecu import EcuParams  # noqa: E402
from aeb_hil.ecu_emulator.logic.radar_aeb import RadarAebParams  # noqa: E402
from aeb_hil.ecu_emulator.logic.ttc import TtcParams  # noqa: E402
from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402
from aeb_hil.hil_runner.sweep import grid_scenarios, sweep  # noqa: E402
from aeb_hil.plant import world  # noqa: E402
from tools.paper_maps import PAPER_MAPS, SPEEDS_KPH, Grid  # noqa: E402

KMH_TO_MPS = 1.0 / 3.6
FIELDS = ("open", "obstructed")
Record = dict[str, Any]


def out(line: str = "") -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


# --- the calibrated parameters ---------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Calibration:
    """Every parameter this script calibrates (SI units)."""

    vy_min_mps: float
    delta_speed_points_mps: tuple[float, ...]
    delta_values_s: tuple[float, ...]
    level_a_mps2: float
    level_b_mps2: float
    level_c_mps2: float
    speed_a_mps: float
    speed_b_mps: float
    stage_from_start_speed: bool
    corner_x_m: float
    corner_y_m: float

    @classmethod
    def defaults(cls) -> Calibration:
        """The committed defaults of the parameter dataclasses and the plant's world."""
        act, ttc, radar = ActivationParams(), TtcParams(), RadarAebParams()
        return cls(
            vy_min_mps=act.target_vy_min_mps,
            delta_speed_points_mps=ttc.delta_speed_points_mps,
            delta_values_s=ttc.delta_values_s,
            level_a_mps2=radar.level_a_mps2,
            level_b_mps2=radar.level_b_mps2,
            level_c_mps2=radar.level_c_mps2,
            speed_a_mps=radar.speed_a_mps,
            speed_b_mps=radar.speed_b_mps,
            stage_from_start_speed=radar.stage_from_start_speed,
            corner_x_m=world.DEFAULT_BUILDING_CORNER_X_M,
            corner_y_m=world.DEFAULT_BUILDING_CORNER_Y_M,
        )

    def apply(self, params: EcuParams) -> EcuParams:
        """``params`` with this calibration's ECU parameters."""
        return dataclasses.replace(
            params,
            activation=dataclasses.replace(params.activation, target_vy_min_mps=self.vy_min_mps),
            ttc=dataclasses.replace(
                params.ttc,
                delta_speed_points_mps=self.delta_speed_points_mps,
                delta_values_s=self.delta_values_s,
            ),
            radar=dataclasses.replace(
                params.radar,
                level_a_mps2=self.level_a_mps2,
                level_b_mps2=self.level_b_mps2,
                level_c_mps2=self.level_c_mps2,
                speed_a_mps=self.speed_a_mps,
                speed_b_mps=self.speed_b_mps,
                stage_from_start_speed=self.stage_from_start_speed,
            ),
        )

    def describe(self) -> list[str]:
        deltas = ", ".join(
            f"{p / KMH_TO_MPS:g} km/h: {d:g} s"
            for p, d in zip(self.delta_speed_points_mps, self.delta_values_s, strict=True)
        )
        stage = "speed at brake start" if self.stage_from_start_speed else "current speed"
        return [
            f"  |vy| threshold     {self.vy_min_mps:.4f} m/s "
            f"({self.vy_min_mps / KMH_TO_MPS:g} km/h)",
            f"  delta(v)           {deltas}",
            f"  Level A / B / C    {self.level_a_mps2:g} / {self.level_b_mps2:g} / "
            f"{self.level_c_mps2:g} m/s^2",
            f"  v_b / v_a          {self.speed_b_mps / KMH_TO_MPS:g} / "
            f"{self.speed_a_mps / KMH_TO_MPS:g} km/h (stage from the {stage})",
            f"  building corner    x = {self.corner_x_m:g} m, y = {self.corner_y_m:g} m",
        ]


# --- closed loop -----------------------------------------------------------------------------
def _run_calibrated(item: tuple[Scenario, Calibration]) -> Record:
    """One inprocess run with this calibration instead of the defaults."""
    from aeb_hil.ecu_emulator.node import make_params
    from aeb_hil.hil_runner.sim import run_inprocess

    scenario, cal = item
    return run_inprocess(
        scenario,
        ecu_params=cal.apply(make_params(scenario.system)),
        plant_overrides={
            "building_corner_x_m": cal.corner_x_m,
            "building_corner_y_m": cal.corner_y_m,
        },
    ).record


def closed_loop(
    scenarios: Sequence[Scenario], jobs: int, cal: Calibration | None = None
) -> list[Record]:
    """Run ``scenarios`` closed-loop; ``cal=None`` (or the defaults) = the plain sweep."""
    if cal is None or cal == Calibration.defaults():
        return sweep(scenarios, jobs=jobs)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(_run_calibrated, [(s, cal) for s in scenarios], chunksize=4))


def paper_scenarios(
    system: str, fields: Iterable[str], seed: int, mu: float = 0.85
) -> list[Scenario]:
    return grid_scenarios(
        "paper", systems=[system], fields=list(fields), mus=[mu], base=Scenario(seed=seed)
    )


def grid_of(records: Iterable[Record], field: str) -> Grid:
    """12 x 12 collision grid [ego][target] of one field from sweep records (a run that
    raised counts as a collision; :func:`report_errors` lists them)."""
    cells = {
        (float(r["ego_kph"]), float(r["target_kph"])): bool(r.get("collision", True))
        for r in records
        if r.get("field") == field
    }
    return tuple(tuple(cells[(e, t)] for t in SPEEDS_KPH) for e in SPEEDS_KPH)


def agreement(ours: Grid, paper: Grid) -> int:
    return sum(
        a == b for ra, rb in zip(ours, paper, strict=True) for a, b in zip(ra, rb, strict=True)
    )


def mismatches(ours: Grid, paper: Grid) -> list[tuple[float, float, bool]]:
    """(ego km/h, target km/h, paper collision) of every cell that differs."""
    return [
        (e, t, paper[i][j])
        for i, e in enumerate(SPEEDS_KPH)
        for j, t in enumerate(SPEEDS_KPH)
        if ours[i][j] != paper[i][j]
    ]


def render(ours: Grid, paper: Grid | None = None, title: str = "") -> list[str]:
    """Character grids: X = collision, . = avoided; beside the paper, mismatches as
    ``!`` (collision, paper avoided) and ``o`` (avoided, paper collision)."""
    head = "".join(f"{t:>3.0f}" for t in SPEEDS_KPH)
    lines = [title] if title else []
    if paper is None:
        lines.append(f"ego\\tgt {head}")
        for i, e in enumerate(SPEEDS_KPH):
            lines.append(f"{e:>7.0f} " + "".join(f"{'X' if c else '.':>3}" for c in ours[i]))
        return lines
    lines.append(f"ego\\tgt {head}   |{head}")
    lines.append(f"{'':8}{'paper':^36}   |{'ours':^36}")
    for i, e in enumerate(SPEEDS_KPH):
        ref = "".join(f"{'X' if c else '.':>3}" for c in paper[i])
        row = ""
        for a, b in zip(ours[i], paper[i], strict=True):
            row += f"{('X' if a else '.') if a == b else ('!' if a else 'o'):>3}"
        lines.append(f"{e:>7.0f} {ref}   |{row}")
    return lines


def report_errors(records: Iterable[Record]) -> None:
    """Runs that raised count as collisions in the grids: list them loudly."""
    for r in records:
        if "error" in r:
            out(
                f"  ERROR {r.get('system')} {r.get('field')} ego {r.get('ego_kph')} / target "
                f"{r.get('target_kph')} seed {r.get('seed')}: {r['error']}"
            )


def report_radar(records_by_seed: dict[int, list[Record]]) -> dict[str, int]:
    """Print the agreement of the radar maps; returns the matches per field (first seed)."""
    first = next(iter(records_by_seed))
    for records in records_by_seed.values():
        report_errors(records)
    result: dict[str, int] = {}
    for field in FIELDS:
        paper = PAPER_MAPS[field]
        ours = grid_of(records_by_seed[first], field)
        n = agreement(ours, paper)
        result[field] = n
        out()
        for line in render(ours, paper, f"{field} field, seed {first}: {n}/144 cells agree"):
            out(line)
        for e, t, paper_hit in mismatches(ours, paper):
            verdict = (
                "paper: collision, ours: avoided"
                if paper_hit
                else "paper: avoided, ours: collision"
            )
            out(f"  mismatch ego {e:g} / target {t:g} km/h ({verdict})")
        for seed, records in records_by_seed.items():
            if seed == first:
                continue
            other = grid_of(records, field)
            flips = [
                (SPEEDS_KPH[i], SPEEDS_KPH[j])
                for i in range(12)
                for j in range(12)
                if other[i][j] != ours[i][j]
            ]
            out(
                f"  seed {seed}: {agreement(other, paper)}/144 agree; cells differing from "
                f"seed {first}: {', '.join(f'{e:g}/{t:g}' for e, t in flips) or 'none'}"
            )
    return result


# --- screening model (search) ----------------------------------------------------------------
_LEAD_S = world.DEFAULT_LEAD_TIME_S
_RADAR_PERIOD_S = 0.05
_BRAKE_DEAD_TIME_S = 0.045
_BRAKE_LAG_S = 0.055
_BRAKE_LIMIT_OF_MU_G = 0.96


def _trigger_time(args: tuple[Calibration, str, float, float]) -> float:
    """First radar cycle (s from the start) whose objects give TTC < 1.5 s; inf if none."""
    from aeb_hil.ecu_emulator.logic.ecu import RadarObject, radar_min_ttc
    from aeb_hil.plant import sensors
    from aeb_hil.plant.vehicle import VehicleParams

    cal, field, ego_kph, target_kph = args
    params = cal.apply(EcuParams())
    vp = VehicleParams()
    ve, vt = ego_kph * KMH_TO_MPS, target_kph * KMH_TO_MPS
    sc = world.ScenarioParams(
        ego_speed_mps=ve,
        target_speed_mps=vt,
        field=world.Field(field),
        building_corner_x_m=cal.corner_x_m,
        building_corner_y_m=cal.corner_y_m,
        ego_length_m=vp.length_m,
        ego_width_m=vp.width_m,
        target_length_m=vp.length_m,
        target_width_m=vp.width_m,
    )
    ego0, target0 = world.initial_poses(sc)
    radars = [
        dataclasses.replace(r, sigma_pos_m=0.0, sigma_vel_mps=0.0) for r in sensors.DEFAULT_RADARS
    ]
    rng = np.random.default_rng(0)  # unused: noise-free radars
    for k in range(1, round((_LEAD_S + 1.0) / _RADAR_PERIOD_S)):
        t = k * _RADAR_PERIOD_S
        ego = dataclasses.replace(ego0, x_m=ego0.x_m + ve * t)
        target = dataclasses.replace(target0, y_m=target0.y_m + vt * t)
        objects = tuple(
            RadarObject(o.sensor, o.object_id, o.dx_m, o.dy_m, o.vx_rel_mps, o.vy_rel_mps)
            for r in radars
            for o in sensors.radar_detect(
                r, ego, [target], (ve, 0.0), [(0.0, vt)], sc.intersection, rng
            )
        )
        ttc = radar_min_ttc(objects, ve, params)
        if ttc is not None and ttc < params.radar.ttc_brake_s:
            return t
    return math.inf


def _collides(
    ve: np.ndarray, vt: np.ndarray, t_trig: np.ndarray, cal: Calibration, mu: float, vp: Any
) -> np.ndarray:
    """Vectorised braking model (module docstring): collision per element."""
    h = 0.001
    half_w, length = 0.5 * vp.width_m, vp.length_m
    half_l = 0.5 * vp.length_m
    front = -half_w - ve * _LEAD_S + ve * t_trig
    v = ve.copy()
    a = np.zeros_like(ve)
    t = t_trig.copy()
    limit = _BRAKE_LIMIT_OF_MU_G * mu * 9.81
    decay = math.exp(-h / _BRAKE_LAG_S)
    hit = np.zeros(ve.shape, dtype=bool)
    done = np.zeros(ve.shape, dtype=bool)
    start_c = ve <= cal.speed_b_mps
    start_a = ve > cal.speed_a_mps
    for _ in range(int(12.0 / h)):
        yc = vt * (t - _LEAD_S)
        now = (front >= -half_w) & (front - length <= half_w) & (np.abs(yc) <= half_l + half_w)
        hit |= now & ~done
        done |= now | (yc - half_l > half_w) | (v <= 0.0)
        if done.all():
            break
        tb = t - t_trig - _BRAKE_DEAD_TIME_S
        if cal.stage_from_start_speed:
            stage_c, stage_a = start_c, start_a
        else:
            stage_c, stage_a = v <= cal.speed_b_mps, v > cal.speed_a_mps
        stage_b_level = np.where(tb < 0.3, cal.level_a_mps2, cal.level_b_mps2)
        level = np.where(
            stage_c, cal.level_c_mps2, np.where(stage_a, cal.level_a_mps2, stage_b_level)
        )
        cmd = np.where(tb >= 0.0, np.minimum(level, limit), 0.0)
        a = cmd + (a - cmd) * decay
        v = np.maximum(0.0, v - a * h)
        front = front + v * h
        t = t + h
    return hit


def screen(cal: Calibration, triggers: dict[str, np.ndarray], mu: float = 0.85) -> dict[str, Grid]:
    from aeb_hil.plant.vehicle import VehicleParams

    vp = VehicleParams()
    ve = np.array([e * KMH_TO_MPS for e in SPEEDS_KPH for _ in SPEEDS_KPH])
    vt = np.array([t * KMH_TO_MPS for _ in SPEEDS_KPH for t in SPEEDS_KPH])
    grids: dict[str, Grid] = {}
    for field, trig in triggers.items():
        finite = np.isfinite(trig)
        hit = np.ones(trig.shape, dtype=bool)
        if finite.any():
            hit[finite] = _collides(ve[finite], vt[finite], trig[finite], cal, mu, vp)
        grids[field] = tuple(tuple(bool(hit[i * 12 + j]) for j in range(12)) for i in range(12))
    return grids


def trigger_grid(cal: Calibration, field: str, pool: ProcessPoolExecutor) -> np.ndarray:
    cells = [(cal, field, e, t) for e in SPEEDS_KPH for t in SPEEDS_KPH]
    return np.array(list(pool.map(_trigger_time, cells, chunksize=12)))


def search(base: Calibration, jobs: int, verify: int, seed: int) -> None:
    """Screen a grid of corners and levels, verify the best ``verify`` candidates closed-loop."""
    corners = list(itertools.product((-2.5, -2.75, -3.0, -3.5), (-2.0, -2.25, -2.5, -2.75, -3.0)))
    levels = list(itertools.product((3.5, 3.75, 4.0), (7.0, 8.0, 9.0)))
    out(f"screening {len(corners)} corners x {len(levels)} (Level A, Level B) pairs ...")
    t0 = time.monotonic()
    scored: list[tuple[int, int, Calibration]] = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        open_trig = trigger_grid(base, "open", pool)
        for cx, cy in corners:
            cal_c = dataclasses.replace(base, corner_x_m=cx, corner_y_m=cy)
            trig = {"open": open_trig, "obstructed": trigger_grid(cal_c, "obstructed", pool)}
            for la, lb in levels:
                cal = dataclasses.replace(cal_c, level_a_mps2=la, level_b_mps2=lb)
                g = screen(cal, trig)
                n_open = agreement(g["open"], PAPER_MAPS["open"])
                n_obs = agreement(g["obstructed"], PAPER_MAPS["obstructed"])
                scored.append((n_open, n_obs, cal))
    scored.sort(key=lambda s: (s[0] == 144, s[1], s[0]), reverse=True)
    out(f"screened in {time.monotonic() - t0:.0f} s; best candidates (screening model):")
    for n_open, n_obs, cal in scored[:8]:
        out(
            f"  open {n_open}/144 obstructed {n_obs}/144: corner ({cal.corner_x_m:g}, "
            f"{cal.corner_y_m:g}) m, A {cal.level_a_mps2:g}, B {cal.level_b_mps2:g}"
        )
    for n_open, n_obs, cal in scored[:verify]:
        out()
        out(f"closed-loop verification (screening said {n_open} / {n_obs}):")
        for line in cal.describe():
            out(line)
        records = closed_loop(paper_scenarios("radar", FIELDS, seed), jobs, cal)
        report_radar({seed: records})


# --- connected systems -----------------------------------------------------------------------
def report_connected(jobs: int, seed: int) -> None:
    """Type A and Type B over the obstructed grid at mu 0.85 and 0.4 (map mu = true mu)."""
    for mu in (0.85, 0.4):
        scenarios = [
            s
            for system in ("radar", "type-a", "type-b")
            for s in grid_scenarios(
                "paper", systems=[system], fields=["obstructed"], mus=[mu], base=Scenario(seed=seed)
            )
        ]
        records = sweep(scenarios, jobs=jobs)
        report_errors(records)
        for system in ("radar", "type-a", "type-b"):
            grid = grid_of((r for r in records if r["system"] == system), "obstructed")
            avoided = sum(not c for row in grid for c in row)
            out()
            for line in render(grid, title=f"{system}, obstructed, mu {mu}: {avoided}/144 avoided"):
                out(line)


# --- CLI -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-j", "--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds to run (default 0)")
    p.add_argument("--connected", action="store_true", help="also Type A/B obstructed maps")
    p.add_argument("--search", action="store_true", help="screen and verify a parameter grid")
    p.add_argument("--verify", type=int, default=2, help="candidates verified closed-loop")
    return p


def main(argv: Sequence[str] | None = None, write: Callable[[str], None] = out) -> int:
    args = build_parser().parse_args(argv)
    if args.jobs < 1:
        write("error: -j must be at least 1")
        return 2
    t0 = time.monotonic()
    cal = Calibration.defaults()
    write("committed calibration:")
    for line in cal.describe():
        write(line)
    if args.search:
        search(cal, args.jobs, args.verify, args.seeds[0])
        write(f"\nruntime {time.monotonic() - t0:.0f} s")
        return 0
    by_seed = {
        seed: closed_loop(paper_scenarios("radar", FIELDS, seed), args.jobs) for seed in args.seeds
    }
    result = report_radar(by_seed)
    write("")
    write(
        f"paper agreement (seed {args.seeds[0]}): open {result['open']}/144, obstructed "
        f"{result['obstructed']}/144, overall {result['open'] + result['obstructed']}/288"
    )
    if args.connected:
        report_connected(args.jobs, args.seeds[0])
    write(
        f"runtime {time.monotonic() - t0:.0f} s "
        f"({len(args.seeds) * 288} radar runs, -j {args.jobs})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
