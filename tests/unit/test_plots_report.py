"""Run/sweep figures (hil_runner.plots) and the self-contained HTML report (hil_runner.report)."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.figure import Figure

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.plots import (
    AVOIDED,
    COLLISION,
    NO_RESULT,
    grid_cells,
    plot_run,
    plot_sweep,
    run_figure,
    sweep_figure,
    sweep_figures,
)
from aeb_hil.hil_runner.report import render_report, write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
G_MPS2 = 9.80665


# ------------------------------------------------------------------------------ synthetic input
def synthetic_run(
    *,
    ego_kph: float = 60.0,
    mu: float = 0.85,
    start_m: float = 80.0,
    brake_at_m: float = 34.0,
    collide: bool = False,
    dt_s: float = 0.01,
) -> dict[str, Any]:
    """A small kinematic run: constant speed, then a staged request tracked by a lagged decel."""
    v = ego_kph / 3.6
    d = start_m
    decel = 0.0
    t = 0.0
    cols: dict[str, list[float]] = {
        k: []
        for k in (
            "t_s",
            "ego_speed_mps",
            "ego_front_to_conflict_m",
            "decel_request_mps2",
            "ego_decel_mps2",
            "brake_pedal_cmd",
        )
    }
    brake_t = None
    while v > 0.0 and d > (-1.0 if collide else -50.0) and t < 20.0:
        if brake_t is None and d <= brake_at_m:
            brake_t = t
        request = 0.0 if brake_t is None else (4.0 if t - brake_t < 0.3 else 9.0)
        if collide and d < 8.0:
            request = 0.0  # a synthetic "missed" case: releases and hits
        decel += (min(request, mu * G_MPS2) - decel) * dt_s / 0.08
        for key, value in (
            ("t_s", t),
            ("ego_speed_mps", v),
            ("ego_front_to_conflict_m", d),
            ("decel_request_mps2", request),
            ("ego_decel_mps2", decel),
            ("brake_pedal_cmd", min(1.0, request / 10.0)),
        ):
            cols[key].append(round(value, 5))
        v = max(0.0, v - decel * dt_s)
        d -= v * dt_s
        t += dt_s
    final_d = cols["ego_front_to_conflict_m"][-1]
    return {
        "system": "type-a",
        "field": "obstructed",
        "mu": mu,
        "mu_map": mu,
        "ego_kph": ego_kph,
        "target_kph": 60.0,
        "latency_ms": 10.0,
        "loss": 0.0,
        "seed": 0,
        "mode": "inprocess",
        "collision": collide,
        "impact_speed_kph": round(cols["ego_speed_mps"][-1] * 3.6, 2) if collide else 0.0,
        "min_gap_m": 0.0 if collide else 1.2,
        "aeb_activated": True,
        "brake_start_distance_m": brake_at_m,
        "stop_distance_m": None if collide else round(final_d - 1.5, 3),
        "peak_decel_mps2": max(cols["ego_decel_mps2"]),
        "peak_jerk_mps3": 80.0,
        "duration_s": cols["t_s"][-1],
        "end_reason": "collision" if collide else "ego stopped",
        "series": cols,
    }


def cell(
    system: str,
    ego: float,
    target: float,
    *,
    mu: float = 0.85,
    mu_map: float | None = 0.85,
    error: bool = False,
) -> dict[str, Any]:
    """One sweep run record (no series); collision when ego + target > 90 km/h, at ego / 2."""
    base = {
        "system": system,
        "field": "open",
        "mu": mu,
        "mu_map": mu_map,
        "ego_kph": ego,
        "target_kph": target,
        "latency_ms": 10.0,
        "loss": 0.0,
        "seed": 0,
        "mode": "inprocess",
    }
    if error:
        return {**base, "mu_map": None, "error": "RuntimeError: plant died"}
    hit = ego + target > 90.0
    return {
        **base,
        "collision": hit,
        "impact_speed_kph": ego / 2.0 if hit else 0.0,
        "min_gap_m": 0.0 if hit else 2.0,
        "aeb_activated": True,
        "brake_start_distance_m": 20.0,
        "stop_distance_m": None if hit else 1.0,
        "peak_decel_mps2": 8.0,
        "peak_jerk_mps3": 60.0,
        "duration_s": 5.0,
        "end_reason": "collision" if hit else "ego stopped",
    }


def synthetic_sweep(systems: tuple[str, ...] = ("radar", "type-b")) -> dict[str, Any]:
    """ncap-cccscp grid, partly filled: (80, 80) missing, (20, 20) of the first system failed."""
    speeds = [20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
    runs = [
        cell(s, e, t, error=(s == systems[0] and e == t == 20.0))
        for s in systems
        for e in speeds
        for t in speeds
        if not e == t == 80.0
    ]
    return {"grid": "ncap-cccscp", "runs": runs, "summary": {"groups": [], "wall_s": 1.5}}


def write_json(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data))
    return path


def embedded_pngs(text: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', text)]


# ------------------------------------------------------------------------------------ run plots
@pytest.mark.parametrize(
    ("suffix", "magic"), [(".png", PNG_MAGIC), (".pdf", b"%PDF"), (".svg", b"<?xml")]
)
def test_plot_run_writes_the_format_of_the_suffix(tmp_path: Path, suffix: str, magic: bytes):
    path = tmp_path / f"run{suffix}"
    plot_run(synthetic_run(), path)
    data = path.read_bytes()
    assert data.startswith(magic)
    assert len(data) > 5000


def test_plot_run_rejects_an_unknown_suffix(tmp_path: Path):
    with pytest.raises(HilError, match=r"run\.txt"):
        plot_run(synthetic_run(), tmp_path / "run.txt")


def test_run_figure_panels_distance_axis_and_markers():
    record = synthetic_run(brake_at_m=34.0)
    fig = run_figure(record)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 3
    decel_ax, _, speed_ax = fig.axes
    left, right = speed_ax.get_xlim()
    assert left > right  # distance decreases toward the conflict point
    assert right <= 0.0 <= left
    labels = speed_ax.get_legend_handles_labels()[1]
    assert any("braking starts 34.0 m" in text for text in labels)
    assert any(text.startswith("stopped ") for text in labels)
    assert not any("collision" in text for text in labels)
    # the brake-start marker sits where the ego was 34 m from the conflict point
    marker = next(line for line in speed_ax.get_lines() if line.get_marker() == "v")
    assert marker.get_xdata()[0] == pytest.approx(34.0, abs=0.2)
    assert marker.get_ydata()[0] == pytest.approx(60.0, abs=0.5)
    assert "AVOIDED" in fig.get_suptitle()
    assert "friction limit μ·g = 8.34" in " ".join(decel_ax.get_legend_handles_labels()[1])


def test_run_figure_of_a_collision_marks_the_impact():
    record = synthetic_run(collide=True)
    fig = run_figure(record)
    assert f"COLLISION at {record['impact_speed_kph']:.1f} km/h" in fig.get_suptitle()
    labels = fig.axes[2].get_legend_handles_labels()[1]
    assert any(text.startswith("collision: impact") for text in labels)
    assert not any(text.startswith("stopped ") for text in labels)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r.pop("series"), "no time series"),
        (lambda r: r["series"].pop("ego_decel_mps2"), "lacks ego_decel_mps2"),
        (lambda r: r["series"]["t_s"].pop(), "different lengths"),
        (
            lambda r: r["series"].__setitem__("brake_pedal_cmd", ["x"] * len(r["series"]["t_s"])),
            "not a list of numbers",
        ),
    ],
)
def test_run_figure_rejects_bad_series(mutate: Any, message: str):
    record = synthetic_run()
    mutate(record)
    with pytest.raises(HilError, match=message):
        run_figure(record)


# ---------------------------------------------------------------------------------- sweep plots
def test_grid_cells_categories_impact_and_worst_of_repeats():
    egos, targets = [20.0, 60.0], [20.0, 60.0]
    runs = [
        cell("radar", 60.0, 60.0),
        cell("radar", 20.0, 60.0),
        cell("radar", 20.0, 20.0),
        {**cell("radar", 20.0, 20.0), "collision": True, "impact_speed_kph": 7.0},
        cell("radar", 60.0, 20.0, error=True),
    ]
    cat, impact, errored = grid_cells(runs, egos, targets)
    assert cat.tolist() == [[COLLISION, AVOIDED], [NO_RESULT, COLLISION]]
    assert impact[1, 1] == pytest.approx(30.0)  # ego 60 / 2
    assert impact[0, 0] == pytest.approx(7.0)  # a repeat that collided makes the cell red
    assert errored.tolist() == [[False, False], [True, False]]


def test_sweep_figures_one_map_per_group_with_paper_orientation():
    sweep = synthetic_sweep()
    figs = sweep_figures(sweep)
    assert len(figs) == 2
    ax = figs[0].axes[0]
    cat = np.asarray(ax.images[0].get_array())
    assert cat.shape == (7, 7)
    # rows ego ascending from the top (row 0 = 20 km/h), columns target ascending
    assert [t.get_text() for t in ax.get_yticklabels()][:2] == ["20", "30"]
    assert [t.get_text() for t in ax.get_xticklabels()][-1] == "80"
    assert cat[0, 0] == NO_RESULT  # the failed run
    assert cat[6, 6] == NO_RESULT  # the missing cell
    assert cat[0, 1] == AVOIDED  # ego 20 + target 30 <= 90
    assert cat[0, 6] == COLLISION  # ego 20 + target 80 > 90
    texts = {t.get_text() for t in ax.texts}
    assert "err" in texts
    assert "40" in texts  # impact speed of the ego 80 km/h cells (ego / 2)
    assert "score" in ax.get_title()  # ncap-cccscp groups carry the NCAP score


def test_sweep_groups_join_failed_runs_whose_map_mu_is_null():
    sweep = synthetic_sweep(systems=("radar",))
    assert any(r["mu_map"] is None for r in sweep["runs"])
    assert len(sweep_figures(sweep)) == 1


def test_sweep_figure_grows_with_the_number_of_groups(tmp_path: Path):
    one = sweep_figure(synthetic_sweep(systems=("radar",))).get_size_inches()
    four = sweep_figure(synthetic_sweep(systems=("none", "radar", "type-a", "type-b")))
    size = four.get_size_inches()
    assert size[0] > one[0] and size[1] > one[1]
    path = tmp_path / "sweep.png"
    plot_sweep(synthetic_sweep(), path)
    assert path.read_bytes().startswith(PNG_MAGIC)


def test_plot_sweep_of_no_runs_still_writes_a_figure(tmp_path: Path):
    path = tmp_path / "empty.png"
    plot_sweep({"grid": "paper", "runs": []}, path)
    assert path.read_bytes().startswith(PNG_MAGIC)


# ---------------------------------------------------------------------------------------- report
def test_report_embeds_figures_and_loads_nothing(tmp_path: Path):
    run_path = write_json(tmp_path / "run.json", synthetic_run())
    sweep_path = write_json(tmp_path / "sweep.json", synthetic_sweep())
    out = tmp_path / "report.html"
    write_report([run_path, sweep_path], out)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    pngs = embedded_pngs(text)
    assert len(pngs) == 3  # one run figure + one grid map per sweep group
    assert all(p.startswith(PNG_MAGIC) and len(p) > 5000 for p in pngs)
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text)
    assert "<script" not in text and "<link" not in text and "@import" not in text
    assert "AVOIDED" in text


def test_report_sweep_tables(tmp_path: Path):
    sweep = synthetic_sweep()
    text = render_report([write_json(tmp_path / "s.json", sweep)])
    summary = text.split("<h3>Summary per group</h3>")[1].split("</table>")[0]
    rows = re.findall(r"<tr>(.*?)</tr>", summary)[1:]
    assert len(rows) == 2  # the failed run joins its group despite mu_map null
    cells = [re.sub(r"<[^>]+>", "|", r).strip("|").split("||") for r in rows]
    # radar: 48 cells, one failed; collisions where ego + target > 90
    speeds = [20, 30, 40, 50, 60, 70, 80]
    expected_hits = sum(1 for e in speeds for t in speeds if e + t > 90 and not e == t == 80)
    assert cells[0][:8] == [
        "radar",
        "open",
        "0.85",
        "0.85",
        "48",
        str(48 - 1 - expected_hits),
        str(expected_hits),
        "1",
    ]
    assert cells[1][7] == "0"
    assert f"Collided cells ({2 * expected_hits})" in text
    assert "Failed runs (1)" in text and "RuntimeError: plant died" in text


def test_report_escapes_text_from_the_input(tmp_path: Path):
    record = synthetic_run()
    record["end_reason"] = "<script>alert('x')</script> & more"
    path = write_json(tmp_path / "a&b<c>.json", record)
    text = render_report([path])
    assert "<script>" not in text
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; more" in text
    assert "a&amp;b&lt;c&gt;.json" in text


def test_report_of_a_run_without_series_or_failed(tmp_path: Path):
    plain = synthetic_run()
    del plain["series"]
    failed = {k: plain[k] for k in ("system", "field", "mu", "ego_kph", "target_kph")}
    failed["error"] = "TimeoutError: no HIL_TickDone"
    text = render_report(
        [write_json(tmp_path / "p.json", plain), write_json(tmp_path / "f.json", failed)]
    )
    assert embedded_pngs(text) == []
    assert "no time series" in text and "TimeoutError: no HIL_TickDone" in text
    assert 'class="error">ERROR' in text


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("{not json", "not JSON"),
        (b"\xff\xfe\x00", "not JSON"),
        ("[1, 2]", "neither a run nor a sweep"),
        ('{"hello": 1}', "neither a run nor a sweep"),
        ('{"runs": {"a": 1}}', "not a list of run records"),
        ('{"runs": [{"system": "radar"}]}', "sweep run #0: missing"),
        (
            '{"system": "radar", "field": "open", "mu": 0.85, "ego_kph": "fast", "target_kph": 5,'
            ' "collision": false, "impact_speed_kph": 0, "min_gap_m": 1, "aeb_activated": true}',
            "ego_kph is not a number",
        ),
    ],
)
def test_bad_input_raises_one_line_hil_error_naming_the_file(
    tmp_path: Path, content: str | bytes | None, message: str
):
    path = tmp_path / "bad-input.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(HilError) as info:
        write_report([path], tmp_path / "out.html")
    text = str(info.value)
    assert "bad-input.json" in text and message in text
    assert "\n" not in text
    assert not (tmp_path / "out.html").exists()


def test_bad_series_in_a_run_file_names_the_file(tmp_path: Path):
    record = synthetic_run()
    record["series"]["t_s"] = record["series"]["t_s"][:-3]
    with pytest.raises(HilError, match=r"broken\.json: run series have different lengths"):
        render_report([write_json(tmp_path / "broken.json", record)])


def test_no_input_files():
    with pytest.raises(HilError, match="no result files"):
        render_report([])


# ------------------------------------------------------------------------------------------- CLI
def test_cli_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    from aeb_hil.hil_runner.cli import main

    run_path = write_json(tmp_path / "run.json", synthetic_run())
    out = tmp_path / "r.html"
    assert main(["report", str(run_path), "-o", str(out)]) == 0
    assert embedded_pngs(out.read_text(encoding="utf-8"))
    assert main(["report", str(tmp_path / "missing.json"), "-o", str(out)]) == 1
    assert "missing.json: no such file" in capsys.readouterr().err


def test_the_report_says_who_made_it_and_speaks_in_names(tmp_path: Path) -> None:
    """Issue 15.5: the report had no date, version or commit, and showed raw keys and Python
    lists (``ecu_fault_flags ['speed', ...]``, ``first_trigger 3``)."""
    run = {
        **synthetic_run(),
        "first_trigger": 3,
        "first_stage": 1,
        "ecu_fault_flags": ["speed", "imu"],
        "ecu_stages": ["level-a", "level-b"],
        "dut": "builtin",
        "bus": "in-process",
        "tool_version": "0.1.0",
        "git_commit": "abc1234",
        "date_utc": "2026-12-17T16:00:00+00:00",
    }
    text = render_report([write_json(tmp_path / "run.json", run)])
    assert "report made 20" in text and "aeb-hil" in text
    for shown in (
        "braking distance",  # AebTrigger 3
        "level a",  # AebStage 1
        "speed, imu",
        "level a, level b",
        "device under test",
        "abc1234",
        "2026-12-17T16:00:00+00:00",
    ):
        assert shown in text, shown
    assert "[&#x27;" not in text and "['" not in text  # no Python list text
    assert "NCAP score" not in text  # only NCAP grids have a score column


def test_run_figure_shows_stages_ttc_and_the_target_when_the_series_has_them() -> None:
    """Issue 15.5: no AEB stage/state, TTC or target was shown."""
    record = synthetic_run(brake_at_m=34.0)
    series = record["series"]
    n = len(series["t_s"])
    braking = [q > 0 for q in series["decel_request_mps2"]]
    first = braking.index(True)
    series["ecu_stage"] = [
        0 if not b else (1 if i < first + 20 else 2) for i, b in enumerate(braking)
    ]
    series["ecu_state"] = [3 if b else 1 for b in braking]
    series["ecu_ttc_s"] = [None if i > first + 5 else 2.0 for i in range(n)]
    series["target_to_path_m"] = [30.0 - 10.0 * t for t in series["t_s"]]
    fig = run_figure(record)
    decel_ax = fig.axes[0]
    labels = decel_ax.get_legend_handles_labels()[1]
    assert "stage: level a" in labels and "stage: level b" in labels
    twin = [ax for ax in fig.axes if ax.get_ylabel() == "time [s]"]
    assert twin, "no TTC axis"
    lines = {line.get_label() for line in twin[0].get_lines()}
    assert {"DUT's TTC", "target to the ego's path [s]"} <= lines


def test_the_stop_marker_follows_the_record_when_the_series_stops_between_samples() -> None:
    record = synthetic_run(brake_at_m=34.0)
    series = record["series"]
    series["ego_speed_mps"] = [max(v, 0.06) for v in series["ego_speed_mps"]]  # never <= 0.05
    labels = run_figure(record).axes[2].get_legend_handles_labels()[1]
    assert any(text.startswith("stopped ") for text in labels)


def test_grid_margins_keep_the_smallest_gap_of_the_avoided_runs() -> None:
    from aeb_hil.hil_runner.plots import grid_margins

    runs = [
        {"ego_kph": 10, "target_kph": 10, "collision": False, "min_gap_m": 3.0},
        {"ego_kph": 10, "target_kph": 10, "collision": False, "min_gap_m": 1.5},  # another seed
        {"ego_kph": 10, "target_kph": 20, "collision": True, "min_gap_m": 0.0},
        {"ego_kph": 20, "target_kph": 10, "error": "boom"},
    ]
    gaps = grid_margins(runs, [10.0, 20.0], [10.0, 20.0])
    assert gaps[0, 0] == 1.5
    assert np.isnan(gaps[0, 1]) and np.isnan(gaps[1, 0]) and np.isnan(gaps[1, 1])


def test_a_run_that_did_not_stop_says_what_happened_not_a_dash(tmp_path: Path) -> None:
    run = {**synthetic_run(), "stop_distance_m": None, "path_entry_speed_kph": 19.7}
    text = render_report([write_json(tmp_path / "run.json", run)])
    assert "entered the target&#x27;s path at 19.7 km/h" in text


def test_run_figure_draws_the_plant_world_from_above_when_the_record_has_it() -> None:
    """Issue 16: the plots use the same boxes as the plant (here two parked cars)."""
    from aeb_hil.hil_runner.commands import series
    from aeb_hil.hil_runner.scenario import Scenario
    from aeb_hil.hil_runner.sim import run as run_scenario

    result = run_scenario(
        Scenario(
            system="radar",
            layout="ncap-cccscp",
            impact_side="farside",
            field="open",
            ego_kph=30,
            target_kph=30,
        )
    )
    record = {**result.record, "series": series(result.truth)}
    assert len(record["obstacles"]) == 3  # the parked cars of the row
    fig = run_figure(record)
    plan = [ax for ax in fig.axes if ax.get_title().startswith("(d) plan view")]
    assert plan, "no plan view"
    outlines = {tuple(np.round(p.get_xy()[:4], 6).ravel()) for p in plan[0].patches}
    for poly in record["obstacles"]:
        assert tuple(np.round(np.asarray(poly, dtype=float), 6).ravel()) in outlines
    without = {k: v for k, v in record.items() if k != "ego_length_m"}
    assert not any(ax.get_title().startswith("(d)") for ax in run_figure(without).axes)
