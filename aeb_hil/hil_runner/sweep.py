"""Sweeps: many runs over a grid, in parallel (local processes, dask or ray), with progress.

Grids:
- ``paper``: ego and target 5, 10, ..., 60 km/h (144 cells), the paper's Figures 5-6;
- ``ncap-cccscp``: Euro NCAP 2026 car-to-car crossing, straight crossing path, in the
  protocol's own world (:mod:`aeb_hil.hil_runner.ncap`: its vehicles, synchronisation, the
  row of parked cars up to 60 km/h): ego and target 20-80 km/h in 10 km/h steps (49 cells) for
  farside and nearside, scored as the protocol scores it: a cell passes when the impact speed
  is 0 (collision avoided).
"""

from __future__ import annotations

import itertools
import queue
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import replace
from typing import Any

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner import ncap
from aeb_hil.hil_runner.scenario import Scenario

GRIDS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "paper": (tuple(float(v) for v in range(5, 61, 5)), tuple(float(v) for v in range(5, 61, 5))),
    "ncap-cccscp": (
        tuple(float(v) for v in range(20, 81, 10)),
        tuple(float(v) for v in range(20, 81, 10)),
    ),
}
EXECUTORS = ("local", "dask", "ray")
NUISANCE_VARIANTS = ("ahead", "behind", "parallel", "stops", "away")
NUISANCE_SPEEDS_KPH = (20.0, 40.0, 60.0)


def _changes(**values: object) -> dict[str, object]:
    return values


# the fault table: (label, changes to a 60/60 km/h run)
FAULTS: tuple[tuple[str, dict[str, object]], ...] = (
    *((f"5G loss {int(p * 100)} %", _changes(loss=p)) for p in (0.0, 0.1, 0.3, 0.5)),
    *((f"5G latency {ms} ms", _changes(latency_ms=float(ms))) for ms in (10, 50, 100, 200)),
    ("GNSS outage from 1 s", {"gnss_outage_s": 1.0}),
    ("right radar drops out", {"radar_dropout": "right"}),
    ("front radar drops out", {"radar_dropout": "front"}),
    ("map mu 0.85 on real 0.4", {"mu": 0.4, "mu_map": 0.85}),
    ("map mu 0.4 on real 0.85", {"mu": 0.85, "mu_map": 0.4}),
)
SPECIAL_GRIDS = ("nuisance", "faults")


def grid_scenarios(
    grid: str,
    *,
    systems: Sequence[str],
    fields: Sequence[str],
    mus: Sequence[float],
    mu_maps: Sequence[float | None] = (None,),
    base: Scenario | None = None,
    sides: Sequence[str] = ncap.SIDES,
) -> list[Scenario]:
    """Every scenario of ``grid`` for each combination of system, field, mu and map mu.

    ``nuisance``: targets that never cross the ego's path in time (5 variants x 3 x 3 speeds);
    ``faults``: the fault table at 60/60 km/h (5G loss and latency, GNSS outage, a radar
    dropping out, a wrong map friction).
    """
    base = base or Scenario()
    if grid == "nuisance":
        return [
            replace(base, system=system, field=fld, mu=mu, variant=variant, ego_kph=e, target_kph=t)
            for system, fld, mu in itertools.product(systems, fields, mus)
            for variant in NUISANCE_VARIANTS
            for e in NUISANCE_SPEEDS_KPH
            for t in NUISANCE_SPEEDS_KPH
        ]
    if grid == "faults":
        return [
            replace(
                base,
                system=system,
                field=fld,
                ego_kph=60.0,
                target_kph=60.0,
                label=label,
                **{"mu": mus[0], **changes},  # type: ignore[arg-type]
            )
            for system, fld in itertools.product(systems, fields)
            for label, changes in FAULTS
        ]
    if grid not in GRIDS:
        choices = ", ".join((*GRIDS, *SPECIAL_GRIDS))
        raise HilError(f"unknown grid {grid!r} (choose from {choices})")
    egos, targets = GRIDS[grid]
    if grid == "ncap-cccscp":
        return [
            replace(
                base,
                system=system,
                field="open",
                layout="ncap-cccscp",
                impact_side=side,
                mu=mu,
                mu_map=mu_map,
                ego_kph=ego,
                target_kph=target,
            )
            for system, side, mu, mu_map in itertools.product(systems, sides, mus, mu_maps)
            for ego in egos
            for target in targets
        ]
    return [
        replace(
            base, system=system, field=fld, mu=mu, mu_map=mu_map, ego_kph=ego, target_kph=target
        )
        for system, fld, mu, mu_map in itertools.product(systems, fields, mus, mu_maps)
        for ego in egos
        for target in targets
    ]


def world_name(run: Mapping[str, Any]) -> Any:
    """What a run's world is called in tables and titles: the NCAP impact side, the side an
    OpenSCENARIO file's target comes from, else the paper's field."""
    world = run.get("world")
    if isinstance(world, Mapping) and "target_from" in world:
        return f"target from the {world['target_from']}"
    return run.get("impact_side") or run.get("field")


SCENARIO_GRID_PREFIX = "openscenario:"  # hil sweep --scenario FILE: grid "openscenario:FILE"


def scored(grid: str) -> bool:
    """Grids scored as Euro NCAP scores them (a cell passes with impact speed 0)."""
    return grid == "ncap-cccscp" or grid.startswith(SCENARIO_GRID_PREFIX)


def _run_one(scenario_dict: dict[str, Any]) -> dict[str, Any]:
    from aeb_hil.hil_runner.sim import run

    scenario = Scenario.from_dict(scenario_dict)
    try:
        return run(scenario).record
    except Exception as exc:  # one failed cell must not lose the others
        return _error_record(scenario, exc)


def _error_record(scenario: Scenario, exc: Exception) -> dict[str, Any]:
    return {
        **scenario.to_dict(),
        "mu_map": scenario.effective_mu_map,
        "error": f"{type(exc).__name__}: {exc}",
    }


def _map_lockstep(items: list[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    """Lockstep runs on persistent nodes (:mod:`aeb_hil.hil_runner.persistent`): ``jobs``
    lanes, each its own private broker, plant and ECU, run after run."""
    from aeb_hil.hil_runner.persistent import LockstepSession
    from aeb_hil.hil_runner.processes import private_bus

    if jobs > 1 and not private_bus(None):
        raise HilError(
            "-j N in lockstep gives each lane a private broker; the default bus here is vcan0, "
            "which every lane would share: use -j 1"
        )
    with ExitStack() as stack:
        lanes: queue.SimpleQueue[LockstepSession] = queue.SimpleQueue()
        for _ in range(jobs):
            lanes.put(stack.enter_context(LockstepSession()))

        def one(item: dict[str, Any]) -> dict[str, Any]:
            scenario = Scenario.from_dict(item)
            lane = lanes.get()
            try:
                return lane.run(scenario).record
            except Exception as exc:  # one failed cell must not lose the others
                return _error_record(scenario, exc)
            finally:
                lanes.put(lane)

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            yield from pool.map(one, items)


def _map_local(items: list[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    if jobs <= 1:
        yield from map(_run_one, items)
        return
    chunk = max(1, min(16, len(items) // (jobs * 8) or 1))
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(_run_one, items, chunksize=chunk)


def _map_dask(items: list[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise HilError(
            "--executor dask needs dask[distributed]: pip install 'aeb-hil[dask]'"
        ) from None
    with (
        LocalCluster(
            n_workers=max(1, jobs),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        futures = client.map(_run_one, items, pure=False)
        order = {f.key: i for i, f in enumerate(futures)}
        results: list[dict[str, Any] | None] = [None] * len(items)
        for fut in as_completed(futures):
            results[order[fut.key]] = fut.result()
            yield {"__index__": order[fut.key]}
        for res in results:
            assert res is not None
            yield res


def _map_ray(items: list[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise HilError("--executor ray needs ray: pip install ray") from None
    ray.init(num_cpus=max(1, jobs), include_dashboard=False, ignore_reinit_error=True)
    try:
        remote = ray.remote(_run_one)
        refs = [remote.remote(item) for item in items]
        yield from ray.get(refs)
    finally:
        ray.shutdown()


def sweep(
    scenarios: Sequence[Scenario],
    *,
    jobs: int = 1,
    executor: str = "local",
    progress: bool | Callable[[int, int], None] = False,
    reuse_nodes: bool = True,
) -> list[dict[str, Any]]:
    """Run every scenario; results in the same order. ``progress`` shows a bar on stderr.

    Lockstep sweeps on the local executor run on persistent nodes (``jobs`` lanes), unless
    ``reuse_nodes`` is False: then every run starts its own broker and processes, one at a
    time, as ``hil run`` does. Realtime sweeps run one at a time."""
    if executor not in EXECUTORS:
        raise HilError(f"unknown executor {executor!r} (choose from {', '.join(EXECUTORS)})")
    if jobs < 1:
        raise HilError(f"-j must be at least 1, got {jobs}")
    items = [s.to_dict() for s in scenarios]
    modes = {s.mode for s in scenarios}
    lanes = modes == {"lockstep"} and reuse_nodes and executor == "local"
    if jobs > 1 and modes - {"inprocess"} and not lanes:
        raise HilError(
            "realtime runs, and lockstep runs in processes of their own or on dask/ray, run one "
            "at a time: use -j 1 (lockstep on the local executor runs -j N lanes)"
        )
    mapper = {"local": _map_local, "dask": _map_dask, "ray": _map_ray}[executor]
    if lanes:
        mapper = _map_lockstep
    bar = None
    callback = progress if callable(progress) else None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(items), unit="run", file=sys.stderr, dynamic_ncols=True)
    results: list[dict[str, Any]] = []
    done = 0
    try:
        for res in mapper(items, jobs):
            if "__index__" in res:  # dask: completion notice, results follow in order
                done += 1
            else:
                results.append(res)
                if executor != "dask":
                    done += 1
            if bar is not None:
                bar.n = done
                bar.refresh()
            if callback is not None:
                callback(done, len(items))
    finally:
        if bar is not None:
            bar.close()
    return results


def summarise(runs: Iterable[dict[str, Any]], grid: str) -> dict[str, Any]:
    """Per (system, field, mu, mu_map): cells, avoided, collisions, NCAP-style score."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in runs:
        key = (r.get("system"), world_name(r), r.get("mu"), r.get("mu_map"))
        groups.setdefault(key, []).append(r)
    out = []
    for (system, fld, mu, mu_map), rs in groups.items():
        errors = sum(1 for r in rs if "error" in r)
        avoided = sum(1 for r in rs if "error" not in r and not r["collision"])
        verdicts = [r.get("verdict") for r in rs if "error" not in r]
        entry = {
            "system": system,
            "field": fld,
            "mu": mu,
            "mu_map": mu_map,
            "cells": len(rs),
            "avoided": avoided,
            "collisions": len(rs) - avoided - errors,
            "errors": errors,
            "activations": sum(1 for r in rs if r.get("aeb_activated")),
            "passed": verdicts.count("PASS"),
            "failed": verdicts.count("FAIL"),
            "invalid": verdicts.count("INVALID"),
        }
        if scored(grid):
            entry["score"] = avoided / len(rs) if rs else 0.0
        out.append(entry)
    return {"groups": out}
