"""``hil report``: one self-contained HTML page from run and sweep result JSON files.

Self-contained means: figures are embedded as base64 PNG data URIs, the CSS is inline, and the
page loads nothing from anywhere (no scripts, no fonts, no links to external resources), so it
can be mailed or archived as one file. Every piece of text that comes from the input is
HTML-escaped.

A run JSON (``hil run --json``) is one run record with a ``series`` of time series; a sweep JSON
(``hil sweep --json``) is ``{"grid", "runs", "summary"}``; the two are told apart by the ``runs``
key.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.plots import (
    group_key,
    group_runs,
    run_figure,
    scenario_text,
    series_arrays,
    sweep_figures,
    verdict_text,
)
from aeb_hil.hil_runner.sweep import summarise, world_name

REPORT_DPI = 96
RUN_REQUIRED = ("system", "field", "mu", "ego_kph", "target_kph")
RUN_VERDICT_KEYS = ("collision", "impact_speed_kph", "min_gap_m", "aeb_activated")

# (key, label, format) of the verdict table of one run, in display order
RUN_ROWS: tuple[tuple[str, str, str], ...] = (
    ("verdict", "verdict", ""),
    ("verdict_reason", "reason", ""),
    ("system", "system", ""),
    ("field", "field", ""),
    ("mu", "road friction μ", "g"),
    ("mu_map", "active-map friction μ", "g"),
    ("ego_kph", "ego speed [km/h]", "g"),
    ("target_kph", "target speed [km/h]", "g"),
    ("latency_ms", "5G latency [ms]", "g"),
    ("loss", "5G loss probability", "g"),
    ("seed", "seed", ""),
    ("mode", "mode", ""),
    ("dut", "device under test", ""),
    ("bus", "bus", ""),
    ("collision", "collision", ""),
    ("impact_speed_kph", "impact speed [km/h]", ".1f"),
    ("min_gap_m", "minimum gap [m]", ".2f"),
    ("aeb_activated", "AEB activated", ""),
    ("brake_start_distance_m", "braking started, before conflict point [m]", ".1f"),
    ("stop_distance_m", "stopped, short of target's path [m]", ".2f"),
    ("peak_decel_mps2", "peak deceleration [m/s²]", ".2f"),
    ("peak_jerk_mps3", "peak jerk [m/s³]", ".0f"),
    ("duration_s", "simulated time [s]", ".2f"),
    ("end_reason", "end reason", ""),
    ("wall_s", "wall time [s]", ".2f"),
    ("date_utc", "run at (UTC)", ""),
    ("tool_version", "aeb-hil version", ""),
    ("git_commit", "git commit", ""),
    ("error", "error", ""),
)

#: extra keys of a run record: (label, how to show the value)
EXTRA_LABELS: dict[str, str] = {
    "first_trigger": "what started the braking",
    "first_stage": "first braking stage",
    "ecu_stages": "braking stages seen",
    "ecu_states": "ECU states seen",
    "ecu_fault_flags": "ECU fault flags seen (AEB_Status)",
    "dut_faults": "DUT faults",
    "invalid_reasons": "why the run is invalid",
    "request_start_s": "brake request started [s]",
    "request_start_distance_m": "brake request started, before conflict point [m]",
    "path_entry_speed_kph": "entered the target's path at [km/h]",
    "end_speed_kph": "ego speed when the run ended [km/h]",
    "end_distance_to_path_m": "ego front to the target's path when the run ended [m]",
    "brake_command_timeouts": "brake command timeouts",
    "brake_command_rejected": "brake commands rejected (E2E/range)",
    "variant": "target motion",
    "label": "label",
}


def _no_stop_text(record: Mapping[str, Any]) -> str:
    entry = record.get("path_entry_speed_kph")
    if isinstance(entry, int | float) and not isinstance(entry, bool):
        gone = "" if record.get("collision") else " (no contact: the target had gone)"
        return f"did not stop: entered the target's path at {entry:.1f} km/h{gone}"
    if record.get("collision"):
        return "did not stop: collision"
    return "did not stop before the run ended"


def _human(key: str, value: Any) -> str:
    """A record value as a person reads it: enum names, lists joined, nothing Pythonic."""
    from aeb_hil.dbc.enums import AebStage, AebTrigger

    enums: dict[str, Any] = {"first_trigger": AebTrigger, "first_stage": AebStage}
    if key in enums and isinstance(value, int) and not isinstance(value, bool):
        try:
            return str(enums[key](value).name).lower().replace("_", " ")
        except ValueError:
            return str(value)
    if isinstance(value, list | tuple):
        if not value:
            return "none"
        parts = []
        for item in value:
            if isinstance(item, Mapping):
                kind, t_s = item.get("kind", ""), item.get("t_s")
                when = f" at {fmt(t_s, '.3f')} s" if t_s is not None else ""
                parts.append(f"{kind}{when}: {item.get('detail', '')}".strip(": "))
            else:
                parts.append(str(item).replace("-", " ") if key == "ecu_stages" else str(item))
        return "; ".join(parts) if any(isinstance(i, Mapping) for i in value) else ", ".join(parts)
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {fmt(v)}" for k, v in value.items())
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:.2f}"  # a measured value: centimetres, hundredths of a second
    return fmt(value)


CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 1400px; padding: 0 1.5em; color: #212121; background: #fff; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; border-bottom: 2px solid #e0e0e0; padding-bottom: 0.2em;
     margin-top: 2.2em; }
h3 { font-size: 1.05em; margin-top: 1.5em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.9em; }
th, td { border: 1px solid #d0d0d0; padding: 0.25em 0.6em; text-align: left; }
th { background: #f3f3f3; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.kv th { width: 22em; }
.avoided { color: #2e7d32; font-weight: 700; }
.collision { color: #c62828; font-weight: 700; }
.error { color: #616161; font-weight: 700; }
.note { color: #616161; font-size: 0.9em; }
.scroll { max-height: 28em; overflow-y: auto; display: inline-block; }
figure { margin: 0.8em 0; }
.grids { display: flex; flex-wrap: wrap; gap: 0.5em 1.5em; align-items: flex-start; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
nav ul { margin: 0.3em 0; }
code { background: #f5f5f5; padding: 0 0.25em; }
"""


# ---------------------------------------------------------------------------------- html helpers
def esc(value: Any) -> str:
    """HTML-escaped text (quotes too, so it is safe in attributes)."""
    return html.escape(str(value), quote=True)


def fmt(value: Any, spec: str = "") -> str:
    """Display text of a value: ``-`` for None/NaN, yes/no for booleans, ``spec`` for numbers."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float) and spec:
        return "-" if isinstance(value, float) and math.isnan(value) else format(value, spec)
    return str(value)


def figure_img(fig: Figure, alt: str) -> str:
    """``<figure><img src="data:image/png;base64,...">`` of ``fig``."""
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=REPORT_DPI)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<figure><img alt="{esc(alt)}" src="data:image/png;base64,{data}"></figure>'


def table(headers: Sequence[str], rows: Sequence[Sequence[tuple[str, bool]]]) -> str:
    """A table; each cell is (already-escaped html, numeric?)."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join(
        "<tr>"
        + "".join(f'<td class="num">{c}</td>' if n else f"<td>{c}</td>" for c, n in row)
        + "</tr>"
        for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def verdict_html(record: Mapping[str, Any]) -> str:
    text = verdict_text(record)
    verdict = record.get("verdict")
    if "error" in record:
        cls = "error"
    elif verdict == "INVALID":
        cls = "error"
    elif verdict == "FAIL" or (verdict is None and record.get("collision")):
        cls = "collision"
    else:
        cls = "avoided"
    return f'<span class="{cls}">{esc(text)}</span>'


# ------------------------------------------------------------------------------------ load input
def _read_json(path: Path) -> Any:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise HilError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise HilError(f"{path}: is a directory, not a result JSON file") from None
    except UnicodeDecodeError:
        raise HilError(f"{path}: not JSON (not UTF-8 text)") from None
    except OSError as exc:
        raise HilError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise HilError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise HilError(f"{path}: not a result file (JSON nested too deeply)") from None
    return data


def load_result(path: Path) -> tuple[str, dict[str, Any]]:
    """``("run" | "sweep", data)`` of one result JSON; :class:`HilError` naming the file if bad."""
    data = _read_json(path)
    if not isinstance(data, dict):
        raise HilError(f"{path}: neither a run nor a sweep result (top level is not an object)")
    if "runs" in data:
        runs = data["runs"]
        if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
            raise HilError(f"{path}: sweep result whose 'runs' is not a list of run records")
        for n, run in enumerate(runs):
            problem = _run_problem(run)
            if problem:
                raise HilError(f"{path}: sweep run #{n}: {problem}")
        return "sweep", data
    problem = _run_problem(data)
    if problem:
        raise HilError(f"{path}: neither a run nor a sweep result ({problem})")
    if "series" in data and "error" not in data:
        try:
            series_arrays(data)
        except HilError as exc:
            raise HilError(f"{path}: {exc}") from None
    return "run", data


def _run_problem(record: Mapping[str, Any]) -> str:
    missing = [k for k in RUN_REQUIRED if k not in record]
    if "error" not in record:
        missing += [k for k in RUN_VERDICT_KEYS if k not in record]
    if missing:
        return f"missing {', '.join(missing)}"
    for key in ("ego_kph", "target_kph"):
        value = record[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"{key} is not a number"
    for key in ("collision", "aeb_activated", "passed", "valid"):
        if key in record and not isinstance(record[key], bool):
            return f"{key} is {record[key]!r}, not true or false"
    for key in ("impact_speed_kph", "min_gap_m"):
        value = record.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            return f"{key} is not a number"
    return ""


# -------------------------------------------------------------------------------------- sections
def run_section(path: Path, record: Mapping[str, Any], anchor: str) -> str:
    rows = []
    for key, label, spec in RUN_ROWS:
        if key not in record:
            continue
        value = record[key]
        if key == "collision":
            cell = verdict_html(record)
        elif key == "stop_distance_m" and value is None:
            cell = esc(_no_stop_text(record))  # never a dash: say what happened instead
        else:
            cell = esc(fmt(value, spec))
        rows.append(f"<tr><th>{esc(label)}</th><td>{cell}</td></tr>")
    known = {k for k, _, _ in RUN_ROWS} | {"series"}
    for key in sorted(k for k in record if k not in known):  # extras, e.g. first_trigger
        label = EXTRA_LABELS.get(key, key.replace("_", " "))
        rows.append(f"<tr><th>{esc(label)}</th><td>{esc(_human(key, record[key]))}</td></tr>")
    parts = [
        f'<h2 id="{anchor}">Run: {esc(path.name)}</h2>',
        f"<p>{esc(scenario_text(record))}: {verdict_html(record)}</p>",
        f'<table class="kv"><tbody>{"".join(rows)}</tbody></table>',
    ]
    if "error" in record:
        parts.append('<p class="note">The run failed; there is no figure.</p>')
    elif "series" not in record:
        parts.append('<p class="note">The result has no time series; there is no figure.</p>')
    else:
        fig = run_figure(record)
        parts.append(figure_img(fig, f"run {path.name}: deceleration, speed, pedal"))
    return "\n".join(parts)


def _normalised(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    # a failed run records the scenario's mu_map (None = the true mu) while a finished run
    # records the effective map mu: put both in the same group
    return [{**r, "mu_map": group_key(r)[3]} for r in runs]


def sweep_section(path: Path, data: Mapping[str, Any], anchor: str) -> str:
    grid = data.get("grid")
    runs = _normalised(data["runs"])
    groups = summarise(runs, str(grid))["groups"]
    summary = data.get("summary")
    stored: Mapping[str, Any] = summary if isinstance(summary, Mapping) else {}
    parts = [f'<h2 id="{anchor}">Sweep: {esc(path.name)}</h2>']
    facts = [f"grid <code>{esc(grid)}</code>", f"{len(runs)} runs"]
    if "wall_s" in stored:
        facts.append(f"{esc(fmt(stored['wall_s'], '.1f'))} s wall time")
    if "runs_per_s" in stored:
        facts.append(f"{esc(fmt(stored['runs_per_s'], '.1f'))} runs/s")
    for key, label in (("mode", "mode"), ("seed", "seed"), ("date_utc", "run at (UTC)")):
        if stored.get(key) is not None:
            facts.append(f"{label} {esc(stored[key])}")
    if stored.get("tool_version") or stored.get("git_commit"):
        facts.append(
            f"aeb-hil {esc(stored.get('tool_version') or '?')} "
            f"(git {esc(stored.get('git_commit') or 'unknown')})"
        )
    parts.append(f"<p>{', '.join(facts)}.</p>")

    parts.append("<h3>Summary per group</h3>")
    rows = []
    scored = any(g.get("score") is not None for g in groups)  # NCAP grids only
    for g in groups:
        cells = g["cells"]
        score = g.get("score")
        rows.append(
            [
                (esc(g["system"]), False),
                (esc(g["field"]), False),
                (esc(fmt(g["mu"], "g")), True),
                (esc(fmt(g["mu_map"], "g")), True),
                (esc(cells), True),
                (esc(g["avoided"]), True),
                (esc(g["collisions"]), True),
                (esc(g["errors"]), True),
                (esc(g["activations"]), True),
                (esc(fmt(100.0 * g["avoided"] / cells if cells else None, ".1f")), True),
                *(
                    [(esc("-" if score is None else f"{100.0 * score:.1f}"), True)]
                    if scored
                    else []
                ),
            ]
        )
    headers = [
        "system",
        "field",
        "μ",
        "map μ",
        "cells",
        "avoided",
        "collisions",
        "errors",
        "AEB activations",
        "avoided [%]",
        *(["NCAP score [%]"] if scored else []),
    ]
    parts.append(table(headers, rows))
    if scored:
        parts.append(
            '<p class="note">NCAP score: share of cells with impact speed 0 '
            "(collision avoided), as the Euro NCAP CCCscp protocol scores a cell.</p>"
        )

    parts.append("<h3>Result grids</h3>")
    parts.append(
        '<p class="note">Rows: ego speed (lowest at the top, as in the paper); columns: '
        "target speed. Green: avoided; red: collision, the number is the impact speed in "
        "km/h; grey: the run failed or is missing.</p>"
    )
    figures = sweep_figures({"grid": grid, "runs": runs})
    images = [
        figure_img(fig, f"grid map {' '.join(str(k) for k in key)}")
        for fig, key in zip(figures, group_runs(runs), strict=True)
    ]
    parts.append(f'<div class="grids">{"".join(images)}</div>')

    collided = [r for r in runs if "error" not in r and r.get("collision")]
    parts.append(f"<h3>Collided cells ({len(collided)})</h3>")
    if collided:
        rows = [
            [
                (esc(r["system"]), False),
                (esc(world_name(r)), False),
                (esc(fmt(r["mu"], "g")), True),
                (esc(fmt(r["mu_map"], "g")), True),
                (esc(fmt(r["ego_kph"], "g")), True),
                (esc(fmt(r["target_kph"], "g")), True),
                (esc(fmt(r.get("impact_speed_kph"), ".1f")), True),
                (esc(fmt(r.get("aeb_activated"))), False),
                (esc(fmt(r.get("brake_start_distance_m"), ".1f")), True),
                (esc(fmt(r.get("peak_decel_mps2"), ".2f")), True),
            ]
            for r in collided
        ]
        headers = [
            "system",
            "field",
            "μ",
            "map μ",
            "ego [km/h]",
            "target [km/h]",
            "impact [km/h]",
            "AEB",
            "braking started [m]",
            "peak decel [m/s²]",
        ]
        parts.append(f'<div class="scroll">{table(headers, rows)}</div>')
    else:
        parts.append('<p class="note">None: every finished run avoided the collision.</p>')

    failed = [r for r in runs if "error" in r]
    if failed:
        parts.append(f"<h3>Failed runs ({len(failed)})</h3>")
        rows = [
            [
                (esc(r["system"]), False),
                (esc(world_name(r)), False),
                (esc(fmt(r["mu"], "g")), True),
                (esc(fmt(r["ego_kph"], "g")), True),
                (esc(fmt(r["target_kph"], "g")), True),
                (esc(r["error"]), False),
            ]
            for r in failed
        ]
        headers = ["system", "field", "μ", "ego [km/h]", "target [km/h]", "error"]
        parts.append(f'<div class="scroll">{table(headers, rows)}</div>')
    return "\n".join(parts)


def render_report(paths: Sequence[Path]) -> str:
    """The HTML text of the report of ``paths`` (all inputs are read and checked first)."""
    if not paths:
        raise HilError("no result files given")
    from aeb_hil.hil_runner.commands import provenance

    loaded = [(Path(p), *load_result(Path(p))) for p in paths]
    made = provenance()
    toc = []
    sections = []
    for n, (path, kind, data) in enumerate(loaded):
        anchor = f"r{n}"
        if kind == "run":
            label = f"{verdict_text(data)}: {scenario_text(data)}"
            sections.append(run_section(path, data, anchor))
        else:
            label = f"sweep, grid {data.get('grid')}, {len(data['runs'])} runs"
            sections.append(sweep_section(path, data, anchor))
        toc.append(f'<li><a href="#{anchor}">{esc(path.name)}</a> — {esc(label)}</li>')
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            "<title>aeb-hil report</title>",
            f"<style>{CSS}</style></head><body>",
            "<h1>aeb-hil report</h1>",
            f'<p class="note">{len(loaded)} result file(s); report made {esc(made["date_utc"])}'
            f" by aeb-hil {esc(made['tool_version'] or '?')}"
            f" (git {esc(made['git_commit'] or 'unknown')}). Figures are embedded; "
            "this page needs no network.</p>",
            f"<nav><ul>{''.join(toc)}</ul></nav>",
            *sections,
            "</body></html>",
            "",
        ]
    )


def write_report(paths: Sequence[Path], output: Path) -> None:
    """Write the self-contained HTML report of the run/sweep result files ``paths``."""
    text = render_report(paths)
    Path(output).write_text(text, encoding="utf-8")
