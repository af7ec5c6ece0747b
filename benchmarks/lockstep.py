"""Lockstep over the multi-process bus: simulated/wall, the per-tick exchange, start-up time.

    python benchmarks/lockstep.py [--reps 3] [--traced 1]

A run is ``hil_runner.sim.run(Scenario(mode="lockstep"))``: a private broker, ``aeb-ecu`` and
``aeb-plant`` as processes, the plant the time master (HIL_Tick / HIL_TickDone every 10 ms of
simulated time). The plant measures itself (``lockstep`` in the result JSON, on its
``perf_counter``): the handshake, the stepping (first exchange to the end), and per tick the
exchange (HIL_Tick sent -> every HIL_TickDone in: the bus hops and the ECU's work) and the
plant's own share (its 10 steps and their frames). Start-up and shut-down = wall time of
``run()`` minus the stepping. ``--traced`` runs also write a trace (what the recorder costs).

Persistent nodes (``hil sweep --mode lockstep``, :mod:`aeb_hil.hil_runner.persistent`): the
same run ``reps + 1`` times in one ``LockstepSession``; the first starts the nodes, the others
reuse them (their wall time minus their stepping is the per-run overhead of a sweep).

"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402


def lockstep_scenario() -> Scenario:
    """The benchmark's run: radar AEB, open field, ego and target at 60 km/h."""
    return Scenario(system="radar", field="open", ego_kph=60.0, target_kph=60.0, mode="lockstep")


def timed_run(scenario: Scenario, trace: Path | None = None) -> dict[str, Any]:
    from aeb_hil.hil_runner.sim import run

    start = time.perf_counter()
    result = run(scenario, trace=trace)
    wall_s = time.perf_counter() - start
    simulated_s = float(result.record["duration_s"])
    timing = result.record.get("lockstep") or {}
    stepping_s = timing.get("stepping_s")
    return {
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "sim_per_wall": simulated_s / wall_s,
        "end_reason": result.record.get("end_reason"),
        "traced": trace is not None,
        "stepping_s": stepping_s,
        "sim_per_stepping": timing.get("sim_per_stepping"),
        "startup_s": wall_s - stepping_s if stepping_s is not None else None,
        "handshake_s": timing.get("handshake_s"),
        "tick_wall_ms": timing.get("wall_per_tick_ms"),
        "rtt_median_ms": timing.get("exchange_p50_ms"),
        "rtt_p99_ms": timing.get("exchange_p99_ms"),
        "plant_share_median_ms": timing.get("plant_per_tick_ms"),
    }


def _timing(record: dict[str, Any], wall_s: float) -> dict[str, Any]:
    simulated_s = float(record["duration_s"])
    timing = record.get("lockstep") or {}
    stepping_s = timing.get("stepping_s")
    return {
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "sim_per_wall": simulated_s / wall_s,
        "stepping_s": stepping_s,
        "overhead_s": wall_s - stepping_s if stepping_s is not None else None,
    }


def persistent_runs(scenario: Scenario, reps: int) -> list[dict[str, Any]]:
    """``reps + 1`` runs in one session: the first starts the nodes (``reused`` False)."""
    from aeb_hil.hil_runner.persistent import LockstepSession

    runs = []
    with LockstepSession() as session:
        for i in range(reps + 1):
            start = time.perf_counter()
            record = session.run(scenario).record
            runs.append({**_timing(record, time.perf_counter() - start), "reused": i > 0})
    return runs


def _med(runs: list[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in runs if r.get(key) is not None]
    return statistics.median(values) if values else None


def measure(reps: int, traced: int) -> dict[str, Any]:
    """``reps`` runs without a trace (for simulated/wall), ``traced`` runs with one, and
    ``reps`` runs on persistent nodes."""
    scenario = lockstep_scenario()
    plain = [timed_run(scenario) for _ in range(reps)]
    with tempfile.TemporaryDirectory(prefix="aeb-bench-ls-") as tmp:
        traced_runs = [timed_run(scenario, Path(tmp) / f"ls{i}.log") for i in range(traced)]
    persistent = persistent_runs(scenario, reps)
    reused = [r for r in persistent if r["reused"]]
    med = _med

    return {
        "scenario": scenario.to_dict(),
        "reps": reps,
        "traced_reps": traced,
        "simulated_s": med(plain, "simulated_s"),
        "wall_s": med(plain, "wall_s"),
        "sim_per_wall": med(plain, "sim_per_wall"),
        "traced_wall_s": med(traced_runs, "wall_s"),
        "stepping_s": med(plain, "stepping_s"),
        "sim_per_stepping": med(plain, "sim_per_stepping"),
        "startup_s": med(plain, "startup_s"),
        "handshake_s": med(plain, "handshake_s"),
        "tick_wall_ms": med(plain, "tick_wall_ms"),
        "rtt_median_ms": med(plain, "rtt_median_ms"),
        "rtt_p99_ms": med(plain, "rtt_p99_ms"),
        "plant_share_median_ms": med(plain, "plant_share_median_ms"),
        "persistent_sim_per_wall": med(reused, "sim_per_wall"),
        "persistent_wall_s": med(reused, "wall_s"),
        "persistent_overhead_s": med(reused, "overhead_s"),
        "persistent_first_wall_s": persistent[0]["wall_s"],
        "runs": plain + traced_runs,
        "persistent_runs": persistent,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--traced", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    result = measure(args.reps, args.traced)
    for key, value in result.items():
        if key not in ("runs", "persistent_runs"):
            print(f"{key:<22} {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
