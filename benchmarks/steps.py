"""Inprocess cost per 1 kHz step: one run, and CPU time per step over a set of cells.

    python benchmarks/steps.py [--every 1]

One process, no pool: ``hil_runner.sim.run`` of each cell after one warm-up run, CPU time
(``time.process_time``) divided by the steps simulated (``duration_s`` x 1000). The cells: the
radar, Type A and Type B in the obstructed field at mu 0.85, seven ego/target pairs each
(21 runs). The single run is issue 14's: Type B, obstructed, ego and target 60 km/h.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402

PAIRS_KPH = ((20, 20), (40, 30), (60, 60), (50, 10), (30, 50), (10, 40), (60, 25))


def cells() -> list[Scenario]:
    return [
        Scenario(system=system, field="obstructed", ego_kph=float(ego), target_kph=float(tgt))
        for system in ("radar", "type-a", "type-b")
        for ego, tgt in PAIRS_KPH
    ]


def single_run() -> Scenario:
    return Scenario(system="type-b", field="obstructed", ego_kph=60.0, target_kph=60.0)


def _timed(scenario: Scenario) -> tuple[float, float, int]:
    from aeb_hil.hil_runner.sim import run

    wall, cpu = time.perf_counter(), time.process_time()
    record = run(scenario).record
    steps = round(float(record["duration_s"]) * 1000)
    return time.perf_counter() - wall, time.process_time() - cpu, steps


def measure(every: int = 1) -> dict[str, Any]:
    chosen = cells()[::every]
    _timed(chosen[0])  # imports, DBC, caches
    one_wall, one_cpu, one_steps = _timed(single_run())
    cpu_s, steps = 0.0, 0
    for scenario in chosen:
        _, cpu, n = _timed(scenario)
        cpu_s += cpu
        steps += n
    return {
        "single_wall_s": one_wall,
        "single_steps": one_steps,
        "single_us_per_step": one_cpu / one_steps * 1e6,
        "cells": len(chosen),
        "steps": steps,
        "cpu_s": cpu_s,
        "us_per_step": cpu_s / steps * 1e6,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=1, help="every N-th cell")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    result = measure(args.every)
    for key, value in result.items():
        print(f"{key:<20} {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
