"""Run one scenario closed-loop in one of the three clocks and judge it.

- ``inprocess``: the plant and ECU nodes in this process on the zero-copy in-process bus
  (:mod:`aeb_hil.bus.inproc`), stepped by the one stepped loop of :mod:`aeb_hil.bus.engine`:
  the same frame order as lockstep, hence the same numbers;
- ``lockstep``: ``aeb-plant`` and ``aeb-ecu`` (or an external DUT) as OS processes on the
  multi-process bus; the plant is the time master (``HIL_Tick`` / ``HIL_TickDone``);
- ``realtime``: the same processes, each on its own monotonic clock.

The separate-process modes are in :mod:`aeb_hil.hil_runner.processes`.
"""

from __future__ import annotations

import dataclasses
import secrets
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aeb_hil.bus.engine import InProcessExchange, run_stepped
from aeb_hil.bus.errors import HilError
from aeb_hil.bus.inproc import InProcessBus, InProcessChannel
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import FreshnessStore, load_key
from aeb_hil.ecu_emulator.logic.ecu import EcuParams
from aeb_hil.ecu_emulator.node import EcuNode, make_params
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.verdict import judge, outcome, setup_problems
from aeb_hil.plant.node import PlantNode

RECORD_META_KEYS = (
    "first_trigger",
    "first_stage",
    "brake_command_timeouts",
    "ecu_fault_flags",
    "ecu_states",
    "ecu_stages",
    # the static world, as the plant built it (the run plot's plan view)
    "ego_length_m",
    "ego_width_m",
    "target_length_m",
    "target_width_m",
    "lane_width_m",
    "target_from",
    "obstacles",
)


@dataclass
class RunResult:
    """The result JSON of a run (``record``) and the ground truth behind it (``truth``)."""

    record: dict[str, Any]
    truth: dict[str, Any] = field(repr=False)
    trace_frames: int | None = None


def result_record(
    scenario: Scenario,
    truth: Mapping[str, Any],
    *,
    dut_faults: Sequence[Mapping[str, Any]] = (),
    invalid_reasons: Sequence[str] = (),
) -> dict[str, Any]:
    """The result JSON of a run: the scenario, what happened, and PASS / FAIL / INVALID.

    ``dut_faults`` and ``invalid_reasons`` add what the runner saw to what the plant saw (a DUT
    process that exited, a trace that lost frames).
    """
    verdict = judge(truth)
    faults = sorted(
        [*truth.get("dut_faults", ()), *dut_faults], key=lambda f: float(f.get("t_s", 0.0))
    )
    invalid = [*truth.get("invalid_reasons", ()), *invalid_reasons]
    if scenario.variant == "collision":
        invalid += setup_problems(verdict, scenario.lead_s)
    result, reason = outcome(
        bool(verdict["collision"]),
        faults,
        invalid,
        activated=bool(verdict["aeb_activated"]),
        nuisance=scenario.variant != "collision",
        impact_speed_kph=float(verdict["impact_speed_kph"]),
    )
    record: dict[str, Any] = {
        "system": scenario.system,
        "field": scenario.field,
        "mu": scenario.mu,
        "mu_map": scenario.effective_mu_map,
        "ego_kph": scenario.ego_kph,
        "target_kph": scenario.target_kph,
        "latency_ms": scenario.latency_ms,
        "loss": scenario.loss,
        "seed": scenario.seed,
        "mode": scenario.mode,
        "verdict": result,
        "verdict_reason": reason,
        "passed": result == "PASS",
        "valid": result != "INVALID",
        "dut_faults": [dict(f) for f in faults],
        "invalid_reasons": invalid,
        **verdict,
        "end_reason": str(truth.get("end_reason", "")),
    }
    for timing in ("realtime", "lockstep"):  # how the bench spent its wall time
        if truth.get(timing):
            record[timing] = truth[timing]
    if scenario.variant != "collision":
        record["variant"] = scenario.variant
    if scenario.label:
        record["label"] = scenario.label
    if scenario.layout != "paper":  # the world it ran in (docs/dut-contract.md, result keys)
        record["layout"] = scenario.layout
        if scenario.impact_side is not None:
            record["impact_side"] = scenario.impact_side
        if scenario.world is not None:
            record["world"] = scenario.world
    for key in RECORD_META_KEYS:
        if key in truth:
            record[key] = truth[key]
    return record


def run(
    scenario: Scenario,
    *,
    bus_config: Mapping[str, Any] | None = None,
    trace: str | Path | None = None,
    dut_cmd: str | None = None,
    dut_external: bool = False,
    start_timeout_s: float = 3.0,
    kill: str | None = None,
    actuation: str = "pedal",
    rt: str = "auto",
) -> RunResult:
    """Run ``scenario`` in its mode and return the verdict (the Python API the CLI uses).

    ``kill``: fault injection, ``"ecu@S"`` or ``"plant@S"`` kills that process S seconds after
    the plant started; the run then ends with a :class:`HilError` naming the dead process.

    ``start_timeout_s``: how long the plant waits for the ECU (or DUT) to answer on the bus.

    ``actuation``: how our ECU emulator brakes, ``pedal`` (the paper's PI controller commands
    the pedal) or ``decel`` (a deceleration request the ESC tracks); a DUT chooses its own.

    ``rt``: realtime protections of the plant and our ECU (:mod:`aeb_hil.bus.rt`), ``auto`` or
    ``off``.
    """
    if scenario.mode == "inprocess":
        if dut_external:
            raise HilError("--dut external needs --mode lockstep or realtime (separate processes)")
        if kill:
            raise HilError("--kill needs --mode lockstep or realtime (separate processes)")
        return run_inprocess(scenario, trace=trace, actuation=actuation)
    from aeb_hil.hil_runner.processes import run_processes

    return run_processes(
        scenario,
        bus_config=bus_config,
        trace=trace,
        dut_cmd=dut_cmd,
        dut_external=dut_external,
        start_timeout_s=start_timeout_s,
        kill=kill,
        actuation=actuation,
        rt=rt,
    )


def run_inprocess(
    scenario: Scenario,
    *,
    trace: str | Path | None = None,
    ecu_params: EcuParams | None = None,
    plant_overrides: Mapping[str, Any] | None = None,
    actuation: str = "pedal",
) -> RunResult:
    """Plant and ECU in this process, stepped on simulated time.

    ``ecu_params`` replaces the ECU's parameters, ``plant_overrides`` fields of the plant
    configuration that ``scenario`` gives (calibration tools).
    """
    channel = InProcessChannel()
    with ExitStack() as stack:
        plant_bus = stack.enter_context(InProcessBus(channel))
        ecu_bus = stack.enter_context(InProcessBus(channel))
        recorder = None
        if trace is not None:
            from aeb_hil.bus.recorder import TraceRecorder

            rec_bus = stack.enter_context(InProcessBus(channel))
            recorder = stack.enter_context(TraceRecorder(rec_bus, trace))
        key, provisioned = run_key()
        config = scenario.plant_config(key)
        if plant_overrides:
            config = dataclasses.replace(config, **plant_overrides)
        plant = PlantNode(plant_bus, Codec(), config, FreshnessStore(key) if provisioned else None)
        params = ecu_params if ecu_params is not None else make_params(scenario.system)
        ecu = EcuNode(
            ecu_bus,
            Codec(),
            params,
            v2x_key=key,
            actuation=actuation,
            freshness=FreshnessStore(key) if provisioned else None,
        )
        run_stepped(
            plant.schedule, plant, InProcessExchange(ecu, ecu_bus, plant_bus, plant.receive)
        )
        truth = plant.truth()
        truth["ecu_rejected"] = dict(ecu.rejected)
        count = None
        if recorder is not None:
            recorder.drain()
            count = recorder.count
    record = result_record(scenario, truth)
    record["bus"] = "in-process"
    return RunResult(record, truth, count)


def run_key() -> tuple[bytes, bool]:
    """The V2X key of a run and whether it is configuration: the user's provisioned key
    ($AEB_HIL_V2X_KEY_FILE or $AEB_HIL_V2X_KEY), else a random key for this run only (which
    needs no freshness across restarts: no other run shares it)."""
    key = load_key()
    return (key, True) if key else (secrets.token_bytes(16), False)
