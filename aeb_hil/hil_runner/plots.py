"""Figures of one run and of a sweep (matplotlib, Agg only: nothing ever opens a window).

- :func:`run_figure` / :func:`plot_run`: the paper's two result plots of a run ("Simulation Testing
  Results": (a) desired vs actual deceleration over time, (b) ego velocity vs distance to the
  collision point) plus the brake pedal command over time;
- :func:`sweep_figures` / :func:`sweep_figure` / :func:`plot_sweep`: the paper's open/obstructed
  field result grids (Figures "Open Field Results" and "Obstructed Field Results"): one map per
  (system, field, mu, mu_map) group, green = avoided, red = collision (impact speed in km/h written
  in the cell), grey = the run failed or the cell is missing.

Orientation of the grid maps follows the paper: rows are ego speeds with the lowest at the TOP,
columns are target speeds with the lowest at the LEFT, column labels along the top edge.

Figures are built on :class:`matplotlib.figure.Figure` directly, never through ``pyplot``: no
global figure registry, no GUI backend, nothing to close. Saving goes through the Agg canvas.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.sweep import GRIDS, SCENARIO_GRID_PREFIX, scored, world_name
from aeb_hil.hil_runner.verdict import STOP_SPEED_MPS
from aeb_hil.plant.geometry import Pose, rectangle_corners
from aeb_hil.units import GRAVITY_MPS2, KPH_PER_MPS

G_MPS2 = GRAVITY_MPS2  # friction-limited deceleration mu * g, as the models compute it

SAVE_DPI = 110
SAVE_FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
SERIES_KEYS = (
    "t_s",
    "ego_speed_mps",
    "ego_front_to_conflict_m",
    "decel_request_mps2",
    "ego_decel_mps2",
    "brake_pedal_cmd",
)
# drawn when present (results written before they existed lack them)
OPTIONAL_SERIES_KEYS = (
    "ecu_state",
    "ecu_stage",
    "ecu_ttc_s",
    "target_to_path_m",
    "ego_x_m",
    "target_x_m",
    "target_y_m",
    "target_heading_rad",
)
PLAN_KEYS = ("ego_x_m", "target_x_m", "target_y_m", "target_heading_rad")

# cell categories of a grid map, in colour-map order
AVOIDED, COLLISION, NO_RESULT = 0, 1, 2
GREEN, RED, GREY = "#43a047", "#e53935", "#bdbdbd"
GRID_CMAP = ListedColormap([GREEN, RED, GREY])

GroupKey = tuple[Any, Any, Any, Any]


# --------------------------------------------------------------------------------------- helpers
def _num(value: Any, fmt: str, none: str = "-") -> str:
    if value is None:
        return none
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return none if math.isnan(number) else format(number, fmt)


def verdict_text(record: Mapping[str, Any]) -> str:
    """``PASS: AVOIDED``, ``FAIL: collision at 23.4 km/h``, ``INVALID: ...`` or ``ERROR``;
    results written before verdicts existed: ``AVOIDED`` or ``COLLISION at 23.4 km/h``."""
    if "error" in record:
        return "ERROR"
    if record.get("collision"):
        happened = f"COLLISION at {_num(record.get('impact_speed_kph'), '.1f')} km/h"
    else:
        happened = "AVOIDED"
    verdict = record.get("verdict")
    if verdict is None:
        return happened
    if verdict == "PASS":
        return f"PASS: {happened}"
    return f"{verdict}: {record.get('verdict_reason') or happened}"


def scenario_text(record: Mapping[str, Any]) -> str:
    """``radar, obstructed field, μ=0.85 (map 0.6), ego 60 km/h, target 60 km/h``."""
    mu = record.get("mu")
    mu_map = record.get("mu_map")
    map_text = "" if mu_map is None or mu_map == mu else f" (map {_num(mu_map, 'g')})"
    side = record.get("impact_side")
    where = f"CCCscp {side}" if side else f"{record.get('field', '?')} field"
    source = record.get("openscenario")
    if isinstance(source, Mapping) and source.get("file"):
        where = f"{Path(str(source['file'])).name}"
    return (
        f"{record.get('system', '?')}, {where}, "
        f"μ={_num(mu, 'g', '?')}{map_text}, ego {_num(record.get('ego_kph'), 'g', '?')} km/h, "
        f"target {_num(record.get('target_kph'), 'g', '?')} km/h"
    )


def save_figure(fig: Figure, path: Path, dpi: int = SAVE_DPI) -> None:
    """Write ``fig`` as PNG, SVG or PDF chosen by the suffix of ``path``."""
    fmt = SAVE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise HilError(f"{path}: unknown image format (use {', '.join(SAVE_FORMATS)})")
    FigureCanvasAgg(fig)
    fig.savefig(path, format=fmt, dpi=dpi)


def series_arrays(record: Mapping[str, Any]) -> dict[str, npt.NDArray[np.float64]]:
    """The run's time series as float arrays; :class:`HilError` if absent or malformed."""
    series = record.get("series")
    if not isinstance(series, Mapping):
        raise HilError("run record has no time series ('series')")
    missing = [k for k in SERIES_KEYS if k not in series]
    if missing:
        raise HilError(f"run series lacks {', '.join(missing)}")
    out: dict[str, npt.NDArray[np.float64]] = {}
    for key in (*SERIES_KEYS, *(k for k in OPTIONAL_SERIES_KEYS if k in series)):
        values = series[key]
        try:
            arr = np.asarray([math.nan if v is None else v for v in values], dtype=np.float64)
        except (TypeError, ValueError):
            raise HilError(f"run series {key!r} is not a list of numbers") from None
        if arr.ndim != 1:
            raise HilError(f"run series {key!r} is not a flat list")
        out[key] = arr
    lengths = {arr.size for arr in out.values()}
    if len(lengths) != 1:
        raise HilError(f"run series have different lengths ({sorted(lengths)})")
    if lengths == {0}:
        raise HilError("run series are empty")
    return out


# ------------------------------------------------------------------------------------------ runs
def _first_index_at_or_below(values: npt.NDArray[np.float64], limit: float) -> int | None:
    hits = np.flatnonzero(values <= limit)
    return int(hits[0]) if hits.size else None


def run_figure(record: Mapping[str, Any]) -> Figure:
    """Figure of one run: decel request vs actual, speed vs distance, brake pedal command."""
    s = series_arrays(record)
    t, dist = s["t_s"], s["ego_front_to_conflict_m"]
    collision = bool(record.get("collision"))

    plan = all(k in s for k in PLAN_KEYS) and "ego_length_m" in record
    fig = Figure(figsize=(18.0 if plan else 13.0, 7.2), layout="constrained")
    ratios = (1.0, 1.0, 0.9) if plan else (1.0, 1.0)
    grid = fig.add_gridspec(2, len(ratios), width_ratios=ratios, height_ratios=(1.6, 1.0))
    ax_decel = fig.add_subplot(grid[0, 0])
    ax_pedal = fig.add_subplot(grid[1, 0], sharex=ax_decel)
    ax_speed = fig.add_subplot(grid[:, 1])
    if plan:
        _plan_panel(fig.add_subplot(grid[:, 2]), s, record)

    # where braking started: the record's distance (ego front to conflict point at the first
    # brake request), located on the series as the first sample at or past that distance
    brake_d = record.get("brake_start_distance_m")
    brake_i = None if brake_d is None else _first_index_at_or_below(dist, float(brake_d))
    # where the ego stopped: first sample at or below the verdict's standstill speed
    stop_i = _first_index_at_or_below(s["ego_speed_mps"], STOP_SPEED_MPS)
    if stop_i is None and record.get("stop_distance_m") is not None:
        stop_i = len(t) - 1  # the run ended at standstill between two samples of the series
    if collision or stop_i == 0:
        stop_i = None

    _decel_panel(ax_decel, s, record.get("mu"))
    _stage_bands(ax_decel, s)
    _pedal_panel(ax_pedal, s)
    _speed_panel(ax_speed, s, record, brake_i, stop_i)
    for i, color in ((brake_i, "C1"), (stop_i, "C2")):
        if i is not None:
            for ax in (ax_decel, ax_pedal):
                ax.axvline(t[i], color=color, lw=0.8, ls=":")
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    ax_decel.legend(loc="upper left", fontsize=8, framealpha=0.9)
    ax_speed.legend(loc="best", fontsize=8, framealpha=0.9)

    verdict = verdict_text(record)
    fig.suptitle(
        f"{scenario_text(record)}   —   {verdict}",
        color=RED if collision else GREEN,
        fontsize=12,
        fontweight="bold",
    )
    return fig


def _box(
    ax: Axes, x: float, y: float, heading: float, size: tuple[float, float], **kw: Any
) -> None:
    """A vehicle rectangle (centre, heading, (length, width)), drawn as the plant sees it."""
    xs, ys = zip(*rectangle_corners(Pose(x, y, heading, *size)), strict=True)
    ax.fill(xs, ys, **kw)


def _plan_panel(ax: Axes, s: Mapping[str, np.ndarray], record: Mapping[str, Any]) -> None:
    """(d) the world from above: lanes, the obstructions the radars look past (the same
    polygons as the plant's occlusion), both vehicles' paths, start and end boxes."""
    lane = float(record.get("lane_width_m") or 3.5)
    ego_size = (float(record["ego_length_m"]), float(record["ego_width_m"]))
    target_size = (
        float(record.get("target_length_m") or ego_size[0]),
        float(record.get("target_width_m") or ego_size[1]),
    )
    ex, tx, ty, th = s["ego_x_m"], s["target_x_m"], s["target_y_m"], s["target_heading_rad"]
    x_lo = float(min(ex[0], tx.min())) - 5.0
    x_hi = max(float(max(ex[-1], tx.max())) + 5.0, 10.0)
    y_lo = float(min(ty.min(), -lane)) - 5.0
    y_hi = float(max(ty.max(), 2.0 * lane)) + 5.0
    far = 10.0 * max(x_hi - x_lo, y_hi - y_lo)
    ax.fill_between([x_lo - far, x_hi + far], -0.5 * lane, 1.5 * lane, color="0.92", lw=0)
    heading = float(th[0])
    c, si = math.cos(heading), math.sin(heading)
    band = [(-0.5 * lane, -far), (0.5 * lane, -far), (0.5 * lane, far), (-0.5 * lane, far)]
    ax.fill(
        [a * -si + b * c for a, b in band], [a * c + b * si for a, b in band], color="0.92", lw=0
    )
    ax.axhline(0.0, color="0.6", lw=0.6, ls="--")
    ax.plot([-far * c, far * c], [-far * si, far * si], color="0.6", lw=0.6, ls="--")
    for k, poly in enumerate(record.get("obstacles") or ()):
        xs, ys = zip(*poly, strict=True)
        ax.fill(xs, ys, color="0.45", alpha=0.85, lw=0, label="obstruction" if k == 0 else None)
    ax.plot(ex, np.zeros_like(ex), color="C0", lw=1.0)
    ax.plot(tx, ty, color="C3", lw=1.0)
    _box(ax, float(ex[0]), 0.0, 0.0, ego_size, fill=False, ec="C0", lw=1.0, ls=":")
    _box(ax, float(tx[0]), float(ty[0]), heading, target_size, fill=False, ec="C3", lw=1.0, ls=":")
    _box(ax, float(ex[-1]), 0.0, 0.0, ego_size, color="C0", alpha=0.8, label="ego (end)")
    _box(
        ax,
        float(tx[-1]),
        float(ty[-1]),
        float(th[-1]),
        target_size,
        color="C3",
        alpha=0.8,
        label="target (end)",
    )
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m] (ego road)")
    ax.set_ylabel("y [m]")
    ax.set_title("(d) plan view: start (dotted) and end", fontsize=10)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def _decel_panel(ax: Axes, s: Mapping[str, np.ndarray], mu: Any) -> None:
    """(a) desired vs actual deceleration, as the paper's "Desired Deceleration vs Actual"."""
    t = s["t_s"]
    ax.plot(
        t,
        s["decel_request_mps2"],
        drawstyle="steps-post",
        color="C1",
        lw=1.8,
        label="requested (desired)",
    )
    ax.plot(t, s["ego_decel_mps2"], color="C0", lw=1.2, label="actual (ego)")
    top = float(np.nanmax(np.concatenate([s["decel_request_mps2"], s["ego_decel_mps2"], [1.0]])))
    if isinstance(mu, int | float) and mu > 0:
        ax.axhline(
            mu * G_MPS2,
            color="0.4",
            ls=":",
            lw=1.0,
            label=f"tyre friction limit μ·g = {mu * G_MPS2:.2f} m/s² (drag, rolling resistance "
            "add a little)",
        )
        top = max(top, mu * G_MPS2)
    ax.set_ylim(top=1.35 * top)  # headroom for the legend above the curves
    ax.set_ylabel("deceleration [m/s²]")
    ax.set_title("Desired vs actual deceleration", fontsize=11)
    ax.tick_params(labelbottom=False)


STAGE_COLORS = {1: "#fff3c4", 2: "#ffe0b2", 3: "#ffcdd2", 4: "#dcedc8", 5: "#f8bbd0"}


def _stage_bands(ax: Axes, s: Mapping[str, np.ndarray]) -> None:
    """Shade the time the DUT braked in each AebStage (from its AEB_BrakeRequest frames)."""
    if "ecu_stage" not in s:
        return
    from aeb_hil.dbc.enums import AebStage

    t, stage = s["t_s"], np.nan_to_num(s["ecu_stage"]).astype(int)
    active = s["decel_request_mps2"] > 0.0
    shown: set[int] = set()
    start = None
    for i in range(len(t) + 1):
        current = stage[i] if i < len(t) and active[i] else 0
        previous = stage[i - 1] if 0 < i <= len(t) and active[i - 1] else 0
        if current != previous:
            if previous and start is not None:
                try:
                    name = AebStage(previous).name.replace("_", " ").lower()
                except ValueError:
                    name = f"stage {previous}"
                ax.axvspan(
                    t[start],
                    t[min(i, len(t) - 1)],
                    color=STAGE_COLORS.get(previous, "#eeeeee"),
                    alpha=0.8,
                    lw=0,
                    zorder=0,
                    label=None if previous in shown else f"stage: {name}",
                )
                shown.add(previous)
            start = i if current else None


def _pedal_panel(ax: Axes, s: Mapping[str, np.ndarray]) -> None:
    ax.plot(
        s["t_s"], s["brake_pedal_cmd"], drawstyle="steps-post", color="C2", lw=1.4, label="pedal"
    )
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("brake pedal cmd [0..1]")
    ax.set_title("Brake pedal command, TTC and the target", fontsize=11)
    handles, labels = ax.get_legend_handles_labels()
    if "ecu_ttc_s" in s and np.isfinite(s["ecu_ttc_s"]).any():
        twin = ax.twinx()
        twin.plot(s["t_s"], s["ecu_ttc_s"], color="C4", lw=1.0, ls="--", label="DUT's TTC")
        if "target_to_path_m" in s:
            speed = np.maximum(np.abs(np.gradient(s["target_to_path_m"], s["t_s"])), 1e-3)
            ahead = s["target_to_path_m"] / speed
            twin.plot(
                s["t_s"],
                np.where(ahead > 0, ahead, np.nan),
                color="0.5",
                lw=1.0,
                ls=":",
                label="target to the ego's path [s]",
            )
        twin.set_ylim(0.0, 5.2)
        twin.set_ylabel("time [s]")
        more_h, more_l = twin.get_legend_handles_labels()
        handles, labels = handles + more_h, labels + more_l
    ax.legend(handles, labels, loc="upper left", fontsize=7, framealpha=0.9)


def _speed_panel(
    ax: Axes,
    s: Mapping[str, np.ndarray],
    record: Mapping[str, Any],
    brake_i: int | None,
    stop_i: int | None,
) -> None:
    """(b) ego velocity vs distance to the collision point; x decreases toward the point at 0."""
    dist = s["ego_front_to_conflict_m"]
    speed_kph = s["ego_speed_mps"] * KPH_PER_MPS
    brake_d = record.get("brake_start_distance_m")
    ax.plot(dist, speed_kph, color="C0", lw=1.6, label="ego speed")
    ax.axvline(0.0, color="k", lw=1.0, ls="--", label="conflict point (0 m)")
    if brake_i is not None and brake_d is not None:
        label = f"braking starts {float(brake_d):.1f} m before the conflict point"
        ax.plot(dist[brake_i], speed_kph[brake_i], "v", ms=9, color="C1", label=label)
        ax.axvline(float(brake_d), color="C1", lw=0.8, ls=":")
    if stop_i is not None:
        label = f"stopped {dist[stop_i]:.1f} m before the conflict point"
        stop_m = record.get("stop_distance_m")
        if stop_m is not None:
            label += f"\n({float(stop_m):.2f} m short of the target's path)"
        ax.plot(dist[stop_i], speed_kph[stop_i], "s", ms=8, color="C2", label=label, clip_on=False)
    if record.get("collision"):
        label = f"collision: impact at {_num(record.get('impact_speed_kph'), '.1f')} km/h"
        ax.plot(dist[-1], speed_kph[-1], "X", ms=11, color=RED, label=label)
    elif stop_i is None:  # neither stopped nor hit: the run ended, e.g. the target cleared
        entry = record.get("path_entry_speed_kph")
        if isinstance(entry, int | float):  # the verdict's words: crossed, not "to go"
            label = (
                f"entered the target's path at {entry:.1f} km/h (no contact: the target had gone)"
            )
        else:
            reason = record.get("end_reason") or "end"
            label = f"run ends ({reason}): {speed_kph[-1]:.1f} km/h, {dist[-1]:.1f} m to go"
        ax.plot(dist[-1], speed_kph[-1], "o", ms=7, mfc="white", color="C0", label=label)
    finite = dist[np.isfinite(dist)]
    if finite.size:
        hi = max(float(finite.max()), 1.0)
        lo = min(float(finite.min()), 0.0)
        pad = 0.03 * (hi - lo)
        ax.set_xlim(hi + pad, lo - pad)  # decreasing: the ego drives to the right
    ax.set_ylim(bottom=0.0, top=max(1.0, float(np.nanmax(speed_kph)) * 1.08))
    ax.set_xlabel("ego front to conflict point [m]  (decreasing →)")
    ax.set_ylabel("ego speed [km/h]")
    ax.set_title("Ego velocity vs distance to the conflict point", fontsize=11)


def plot_run(record: dict[str, Any], path: Path) -> None:
    """Write the run figure to ``path`` (PNG, or SVG/PDF by suffix)."""
    save_figure(run_figure(record), Path(path))


# ---------------------------------------------------------------------------------------- sweeps
def group_key(run: Mapping[str, Any]) -> GroupKey:
    """(system, field or NCAP impact side, mu, mu_map); a missing map mu means the true mu (as
    the scenario does)."""
    mu = run.get("mu")
    mu_map = run.get("mu_map")
    return (run.get("system"), world_name(run), mu, mu if mu_map is None else mu_map)


def group_runs(runs: Iterable[Mapping[str, Any]]) -> dict[GroupKey, list[Mapping[str, Any]]]:
    """Runs by :func:`group_key`, groups in order of first appearance."""
    groups: dict[GroupKey, list[Mapping[str, Any]]] = {}
    for run in runs:
        groups.setdefault(group_key(run), []).append(run)
    return groups


def _axis_values(grid: Any, runs: Sequence[Mapping[str, Any]]) -> tuple[list[float], list[float]]:
    egos: set[float] = set()
    targets: set[float] = set()
    if isinstance(grid, str) and grid in GRIDS:
        egos.update(GRIDS[grid][0])
        targets.update(GRIDS[grid][1])
    for run in runs:
        try:
            egos.add(float(run["ego_kph"]))
            targets.add(float(run["target_kph"]))
        except (KeyError, TypeError, ValueError):
            continue
    return sorted(egos), sorted(targets)


def grid_cells(
    runs: Sequence[Mapping[str, Any]], egos: Sequence[float], targets: Sequence[float]
) -> tuple[npt.NDArray[np.int_], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Category (AVOIDED/COLLISION/NO_RESULT), impact speed and error flag per (ego, target).

    Several runs in one cell (e.g. repeated seeds) show the worst: any collision makes the cell
    red with the highest impact speed; a cell is green only if every successful run avoided.
    """
    shape = (len(egos), len(targets))
    cat = np.full(shape, NO_RESULT, dtype=int)
    impact = np.full(shape, np.nan)
    errored = np.zeros(shape, dtype=bool)
    row = {v: i for i, v in enumerate(egos)}
    col = {v: j for j, v in enumerate(targets)}
    for run in runs:
        try:
            i, j = row[float(run["ego_kph"])], col[float(run["target_kph"])]
        except (KeyError, TypeError, ValueError):
            continue
        if "error" in run:
            errored[i, j] = True
        elif run.get("collision"):
            cat[i, j] = COLLISION
            speed = float(run.get("impact_speed_kph") or 0.0)
            impact[i, j] = speed if math.isnan(impact[i, j]) else max(impact[i, j], speed)
        elif cat[i, j] == NO_RESULT:
            cat[i, j] = AVOIDED
    return cat, impact, errored


MARGIN_FULL_M = 10.0  # an avoided cell with this minimum gap or more is the darkest green


def grid_margins(
    runs: Sequence[Mapping[str, Any]], egos: Sequence[float], targets: Sequence[float]
) -> npt.NDArray[np.float64]:
    """The smallest ``min_gap_m`` of the avoided runs of each cell (NaN where none)."""
    gaps = np.full((len(egos), len(targets)), np.nan)
    row = {v: i for i, v in enumerate(egos)}
    col = {v: j for j, v in enumerate(targets)}
    for run in runs:
        gap = run.get("min_gap_m")
        if "error" in run or run.get("collision") or not isinstance(gap, int | float):
            continue
        try:
            i, j = row[float(run["ego_kph"])], col[float(run["target_kph"])]
        except (KeyError, TypeError, ValueError):
            continue
        gaps[i, j] = gap if math.isnan(gaps[i, j]) else min(gaps[i, j], gap)
    return gaps


def _grid_option(grid: Any) -> str:
    """How the sweep was asked for: ``--grid paper`` or ``--scenario FILE``."""
    if isinstance(grid, str) and grid.startswith(SCENARIO_GRID_PREFIX):
        return f"--scenario {grid.removeprefix(SCENARIO_GRID_PREFIX)}"
    return f"--grid {grid}"


def group_title(key: GroupKey, runs: Sequence[Mapping[str, Any]], grid: Any) -> str:
    system, fld, mu, mu_map = key
    map_text = "" if mu_map == mu else f" (map {_num(mu_map, 'g')})"
    ok = [r for r in runs if "error" not in r]
    avoided = sum(1 for r in ok if not r.get("collision"))
    # two lines, so that two panels side by side keep their whole titles
    where = f"CCCscp {fld}" if fld in ("farside", "nearside") else fld
    where = f"{where} field" if fld in ("open", "obstructed") else where
    text = f"{system}, {where}, μ={_num(mu, 'g', '?')}{map_text}\n{avoided}/{len(runs)} avoided"
    if isinstance(grid, str) and scored(grid) and runs:
        text += f", score {100.0 * avoided / len(runs):.1f} %"
    return text


def _draw_grid(
    ax: Axes,
    runs: Sequence[Mapping[str, Any]],
    egos: Sequence[float],
    targets: Sequence[float],
    title: str,
) -> None:
    cat, impact, errored = grid_cells(runs, egos, targets)
    ax.imshow(cat, cmap=GRID_CMAP, vmin=-0.5, vmax=2.5, aspect="equal", interpolation="nearest")
    n = max(len(egos), len(targets), 1)
    size = float(np.clip(100.0 / n, 5.5, 10.0))  # 12x12 cells -> 8.3 pt, 7x7 -> 10 pt
    gaps = grid_margins(runs, egos, targets)
    shown = (cat == AVOIDED) & np.isfinite(gaps)
    if shown.any():  # the margin of an avoided cell: paler green = closer to the target
        from matplotlib import colormaps

        shade = colormaps["Greens"](0.35 + 0.6 * np.clip(gaps / MARGIN_FULL_M, 0.0, 1.0))
        shade[~shown] = (0.0, 0.0, 0.0, 0.0)
        ax.imshow(shade, aspect="equal", interpolation="nearest")
        for i, j in zip(*np.nonzero(shown), strict=True):
            dark = gaps[i, j] > 0.6 * MARGIN_FULL_M
            ax.text(
                j,
                i,
                f"{gaps[i, j]:.1f}",
                ha="center",
                va="center",
                fontsize=size * 0.75,
                color="white" if dark else "0.15",
            )
    for i, j in zip(*np.nonzero(cat == COLLISION), strict=True):
        ax.text(
            j,
            i,
            f"{impact[i, j]:.0f}",
            ha="center",
            va="center",
            fontsize=size,
            color="white",
            fontweight="bold",
        )
    for i, j in zip(*np.nonzero(errored & (cat == NO_RESULT)), strict=True):
        ax.text(j, i, "err", ha="center", va="center", fontsize=size * 0.8, color="0.2")
    # cell borders, like the paper's drawn grid
    ax.set_xticks(np.arange(-0.5, len(targets)), minor=True)
    ax.set_yticks(np.arange(-0.5, len(egos)), minor=True)
    ax.grid(which="minor", color="white", lw=1.2)
    ax.tick_params(which="minor", length=0)
    ax.set_xticks(range(len(targets)), [f"{v:g}" for v in targets], fontsize=8)
    ax.set_yticks(range(len(egos)), [f"{v:g}" for v in egos], fontsize=8)
    ax.xaxis.tick_top()
    ax.xaxis.set_label_position("top")
    ax.set_xlabel("target speed [km/h]")
    ax.set_ylabel("ego speed [km/h]")
    ax.set_title(title, fontsize=10, pad=10)
    for spine in ax.spines.values():
        spine.set_visible(False)


def _legend(fig: Figure) -> None:
    handles = [
        Patch(color=GREEN, label="avoided (minimum gap, m: paler = closer)"),
        Patch(color=RED, label="collision (impact speed, km/h)"),
        Patch(color=GREY, label="run failed (err) / no run"),
    ]
    ncol = 3 if fig.get_size_inches()[0] >= 10.0 else 1  # one panel: stacked, so none is cut
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, fontsize=9, frameon=False)


def _groups_of(sweep: Mapping[str, Any]) -> list[tuple[GroupKey, list[Mapping[str, Any]]]]:
    runs = sweep.get("runs")
    if not isinstance(runs, list) or not all(isinstance(r, Mapping) for r in runs):
        raise HilError("sweep 'runs' is not a list of run records")
    return list(group_runs(runs).items())


def _group_figure(
    fig: Figure, groups: Sequence[tuple[GroupKey, Sequence[Mapping[str, Any]]]], grid: Any
) -> Figure:
    if not groups:
        ax = fig.add_subplot()
        ax.text(0.5, 0.5, "no runs", ha="center", va="center", fontsize=14)
        ax.set_axis_off()
        return fig
    ncols = min(len(groups), 2)
    nrows = math.ceil(len(groups) / ncols)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, (key, runs) in zip(axes.flat, groups, strict=False):
        egos, targets = _axis_values(grid, runs)
        _draw_grid(ax, runs, egos, targets, group_title(key, runs, grid))
    for ax in list(axes.flat)[len(groups) :]:
        ax.set_axis_off()
    _legend(fig)
    return fig


def _figsize(n_groups: int) -> tuple[float, float]:
    ncols = min(max(n_groups, 1), 2)
    nrows = math.ceil(max(n_groups, 1) / ncols)
    return (6.2 * ncols, 6.4 * nrows + 0.5)


def sweep_figure(sweep: Mapping[str, Any]) -> Figure:
    """All grid maps of a sweep in one figure (two per row); it grows with the group count."""
    groups = _groups_of(sweep)
    fig = Figure(figsize=_figsize(len(groups)), layout="constrained")
    runs = sum(len(r) for _, r in groups)
    fig.suptitle(
        f"hil sweep {_grid_option(sweep.get('grid'))}: {runs} runs in {len(groups)} group(s)",
        fontsize=13,
        fontweight="bold",
    )
    return _group_figure(fig, groups, sweep.get("grid"))


def sweep_figures(sweep: Mapping[str, Any]) -> list[Figure]:
    """One figure per (system, field, mu, mu_map) group, in the order the runs list them."""
    grid = sweep.get("grid")
    figures = []
    for key, runs in _groups_of(sweep):
        fig = Figure(figsize=_figsize(1), layout="constrained")
        figures.append(_group_figure(fig, [(key, runs)], grid))
    return figures


def plot_sweep(sweep: dict[str, Any], path: Path) -> None:
    """Write the grid maps of a sweep to ``path`` (PNG, or SVG/PDF by suffix)."""
    save_figure(sweep_figure(sweep), Path(path))
