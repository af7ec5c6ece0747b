"""Lockstep over the multi-process bus: simulated/wall, the per-tick round trip, start-up time.

    python benchmarks/lockstep.py [--reps 3] [--traced 1]

A run is ``hil_runner.sim.run(Scenario(mode="lockstep"))``: a private broker, ``aeb-ecu`` and
``aeb-plant`` as processes, the plant the time master (HIL_Tick / HIL_TickDone every 10 ms of
simulated time). From a recorded trace of a run (:func:`lockstep_trace_figures`):

- stepping: from the first frame after the start handshake (the plant's frames of step 0) to the
  last frame; start-up and shut-down = wall time of ``run()`` minus the stepping;
- round trip of tick k: broker time of ``HIL_TickDone(k)`` minus broker time of ``HIL_Tick(k)``
  (the ECU's share of a tick: the broker -> ECU hop, its tick, its frames, the hop back);
- plant share: ``HIL_TickDone(k)`` -> the next ``HIL_Tick`` (10 plant steps and their frames).

Both ends are the broker's fan-out time (``time.time()`` in the broker process).
"""

from __future__ import annotations

import argparse
import itertools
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


import numpy as np  # noqa: E402

from aeb_hil.dbc.codec import Codec  # noqa: E402
from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402
from aeb_hil.hil_runner.trace import read_trace  # noqa: E402

TICK = "HIL_Tick"
DONE = "HIL_TickDone"
STEP_SIGNAL = "Step"


def lockstep_scenario() -> Scenario:
    """The benchmark's run: radar AEB, open field, ego and target at 60 km/h."""
    return Scenario(system="radar", field="open", ego_kph=60.0, target_kph=60.0, mode="lockstep")


def timed_run(scenario: Scenario, trace: Path | None = None) -> dict[str, Any]:
    from aeb_hil.hil_runner.sim import run

    start = time.perf_counter()
    result = run(scenario, trace=trace)
    wall_s = time.perf_counter() - start
    simulated_s = float(result.record["duration_s"])
    out: dict[str, Any] = {
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "sim_per_wall": simulated_s / wall_s,
        "end_reason": result.record.get("end_reason"),
        "traced": trace is not None,
    }
    if trace is not None:
        figures = lockstep_trace_figures(trace)
        out.update(figures)
        out["startup_s"] = wall_s - figures["stepping_s"]
        out["sim_per_stepping"] = simulated_s / figures["stepping_s"]
    return out


def lockstep_trace_figures(path: Path) -> dict[str, Any]:
    """Stepping time and per-tick round trips of a lockstep trace (see the module docstring)."""
    codec = Codec()
    tick_id, done_id = codec.frame_id(TICK), codec.frame_id(DONE)
    ticks: dict[int, float] = {}
    dones: dict[int, float] = {}
    first_data = last = None
    for msg in read_trace(path):
        last = msg.timestamp
        ident = msg.arbitration_id
        if ident in (tick_id, done_id) and not msg.is_extended_id:
            frame = codec.decode(msg)
            if frame is None or not frame.signals:
                continue
            step = int(frame.signals[STEP_SIGNAL])
            table = ticks if ident == tick_id else dones
            table.setdefault(step, msg.timestamp)  # the first one (the handshake repeats 0)
        elif first_data is None:
            first_data = msg.timestamp
    if first_data is None or last is None:
        raise ValueError(f"{path}: no plant frames in the trace")
    steps = sorted(k for k in ticks if k > 0 and k in dones)
    rtt = np.array([dones[k] - ticks[k] for k in steps])
    plant = np.array([ticks[b] - dones[a] for a, b in itertools.pairwise(steps) if b in ticks])
    stepping_s = last - first_data
    return {
        "stepping_s": stepping_s,
        "ticks": len(steps),
        "tick_wall_ms": 1000 * stepping_s / len(steps) if steps else None,
        "rtt_median_ms": 1000 * float(np.median(rtt)) if rtt.size else None,
        "rtt_p99_ms": 1000 * float(np.percentile(rtt, 99)) if rtt.size else None,
        "plant_share_median_ms": 1000 * float(np.median(plant)) if plant.size else None,
    }


def measure(reps: int, traced: int) -> dict[str, Any]:
    """``reps`` runs without a trace (for simulated/wall) and ``traced`` runs with one."""
    scenario = lockstep_scenario()
    plain = [timed_run(scenario) for _ in range(reps)]
    with tempfile.TemporaryDirectory(prefix="aeb-bench-ls-") as tmp:
        traced_runs = [timed_run(scenario, Path(tmp) / f"ls{i}.log") for i in range(traced)]

    def med(runs: list[dict[str, Any]], key: str) -> float | None:
        values = [r[key] for r in runs if r.get(key) is not None]
        return statistics.median(values) if values else None

    return {
        "scenario": scenario.to_dict(),
        "reps": reps,
        "traced_reps": traced,
        "simulated_s": med(plain, "simulated_s"),
        "wall_s": med(plain, "wall_s"),
        "sim_per_wall": med(plain, "sim_per_wall"),
        "traced_wall_s": med(traced_runs, "wall_s"),
        "stepping_s": med(traced_runs, "stepping_s"),
        "sim_per_stepping": med(traced_runs, "sim_per_stepping"),
        "startup_s": med(traced_runs, "startup_s"),
        "tick_wall_ms": med(traced_runs, "tick_wall_ms"),
        "rtt_median_ms": med(traced_runs, "rtt_median_ms"),
        "rtt_p99_ms": med(traced_runs, "rtt_p99_ms"),
        "plant_share_median_ms": med(traced_runs, "plant_share_median_ms"),
        "runs": plain + traced_runs,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--traced", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    result = measure(args.reps, args.traced)
    for key, value in result.items():
        if key != "runs":
            print(f"{key:<22} {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
