"""The performance benchmarks of aeb-hil: one table of every figure, and JSON.

    python benchmarks/run.py [--quick] [--json out.json] [--only SECTION ...] [--keep-traces DIR]

Sections (docs/benchmarks.md explains each figure and its target):

- ``step``: inprocess cost per 1 kHz step, one Type B run and 21 obstructed cells in one
  process (``benchmarks/steps.py``; ``--quick``: every 3rd cell);
- ``sweep``: the paper reproduction, 1,008 inprocess runs at ``-j 2`` (``--quick``: every 10th
  run, 101 runs, and the full sweep's wall time extrapolated from them);
- ``scaling``: sweep wall time against the number of runs (1, 10, 100, 1,000: the 1,000 point is
  the paper sweep; not in ``--quick``) and against ``-j`` (1, 2); dask's local cluster against the
  local process pool on the same runs (the whole paper sweep, 1,008 runs; ``--quick`` 20;
  ``--dask-runs N``);
- ``lockstep``: one 60/60 km/h radar run over the multi-process bus: simulated/wall, per-tick round
  trip HIL_Tick -> HIL_TickDone from a trace, start-up time (wall minus stepping);
- ``realtime``: ``aeb-plant``/``aeb-ecu --mode realtime`` on a private broker, repeated until about
  60 s (``--quick``: 15 s) of plant stepping: the plant's step period and deadline misses, the ECU's
  reaction latency and request period, every periodic frame's period against its DBC cycle time;
- ``load``: the same with 80 % background bus load (``benchmarks/loadgen.py``): recorded == sent;
- ``transport``: ``benchmarks/transport.py`` (latency and throughput of the broker).

Every figure is a median over its repetitions (the table says how many) unless it says otherwise.
A section that fails is reported as failed and the others still run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent
REPO = BENCH_DIR.parent
for entry in (str(REPO), str(BENCH_DIR)):
    if entry not in sys.path:
        sys.path.insert(0, entry)

import lockstep  # noqa: E402
import numpy as np  # noqa: E402
import realtime  # noqa: E402
import steps  # noqa: E402
import sweeps  # noqa: E402

SECTIONS = ("step", "sweep", "scaling", "lockstep", "realtime", "load", "transport")

# targets (docs/benchmarks.md says where each comes from)
SWEEP_TARGET_S = 60.0
STEP_TARGET_US = 20.0  # inprocess cost per 1 kHz step
LOCKSTEP_TARGET_RATIO = 20.0  # stepping only
LOCKSTEP_RUN_TARGET_RATIO = 8.0  # the whole hil run, start-up included
LOCKSTEP_STARTUP_TARGET_S = 0.3
JITTER_P99_TARGET_MS = 0.5
MISS_THRESHOLD_MS = 2.0  # the plant counts a step later than this as a deadline miss
REACTION_P99_TARGET_MS = 2.0
ECU_SEND_P99_TARGET_MS = 1.0  # issue 14: ECU tick -> brake request sent, p99
PERIOD_TOLERANCE = 0.05
PLANT_STEP_MS = 1.0
BACKGROUND_LOAD = 0.8
MISMATCH = 0.2  # mean period more than 20 % off the DBC cycle time: sent at another rate


@dataclass(frozen=True, slots=True)
class Plan:
    """How much of each section to run."""

    quick: bool
    step_every: int  # every N-th cell of benchmarks/steps.py
    sweep_every: int  # 1: the full paper sweep
    scaling_counts: tuple[int, ...]
    scaling_reps_small: int  # repetitions of the 1- and 10-run sweeps
    j1_max_runs: int
    dask_runs: int
    lockstep_reps: int
    lockstep_traced: int
    realtime_stepping_s: float
    realtime_max_runs: int
    load_runs: int
    transport_args: tuple[str, ...]


FULL = Plan(
    quick=False,
    step_every=1,
    sweep_every=1,
    scaling_counts=(1, 10, 100),
    scaling_reps_small=3,
    j1_max_runs=100,
    dask_runs=1008,  # issue 14: the whole paper sweep on a local dask cluster vs the pool
    lockstep_reps=5,
    lockstep_traced=3,
    realtime_stepping_s=60.0,
    realtime_max_runs=12,
    load_runs=2,
    transport_args=(),
)
QUICK = Plan(
    quick=True,
    step_every=3,
    sweep_every=10,
    scaling_counts=(1, 10),
    scaling_reps_small=1,
    j1_max_runs=10,
    dask_runs=20,
    lockstep_reps=2,
    lockstep_traced=1,
    realtime_stepping_s=15.0,
    realtime_max_runs=4,
    load_runs=1,
    transport_args=("--pings", "500", "--frames", "10000"),
)


# --- machine ---------------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cores": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "loadavg_at_start": _loadavg(),
    }


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _median(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return statistics.median(present) if present else None


# --- sections --------------------------------------------------------------------------------
def section_step(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    return steps.measure(plan.step_every)


def section_sweep(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    scenarios = sweeps.paper_scenarios()
    chosen = sweeps.sample(scenarios, plan.sweep_every)
    result = sweeps.timed_sweep(chosen, jobs=2)
    result["paper_runs"] = len(scenarios)
    result["sampled"] = plan.sweep_every > 1
    factor = len(scenarios) / len(chosen)
    result["paper_wall_s"] = result["wall_s"] * factor
    result["paper_simulated_s"] = result["simulated_s"] * factor
    ctx["paper_sweep"] = result
    return result


def section_scaling(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    scenarios = sweeps.paper_scenarios()
    spread = sweeps.sample(scenarios, 10)  # 101 runs over all systems and cells

    def pick(n: int) -> list[Any]:
        return spread[:n] if n <= len(spread) else scenarios[:n]

    sweeps.timed_sweep(spread[:1], jobs=1)  # warm-up: imports and DBC parse of this process
    points: list[dict[str, Any]] = []
    for jobs in (1, 2):
        for n in plan.scaling_counts:
            if jobs == 1 and n > plan.j1_max_runs:
                continue
            reps = plan.scaling_reps_small if n <= 10 else 1
            runs = [sweeps.timed_sweep(pick(n), jobs=jobs) for _ in range(reps)]
            points.append(
                {
                    "runs": n,
                    "jobs": jobs,
                    "reps": reps,
                    "wall_s": _median([r["wall_s"] for r in runs]),
                    "runs_per_s": _median([r["runs_per_s"] for r in runs]),
                    "sim_per_wall": _median([r["sim_per_wall"] for r in runs]),
                    "errors": sum(r["errors"] for r in runs),
                }
            )
    paper = ctx.get("paper_sweep")
    if paper is not None and not paper.get("sampled"):
        points.append(
            {
                "runs": paper["runs"],
                "jobs": 2,
                "reps": 1,
                "wall_s": paper["wall_s"],
                "runs_per_s": paper["runs_per_s"],
                "sim_per_wall": paper["sim_per_wall"],
                "errors": paper["errors"],
                "note": "the paper sweep",
            }
        )
    executors: dict[str, Any] = {}
    chosen = pick(plan.dask_runs)
    if paper is not None and not paper.get("sampled") and len(chosen) == paper["runs"]:
        executors["local"] = dict(paper, note="the paper sweep above")  # the same 1,008 runs
    else:
        executors["local"] = sweeps.timed_sweep(chosen, jobs=2, executor="local")
    import logging

    quiet = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [log.level for log in quiet]
    for log in quiet:  # the cluster's shut-down logs closed connections as errors
        log.setLevel(logging.CRITICAL)
    try:
        executors["dask"] = sweeps.timed_sweep(chosen, jobs=2, executor="dask")
    except Exception as exc:  # dask not installed, or its cluster would not start
        executors["dask"] = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        for log, level in zip(quiet, levels, strict=True):
            log.setLevel(level)
    return {"points": points, "executors": executors, "executor_runs": len(chosen)}


def section_lockstep(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    return lockstep.measure(plan.lockstep_reps, plan.lockstep_traced)


def _realtime_scenarios() -> list[dict[str, Any]]:
    """Runs that end with the AEB braking (so that each has an activation): the radar in the
    open field and Type A (V2X) in the obstructed field, 60/60 and 50/40 km/h, in turn."""
    out = []
    for seed in range(100):
        for system, fld in (("radar", "open"), ("type-a", "obstructed")):
            speeds = (60.0, 60.0) if seed % 2 == 0 else (50.0, 40.0)
            out.append(
                {
                    "system": system,
                    "field": fld,
                    "ego_kph": speeds[0],
                    "target_kph": speeds[1],
                    "seed": seed,
                }
            )
    return out


def _realtime_runs(
    plan: Plan, *, load: float | None, max_runs: int, stepping_s: float, trace_dir: Path
) -> list[realtime.RealtimeRun]:
    from aeb_hil.bus.broker import BrokerProcess

    runs: list[realtime.RealtimeRun] = []
    total = 0.0
    with BrokerProcess.start(0) as broker:
        for i, scenario in enumerate(_realtime_scenarios()):
            if len(runs) >= max_runs or total >= stepping_s:
                break
            tag = "load" if load else "rt"
            run = realtime.realtime_run(
                broker.url, scenario, trace_dir / f"{tag}{i}.log", load=load, load_seed=i + 1
            )
            runs.append(run)
            total += run.simulated_s or 0.0
            _progress(
                f"  realtime run {len(runs)}: {scenario['system']} {run.end_reason} "
                f"{run.simulated_s} s, plant p99 {run.plant_period_p99_ms} ms"
                + (f", errors: {run.errors[0]}" if run.errors else "")
            )
    return runs


def _pooled_periods(runs: Sequence[realtime.RealtimeRun]) -> list[dict[str, Any]]:
    """Per message, the intervals of all runs pooled: p99 deviation from the DBC cycle time."""
    from aeb_hil.dbc.codec import Codec

    codec = Codec()
    pooled: dict[str, list[np.ndarray]] = {}
    cycles: dict[str, float] = {}
    for run in runs:
        for m in run.stats.messages:
            if m.cycle_time_s is None or len(m.timestamps) < 2:
                continue
            pooled.setdefault(m.name, []).append(np.diff(np.asarray(m.timestamps)))
            cycles[m.name] = m.cycle_time_s
    rows = []
    for name, parts in pooled.items():
        intervals = np.concatenate(parts)
        cycle = cycles[name]
        deviation = np.abs(intervals - cycle)
        try:
            event = codec.message(name).send_type == "Event"
        except Exception:
            event = False
        p99 = float(np.percentile(deviation, 99))
        rows.append(
            {
                "name": name,
                "cycle_ms": cycle * 1000,
                "intervals": int(intervals.size),
                "period_mean_ms": float(intervals.mean()) * 1000,
                "period_p99_ms": float(np.percentile(intervals, 99)) * 1000,
                "jitter_p99_ms": p99 * 1000,
                "jitter_p99_rel": p99 / cycle,
                "within_5pct_share": float(np.mean(deviation <= PERIOD_TOLERANCE * cycle + 1e-9)),
                "p99_within_5pct": p99 <= PERIOD_TOLERANCE * cycle,
                # a mean period this far off is a sending rate that differs from the DBC's
                "period_mismatch": abs(float(intervals.mean()) - cycle) > MISMATCH * cycle,
                "event": event,
            }
        )
    return sorted(rows, key=lambda r: (r["cycle_ms"], r["name"]))


def _realtime_summary(runs: Sequence[realtime.RealtimeRun]) -> dict[str, Any]:
    latencies = [
        r.latency_s * 1000
        for run in runs
        if run.stats.ecu is not None
        for r in run.stats.ecu.reactions
        if r.latency_s is not None
    ]
    direct = [
        r.latency_s * 1000
        for run in runs
        if run.stats.ecu is not None
        for r in run.stats.ecu.reactions
        if r.latency_s is not None and r.direct
    ]
    ecus = [run.stats.ecu for run in runs if run.stats.ecu is not None]
    misses = [r.plant_misses_over_2ms for r in runs if r.plant_misses_over_2ms is not None]
    return {
        "runs": len(runs),
        "stepping_s": sum(r.simulated_s or 0.0 for r in runs),
        "plant_period_p50_ms": _median([r.plant_period_p50_ms for r in runs]),
        "plant_period_p99_ms": _median([r.plant_period_p99_ms for r in runs]),
        "plant_period_p99_worst_ms": max(
            (r.plant_period_p99_ms for r in runs if r.plant_period_p99_ms is not None),
            default=None,
        ),
        "plant_period_max_ms": max(
            (r.plant_period_max_ms for r in runs if r.plant_period_max_ms is not None),
            default=None,
        ),
        "plant_misses_over_2ms": sum(misses) if misses else None,
        "plant_steps": round(sum((r.simulated_s or 0.0) * 1000 for r in runs)),
        "reaction_activations": len(latencies),
        "reaction_direct": len(direct),
        "reaction_p50_ms": float(np.percentile(latencies, 50)) if latencies else None,
        "reaction_p99_ms": float(np.percentile(latencies, 99)) if latencies else None,
        "reaction_max_ms": max(latencies) if latencies else None,
        "reaction_direct_p50_ms": float(np.percentile(direct, 50)) if direct else None,
        "reaction_direct_p99_ms": float(np.percentile(direct, 99)) if direct else None,
        "reaction_direct_max_ms": max(direct) if direct else None,
        "input_to_output_p50_ms": _median(
            [e.input_to_output_p50_s * 1000 for e in ecus if e.input_to_output_p50_s is not None]
        ),
        "input_to_output_p99_ms": _median(
            [e.input_to_output_p99_s * 1000 for e in ecus if e.input_to_output_p99_s is not None]
        ),
        "ecu_period_p99_ms": _median(
            [e.period_p99_s * 1000 for e in ecus if e.period_p99_s is not None]
        ),
        "ecu_on_time": _median([e.within_tolerance for e in ecus]),
        "ecu_send_p50_ms": _median([r.ecu_send_p50_ms for r in runs]),
        "ecu_send_p99_ms": _median([r.ecu_send_p99_ms for r in runs]),
        "ecu_send_p99_worst_ms": max(
            (r.ecu_send_p99_ms for r in runs if r.ecu_send_p99_ms is not None), default=None
        ),
        "ecu_wake_p50_ms": _median([r.ecu_wake_p50_ms for r in runs]),
        "ecu_wake_p99_ms": _median([r.ecu_wake_p99_ms for r in runs]),
        "ecu_send_max_ms": max(
            (r.ecu_send_max_ms for r in runs if r.ecu_send_max_ms is not None), default=None
        ),
        "counter_gaps": sum(sum(m.counter_gaps for m in r.stats.messages) for r in runs),
        "errors": [e for r in runs for e in r.errors],
        "per_run": [r.summary() for r in runs],
    }


def section_realtime(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    runs = _realtime_runs(
        plan,
        load=None,
        max_runs=plan.realtime_max_runs,
        stepping_s=plan.realtime_stepping_s,
        trace_dir=ctx["trace_dir"],
    )
    out = _realtime_summary(runs)
    out["periods"] = _pooled_periods(runs)
    return out


def section_load(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    runs = _realtime_runs(
        plan,
        load=BACKGROUND_LOAD,
        max_runs=plan.load_runs,
        stepping_s=float("inf"),
        trace_dir=ctx["trace_dir"],
    )
    out = _realtime_summary(runs)
    sent = [r.loadgen["sent"] for r in runs if r.loadgen]
    recorded = [r.background_recorded for r in runs if r.background_recorded is not None]
    out.update(
        {
            "background_load": BACKGROUND_LOAD,
            "background_sent": sum(sent),
            "background_recorded": sum(recorded),
            "background_identical": all(
                r.loadgen is not None and r.background_digest == r.loadgen.get("digest")
                for r in runs
            ),
            "background_fps": _median([r.loadgen["rate_fps"] for r in runs if r.loadgen]),
            "background_achieved_load": _median([r.loadgen["load"] for r in runs if r.loadgen]),
            "recorded_total": sum(r.recorded for r in runs),
        }
    )
    return out


def section_transport(plan: Plan, ctx: dict[str, Any]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "transport.json"
        proc = subprocess.run(
            [sys.executable, str(BENCH_DIR / "transport.py"), *plan.transport_args, "--json", out],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=REPO,
        )
        if proc.returncode != 0 or not out.exists():
            tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
            raise RuntimeError(f"benchmarks/transport.py failed ({proc.returncode}): {tail}")
        result: dict[str, Any] = json.loads(out.read_text())
    result["args"] = list(plan.transport_args)
    return result


SECTION_FUNCS: dict[str, Callable[[Plan, dict[str, Any]], dict[str, Any]]] = {
    "step": section_step,
    "sweep": section_sweep,
    "scaling": section_scaling,
    "lockstep": section_lockstep,
    "realtime": section_realtime,
    "load": section_load,
    "transport": section_transport,
}


# --- the table -------------------------------------------------------------------------------
def _f(value: Any, fmt: str = ".2f", unit: str = "") -> str:
    if value is None:
        return "-"
    return f"{format(value, fmt)}{unit}"


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "MISSED")


Row = tuple[str, str, str, str, str]  # figure, value, target, verdict, repetitions / notes


def table_rows(results: dict[str, Any], plan: Plan) -> list[Row]:
    rows: list[Row] = []
    for name in SECTIONS:
        res = results.get(name)
        if res is None:
            continue
        if "error" in res:
            rows.append((f"{name}: FAILED", res["error"][:60], "", "", ""))
            continue
        rows.extend(ROW_FUNCS[name](res, plan))
    return rows


def _rows_step(r: dict[str, Any], plan: Plan) -> list[Row]:
    return [
        (
            "one inprocess run (type-b, obstructed, 60/60)",
            _f(r["single_us_per_step"], ".1f", " µs/step"),
            f"<= {STEP_TARGET_US:g} µs/step",
            _verdict(r["single_us_per_step"] <= STEP_TARGET_US),
            f"{r['single_wall_s']:.2f} s wall for {r['single_steps'] / 1000:.2f} s simulated; "
            "CPU time",
        ),
        (
            "  inprocess CPU per 1 kHz step",
            _f(r["us_per_step"], ".1f", " µs/step"),
            f"<= {STEP_TARGET_US:g} µs/step",
            _verdict(r["us_per_step"] <= STEP_TARGET_US),
            f"{r['cells']} obstructed cells, {r['steps']} steps, one process",
        ),
    ]


def _rows_sweep(r: dict[str, Any], plan: Plan) -> list[Row]:
    note = (
        f"1 rep; {r['runs']} of {r['paper_runs']} runs (every {plan.sweep_every}th), "
        f"extrapolated x{r['paper_runs'] / r['runs']:.2f}"
        if r["sampled"]
        else "1 rep"
    )
    errors = f"; {r['errors']} runs failed" if r["errors"] else ""
    return [
        (
            f"paper sweep ({r['paper_runs']} runs, -j 2) wall",
            _f(r["paper_wall_s"], ".1f", " s"),
            f"< {SWEEP_TARGET_S:g} s",
            _verdict(r["paper_wall_s"] < SWEEP_TARGET_S),
            note + errors,
        ),
        ("  runs/s", _f(r["runs_per_s"], ".2f"), "", "", note),
        ("  simulated s / wall s", _f(r["sim_per_wall"], ".1f", "x"), "", "", note),
    ]


def _rows_scaling(r: dict[str, Any], plan: Plan) -> list[Row]:
    rows: list[Row] = []
    for p in r["points"]:
        rows.append(
            (
                f"sweep {p['runs']} runs -j {p['jobs']}",
                _f(p["wall_s"], ".2f", " s"),
                "",
                "",
                f"{p['reps']} rep(s), {p['runs_per_s']:.2f} runs/s"
                + (f", {p['note']}" if p.get("note") else ""),
            )
        )
    local, dask = r["executors"]["local"], r["executors"]["dask"]
    n = r["executor_runs"]
    rows.append(
        (
            f"{n} runs -j 2, local pool",
            _f(local.get("wall_s"), ".2f", " s"),
            "",
            "",
            "1 rep" + (f"; {local['note']}" if local.get("note") else ""),
        )
    )
    if "error" in dask:
        rows.append((f"{n} runs -j 2, dask LocalCluster", "failed", "", "", dask["error"][:50]))
    else:
        ratio = dask["wall_s"] / local["wall_s"]
        rows.append(
            (
                f"{n} runs -j 2, dask LocalCluster",
                _f(dask["wall_s"], ".2f", " s"),
                "",
                "",
                f"1 rep; dask/local = {ratio:.2f}",
            )
        )
    return rows


def _rows_lockstep(r: dict[str, Any], plan: Plan) -> list[Row]:
    reps = f"{r['reps']} reps"
    whole = r["sim_per_wall"]
    stepping = r["sim_per_stepping"]
    startup = r["startup_s"]
    rows: list[Row] = [
        (
            "lockstep 60/60 simulated / wall",
            _f(whole, ".2f", "x"),
            f">= {LOCKSTEP_RUN_TARGET_RATIO:g}x",
            _verdict(whole is not None and whole >= LOCKSTEP_RUN_TARGET_RATIO),
            f"{reps}; {r['simulated_s']:.2f} s simulated in {r['wall_s']:.2f} s (whole hil run)",
        ),
        (
            "  stepping only: simulated / wall",
            _f(stepping, ".2f", "x"),
            f">= {LOCKSTEP_TARGET_RATIO:g}x",
            _verdict(stepping is not None and stepping >= LOCKSTEP_TARGET_RATIO),
            reps + "; the plant's own clock",
        ),
        ("  wall per 10 ms tick", _f(r["tick_wall_ms"], ".2f", " ms"), "<= 0.5 ms", "", reps),
        (
            "  HIL_Tick -> every HIL_TickDone median / p99",
            f"{_f(r['rtt_median_ms'], '.2f')} / {_f(r['rtt_p99_ms'], '.2f')} ms",
            "",
            "",
            reps + "; bus hops and the ECU's tick",
        ),
        (
            "  plant's share per tick",
            _f(r["plant_share_median_ms"], ".2f", " ms"),
            "",
            "",
            reps + "; 10 steps and their frames",
        ),
        (
            "  start-up + shut-down (wall - stepping)",
            _f(startup, ".2f", " s"),
            f"<= {LOCKSTEP_STARTUP_TARGET_S:g} s",
            _verdict(startup is not None and startup <= LOCKSTEP_STARTUP_TARGET_S),
            f"{reps}; handshake {_f(r.get('handshake_s'), '.3f', ' s')}",
        ),
    ]
    return rows + _rows_persistent(r, reps)


def _rows_persistent(r: dict[str, Any], reps: str) -> list[Row]:
    """The same run on persistent nodes (lockstep sweeps); absent from older results."""
    if r.get("persistent_sim_per_wall") is None:
        return []
    whole = r["persistent_sim_per_wall"]
    overhead = r["persistent_overhead_s"]
    return [
        (
            "lockstep 60/60 on persistent nodes (sweeps)",
            _f(whole, ".2f", "x"),
            f">= {LOCKSTEP_RUN_TARGET_RATIO:g}x",
            _verdict(whole >= LOCKSTEP_RUN_TARGET_RATIO),
            f"{reps} reused; {r['persistent_wall_s']:.2f} s per run, the first (nodes "
            f"started) {r['persistent_first_wall_s']:.2f} s",
        ),
        (
            "  per-run overhead on persistent nodes",
            _f(overhead, ".3f", " s"),
            f"<= {LOCKSTEP_STARTUP_TARGET_S:g} s",
            _verdict(overhead is not None and overhead <= LOCKSTEP_STARTUP_TARGET_S),
            "wall - stepping: request, handshake, truth file, verdict",
        ),
    ]


def _rows_realtime(r: dict[str, Any], plan: Plan, title: str = "realtime") -> list[Row]:
    n = f"{r['runs']} runs, {r['stepping_s']:.1f} s stepped"
    p99 = r["plant_period_p99_ms"]
    jitter = None if p99 is None else p99 - PLANT_STEP_MS
    worst = r["plant_period_p99_worst_ms"]
    rows: list[Row] = [
        (
            f"{title}: plant step period p50 / p99 / max",
            f"{_f(r['plant_period_p50_ms'], '.3f')} / {_f(p99, '.3f')} / "
            f"{_f(r['plant_period_max_ms'], '.2f')} ms",
            "",
            "",
            f"{n}; median p50, p99 (worst p99 {_f(worst, '.3f')}), max of max",
        ),
        (
            "  plant step jitter p99 (p99 period - 1 ms)",
            _f(jitter, ".3f", " ms"),
            f"<= {JITTER_P99_TARGET_MS:g} ms",
            _verdict(None if jitter is None else jitter <= JITTER_P99_TARGET_MS),
            n,
        ),
        (
            f"  plant deadline misses > {MISS_THRESHOLD_MS:g} ms",
            f"{_f(r['plant_misses_over_2ms'], 'd')} of {r['plant_steps']}",
            "0",
            _verdict(
                None if r["plant_misses_over_2ms"] is None else r["plant_misses_over_2ms"] == 0
            ),
            n + "; sum",
        ),
        (
            "  ECU reaction latency p50 / p99 / max",
            f"{_f(r['reaction_direct_p50_ms'], '.2f')} / {_f(r['reaction_direct_p99_ms'], '.2f')}"
            f" / {_f(r['reaction_direct_max_ms'], '.2f')} ms",
            f"p99 <= {REACTION_P99_TARGET_MS:g} ms",
            _verdict(
                None
                if r["reaction_direct_p99_ms"] is None
                else r["reaction_direct_p99_ms"] <= REACTION_P99_TARGET_MS
            ),
            f"{r['reaction_direct']} direct activations (input frame in the activating ECU "
            "cycle); broker clock",
        ),
        (
            "  ... all activations p50 / p99 / max",
            f"{_f(r['reaction_p50_ms'], '.2f')} / {_f(r['reaction_p99_ms'], '.2f')} / "
            f"{_f(r['reaction_max_ms'], '.2f')} ms",
            "",
            "",
            f"{r['reaction_activations']} activations, from the last radar/V2X frame before",
        ),
        (
            "  ECU input -> next request p50 / p99",
            f"{_f(r['input_to_output_p50_ms'], '.2f')} / "
            f"{_f(r['input_to_output_p99_ms'], '.2f')} ms",
            "",
            "",
            n + "; median of runs",
        ),
        (
            "  ECU tick deadline -> AEB_BrakeRequest sent p50 / p99 / max",
            f"{_f(r.get('ecu_send_p50_ms'), '.3f')} / {_f(r.get('ecu_send_p99_ms'), '.3f')} / "
            f"{_f(r.get('ecu_send_max_ms'), '.2f')} ms",
            f"p99 <= {ECU_SEND_P99_TARGET_MS:g} ms",
            _verdict(
                None
                if r.get("ecu_send_p99_ms") is None
                else r["ecu_send_p99_ms"] <= ECU_SEND_P99_TARGET_MS
            ),
            f"{n}; the ECU's own clock; median p50, p99 (worst "
            f"{_f(r.get('ecu_send_p99_worst_ms'), '.3f')}), max of max; of it the wake-up "
            f"p50 {_f(r.get('ecu_wake_p50_ms'), '.3f')} / "
            f"p99 {_f(r.get('ecu_wake_p99_ms'), '.3f')}",
        ),
        (
            "  ECU AEB_BrakeRequest period p99",
            _f(r["ecu_period_p99_ms"], ".2f", " ms"),
            "<= 10.5 ms",
            _verdict(None if r["ecu_period_p99_ms"] is None else r["ecu_period_p99_ms"] <= 10.5),
            f"{n}; median of runs; on time {_f(r['ecu_on_time'], '.1%')}",
        ),
    ]
    periods = r.get("periods")
    if periods:
        mismatched = [p for p in periods if p["period_mismatch"]]
        cyclic = [p for p in periods if not p["event"] and not p["period_mismatch"]]
        ok = [p for p in cyclic if p["p99_within_5pct"]]
        worst_p = max(cyclic, key=lambda p: p["jitter_p99_rel"]) if cyclic else None
        rows.append(
            (
                "  periodic frames with p99 period within 5 %",
                f"{len(ok)} of {len(cyclic)}",
                f"{len(cyclic)} of {len(cyclic)}",
                _verdict(len(ok) == len(cyclic)),
                f"pooled over {r['runs']} runs; worst {worst_p['name']} "
                f"{100 * worst_p['jitter_p99_rel']:.0f} %"
                if worst_p
                else "",
            )
        )
        if mismatched:
            rows.append(
                (
                    "  frames not sent at their DBC cycle time",
                    ", ".join(p["name"] for p in mismatched),
                    "none",
                    _verdict(False),
                    "; ".join(
                        f"{p['name']} mean {p['period_mean_ms']:.1f} ms vs {p['cycle_ms']:g} ms"
                        for p in mismatched
                    ),
                )
            )
    return rows


def _rows_load(r: dict[str, Any], plan: Plan) -> list[Row]:
    identical = r["background_identical"]
    rows: list[Row] = [
        (
            "80 % load: background frames recorded / sent",
            f"{r['background_recorded']} / {r['background_sent']}",
            "equal",
            _verdict(r["background_recorded"] == r["background_sent"] and identical),
            f"{r['runs']} run(s); {_f(r['background_fps'], '.0f')} frames/s, load "
            f"{_f(r['background_achieved_load'], '.1%')}; same frames in order: {identical}",
        ),
        (
            "  node frames lost (alive-counter gaps)",
            str(r["counter_gaps"]),
            "0",
            _verdict(r["counter_gaps"] == 0),
            f"{r['recorded_total']} frames recorded in all",
        ),
    ]
    for row in _rows_realtime(r, plan, title="80 % load"):
        if "period" in row[0] or "misses" in row[0] or "jitter" in row[0]:
            rows.append(row)
    return rows


def _rows_transport(r: dict[str, Any], plan: Plan) -> list[Row]:
    args = " ".join(r.get("args") or []) or "defaults"
    return [
        (
            "transport round trip median / p99",
            f"{_f(r['rtt_median_ms'], '.3f')} / {_f(r['rtt_p99_ms'], '.3f')} ms",
            "",
            "",
            f"{r['pings']} pings ({args})",
        ),
        (
            "  one way median / p99",
            f"{_f(r['one_way_median_ms'], '.3f')} / {_f(r['one_way_p99_ms'], '.3f')} ms",
            "",
            "",
            "half the round trip",
        ),
        (
            "  throughput delivered (lost)",
            f"{_f(r['delivered_fps'], '.0f')} frames/s ({r['lost']})",
            "",
            "",
            f"{r['frames']} frames, {r['sinks']} sink(s), in order: {r['in_order']}",
        ),
    ]


ROW_FUNCS: dict[str, Callable[[dict[str, Any], Plan], list[Row]]] = {
    "step": _rows_step,
    "sweep": _rows_sweep,
    "scaling": _rows_scaling,
    "lockstep": _rows_lockstep,
    "realtime": _rows_realtime,
    "load": _rows_load,
    "transport": _rows_transport,
}


def format_table(rows: Sequence[Row], info: dict[str, Any], plan: Plan) -> str:
    head: Row = ("figure", "value", "target", "verdict", "repetitions / notes")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    lines = [
        f"aeb-hil benchmarks ({'--quick' if plan.quick else 'full'}): {info['cores']} cores, "
        f"{info['cpu']}, Python {info['python']}, load average at start "
        f"{info.get('loadavg_at_start')}",
        "  ".join(h.ljust(w) for h, w in zip(head[:4], widths, strict=True)) + "  " + head[4],
    ]
    for row in rows:
        lines.append(
            "  ".join(c.ljust(w) for c, w in zip(row[:4], widths, strict=True)) + "  " + row[4]
        )
    return "\n".join(lines)


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about 2-3 minutes instead of ~10")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=None, metavar="SECTION")
    parser.add_argument("--keep-traces", type=Path, default=None, metavar="DIR")
    parser.add_argument(
        "--dask-runs",
        type=int,
        default=None,
        metavar="N",
        help="runs of the dask-vs-local-pool comparison (section scaling; default 1008, quick 20)",
    )
    args = parser.parse_args(argv)
    if args.dask_runs is not None and args.dask_runs < 1:
        parser.error(f"--dask-runs must be at least 1, got {args.dask_runs}")
    import can

    can.set_logging_level("error")
    plan = QUICK if args.quick else FULL
    if args.dask_runs is not None:
        plan = dataclasses.replace(plan, dask_runs=args.dask_runs)
    info = machine_info()
    results: dict[str, Any] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="aeb-bench-") as tmp:
        trace_dir = args.keep_traces or Path(tmp)
        trace_dir.mkdir(parents=True, exist_ok=True)
        ctx: dict[str, Any] = {"trace_dir": trace_dir}
        for name in args.only or SECTIONS:
            _progress(f"[{time.perf_counter() - started:6.1f} s] {name} ...")
            before = _loadavg()
            t0 = time.perf_counter()
            try:
                res = SECTION_FUNCS[name](plan, ctx)
            except Exception as exc:
                res = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
                _progress(f"  {name} failed: {res['error']}")
            res["section_wall_s"] = time.perf_counter() - t0
            res["loadavg_before"] = before
            res["loadavg_after"] = _loadavg()
            results[name] = res
    info["total_wall_s"] = time.perf_counter() - started
    info["loadavg_at_end"] = _loadavg()
    table = format_table(table_rows(results, plan), info, plan)
    loads = ", ".join(
        f"{name} {_f(res['loadavg_before'][0], '.1f')}->{_f(res['loadavg_after'][0], '.1f')}"
        for name, res in results.items()
        if res.get("loadavg_before") and res.get("loadavg_after")
    )
    table += f"\n1-minute load average before->after each section: {loads}"
    print(table)
    print(
        f"total {info['total_wall_s']:.0f} s; load average at end {info['loadavg_at_end']} "
        f"(a loaded machine slows every figure; see docs/benchmarks.md)"
    )
    if args.json is not None:
        payload = {"machine": info, "quick": plan.quick, "table": table, "results": results}
        args.json.write_text(json.dumps(_jsonable(payload), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
