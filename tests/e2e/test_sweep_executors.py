"""Sweeps on the local process pool and on a local dask cluster give the same results."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sweep import grid_scenarios, summarise, sweep

pytestmark = pytest.mark.slow

SPEEDS = [(10.0, 30.0), (30.0, 30.0), (50.0, 20.0), (60.0, 60.0)]


def _scenarios() -> list[Scenario]:
    return [
        Scenario(system="radar", field="obstructed", ego_kph=e, target_kph=t) for e, t in SPEEDS
    ]


def _verdicts(runs: list[dict]) -> list[tuple]:
    return [(r["ego_kph"], r["target_kph"], r["collision"], r["min_gap_m"]) for r in runs]


def test_local_pool_matches_serial() -> None:
    serial = sweep(_scenarios(), jobs=1)
    pooled = sweep(_scenarios(), jobs=2)
    assert _verdicts(serial) == _verdicts(pooled)


def test_dask_local_cluster_matches_local() -> None:
    pytest.importorskip("dask.distributed")
    local = sweep(_scenarios(), jobs=2)
    progress: list[int] = []
    dask = sweep(_scenarios(), jobs=2, executor="dask", progress=lambda d, n: progress.append(d))
    assert _verdicts(dask) == _verdicts(local)
    assert progress[-1] == len(SPEEDS)


def test_ray_without_ray_installed_is_a_clear_error() -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        from aeb_hil.bus.errors import HilError

        with pytest.raises(HilError, match="pip install ray"):
            sweep(_scenarios()[:1], executor="ray")
    else:
        pytest.skip("ray is installed: the ray executor is exercised by benchmarks instead")


def test_grid_sizes_and_summary() -> None:
    paper = grid_scenarios("paper", systems=["radar"], fields=["open", "obstructed"], mus=[0.85])
    assert len(paper) == 288
    ncap = grid_scenarios("ncap-cccscp", systems=["type-a"], fields=["obstructed"], mus=[0.85])
    assert len(ncap) == 2 * 49  # farside and nearside (issue 16)
    runs = [
        {"system": "radar", "field": "open", "mu": 0.85, "mu_map": 0.85, "collision": c}
        for c in (True, False, False)
    ]
    (group,) = summarise(runs, "ncap-cccscp")["groups"]
    assert group["avoided"] == 2 and group["collisions"] == 1
    assert group["score"] == pytest.approx(2 / 3)


def test_sweep_cli_writes_json_and_plot(tmp_path: Path) -> None:
    out, plot = tmp_path / "sweep.json", tmp_path / "sweep.png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "aeb_hil.hil_runner.cli",
            "sweep",
            "--grid",
            "paper",
            "--system",
            "radar",
            "--field",
            "open",
            "-j",
            "2",
            "--json",
            str(out),
            "--plot",
            str(plot),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["grid"] == "paper" and len(data["runs"]) == 144
    assert "144 runs" in proc.stdout
    assert "run/s" in proc.stderr or "%" in proc.stderr  # the progress bar
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
