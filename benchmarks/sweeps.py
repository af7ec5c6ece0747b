"""Sweep throughput (inprocess): the paper reproduction, and how it scales with runs, -j, executor.

    python benchmarks/sweeps.py [--sample 10] [-j 2]

The paper reproduction (:func:`paper_scenarios`, 1,008 runs on the 12 x 12 ``paper`` grid of
ego/target 5..60 km/h): radar AEB in the open and the obstructed field (288); Types A and B
obstructed at mu 0.85 and 0.4 (576); Type B with the wrong map, mu 0.4 real and 0.6 in the map
(144). Figures per sweep: wall time (``hil_runner.sweep.sweep`` including its process pool's
start-up), runs/s, simulated seconds (sum of the runs' ``duration_s``) per wall second.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402
from aeb_hil.hil_runner.sweep import grid_scenarios, sweep  # noqa: E402

PAPER_RUNS = 1008


def paper_scenarios() -> list[Scenario]:
    """The runs of the paper's Figures 5-8 (inprocess), in a fixed order."""
    base = Scenario(mode="inprocess")
    radar = grid_scenarios(
        "paper", systems=["radar"], fields=["open", "obstructed"], mus=[0.85], base=base
    )
    connected = grid_scenarios(
        "paper", systems=["type-a", "type-b"], fields=["obstructed"], mus=[0.85, 0.4], base=base
    )
    wrong_map = grid_scenarios(
        "paper", systems=["type-b"], fields=["obstructed"], mus=[0.4], mu_maps=[0.6], base=base
    )
    return radar + connected + wrong_map


def sample(scenarios: Sequence[Scenario], every: int) -> list[Scenario]:
    """Every ``every``-th scenario: a sample spread over all systems, fields and grid cells."""
    return list(scenarios[::every])


def timed_sweep(
    scenarios: Sequence[Scenario], *, jobs: int, executor: str = "local"
) -> dict[str, Any]:
    start = time.perf_counter()
    runs = sweep(scenarios, jobs=jobs, executor=executor)
    wall_s = time.perf_counter() - start
    ok = [r for r in runs if "error" not in r]
    simulated_s = sum(float(r.get("duration_s", 0.0)) for r in ok)
    errors = [r["error"] for r in runs if "error" in r]
    return {
        "runs": len(runs),
        "jobs": jobs,
        "executor": executor,
        "wall_s": wall_s,
        "runs_per_s": len(runs) / wall_s,
        "simulated_s": simulated_s,
        "sim_per_wall": simulated_s / wall_s,
        "wall_per_run_s": wall_s / len(runs) if runs else None,
        "errors": len(errors),
        "first_error": errors[0] if errors else None,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=1, help="run every N-th scenario")
    parser.add_argument("-j", "--jobs", type=int, default=2)
    parser.add_argument("--executor", default="local")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    scenarios = sample(paper_scenarios(), args.sample)
    result = timed_sweep(scenarios, jobs=args.jobs, executor=args.executor)
    for key, value in result.items():
        print(f"{key:<16} {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
