"""Run one scenario closed-loop in one of the three clocks and judge it.

- ``inprocess``: plant and ECU nodes in this process on python-can's ``virtual`` bus, stepped by
  one loop on simulated time (the same frame order as lockstep, hence the same numbers);
- ``lockstep``: ``aeb-plant`` and ``aeb-ecu`` (or an external DUT) as OS processes on the
  multi-process bus; the plant is the time master (HIL_Tick / HIL_TickDone);
- ``realtime``: the same processes, each on its own monotonic clock.
"""

from __future__ import annotations

import json
import os
import secrets
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import KEY_ENV, load_key
from aeb_hil.ecu_emulator.node import EcuNode, make_params
from aeb_hil.hil_runner.errors import HilError
from aeb_hil.hil_runner.inproc import InProcessBus, InProcessChannel
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.verdict import judge
from aeb_hil.plant.node import PlantConfig, PlantNode

PROCESS_POLL_S = 0.05


@dataclass
class RunResult:
    """The result JSON of a run (``record``) and the ground truth behind it (``truth``)."""

    record: dict[str, Any]
    truth: dict[str, Any] = field(repr=False)
    trace_frames: int | None = None


def result_record(scenario: Scenario, truth: Mapping[str, Any]) -> dict[str, Any]:
    verdict = judge(truth)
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
        **verdict,
        "end_reason": str(truth.get("end_reason", "")),
    }
    if scenario.variant != "collision":
        record["variant"] = scenario.variant
    if scenario.label:
        record["label"] = scenario.label
    for key in (
        "first_trigger",
        "first_stage",
        "brake_command_timeouts",
        "ecu_fault_flags",
        "ecu_states",
    ):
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
    start_timeout_s: float = 30.0,
    kill: str | None = None,
) -> RunResult:
    """Run ``scenario`` in its mode and return the verdict (the Python API the CLI uses).

    ``kill``: fault injection, ``"ecu@S"`` or ``"plant@S"`` kills that process S seconds after
    the plant started; the run then ends with a :class:`HilError` naming the dead process.

    ``start_timeout_s``: how long the plant waits for the ECU (or DUT) to answer on the bus.
    """
    if scenario.mode == "inprocess":
        if dut_external:
            raise HilError("--dut external needs --mode lockstep or realtime (separate processes)")
        if kill:
            raise HilError("--kill needs --mode lockstep or realtime (separate processes)")
        return run_inprocess(scenario, trace=trace)
    return run_processes(
        scenario,
        bus_config=bus_config,
        trace=trace,
        dut_cmd=dut_cmd,
        dut_external=dut_external,
        start_timeout_s=start_timeout_s,
        kill=kill,
    )


def parse_kill(kill: str | None) -> tuple[str, float] | None:
    """``"ecu@2.5"`` -> ("ECU", 2.5); None stays None."""
    if not kill:
        return None
    node, _, when = kill.partition("@")
    names = {"ecu": "ECU", "dut": "DUT", "plant": "plant"}
    try:
        seconds = float(when)
    except ValueError:
        seconds = -1.0
    if node.lower() not in names or seconds < 0:
        raise HilError(f"--kill: {kill!r} is not NODE@SECONDS with NODE ecu, dut or plant")
    return names[node.lower()], seconds


# --- inprocess ---------------------------------------------------------------------------------
def run_inprocess(scenario: Scenario, *, trace: str | Path | None = None) -> RunResult:
    channel = InProcessChannel()
    with ExitStack() as stack:
        plant_bus = stack.enter_context(InProcessBus(channel))
        ecu_bus = stack.enter_context(InProcessBus(channel))
        recorder = None
        if trace is not None:
            from aeb_hil.hil_runner.trace import TraceRecorder

            rec_bus = stack.enter_context(InProcessBus(channel))
            recorder = stack.enter_context(TraceRecorder(rec_bus, trace))
        key = run_key()
        plant = PlantNode(plant_bus, Codec(), PlantConfig.from_scenario(scenario, key))
        ecu = EcuNode(ecu_bus, Codec(), make_params(scenario.system), v2x_key=key)
        plant.start()
        while True:
            if plant.ecu_tick_due:
                now_s = plant.now_s
                while (msg := ecu_bus.recv(timeout=0)) is not None:
                    ecu.on_frame(msg, now_s)
                ecu.tick(now_s)
                plant.poll()
            if plant.finished:
                break
            plant.step()
        truth = plant.truth()
        truth["ecu_rejected"] = dict(ecu.rejected)
        count = None
        if recorder is not None:
            recorder.drain()
            count = recorder.count
    return RunResult(result_record(scenario, truth), truth, count)


# --- separate processes --------------------------------------------------------------------------
def _bus_args(config: Mapping[str, Any]) -> list[str]:
    args = ["-i", str(config["interface"]), "-c", str(config["channel"])]
    extra = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    if extra:
        args += ["--bus-kwargs", *(f"{k}={v}" for k, v in extra.items())]
    return args


def _node_command(module: str) -> list[str]:
    return [sys.executable, "-m", module]


class _Processes:
    """Child processes of a run, each in its own session so that nothing is left behind."""

    def __init__(self, env: Mapping[str, str]) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.env = {**os.environ, **env}
        # our console scripts (aeb-ecu, aeb-plant) live beside this interpreter, venv or not
        scripts = str(Path(sys.executable).parent)
        self.env["PATH"] = os.pathsep.join([scripts, self.env.get("PATH", "")])

    def start(self, name: str, argv: Sequence[str], log: Path) -> subprocess.Popen[bytes]:
        out = log.open("wb")
        try:
            proc = subprocess.Popen(
                list(argv),
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env=self.env,
            )
        except OSError as exc:
            raise HilError(f"cannot start {name} ({shlex.join(argv)}): {exc}") from None
        finally:
            out.close()
        self.procs[name] = proc
        return proc

    def dead(self) -> tuple[str, int] | None:
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                return name, code
        return None

    def stop_all(self, grace_s: float = 2.0) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                _signal_group(proc, 15)
        deadline = time.monotonic() + grace_s
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, 9)
                proc.wait()


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(text[-lines:])


def run_processes(
    scenario: Scenario,
    *,
    bus_config: Mapping[str, Any] | None = None,
    trace: str | Path | None = None,
    dut_cmd: str | None = None,
    dut_external: bool = False,
    start_timeout_s: float = 30.0,
    kill: str | None = None,
) -> RunResult:
    from aeb_hil.hil_runner.transport import default_bus_session, open_bus, session_env

    if dut_external and not dut_cmd and _private_bus(bus_config):
        raise HilError(
            "an ECU already on the bus needs a bus it can share: give -i socketcan -c vcan0, "
            "or start `hil bus` and pass -c ws://127.0.0.1:54701/ (or use --dut-cmd)"
        )
    with ExitStack() as stack:
        config = stack.enter_context(default_bus_session(bus_config))
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="aeb-hil-run-")))
        # children (our nodes and a DUT command) find the bus through python-can's variables
        # the run's V2X key is configuration of the gateway (plant) and the ECU, never code
        procs = _Processes({**session_env(config), KEY_ENV: run_key().hex()})
        stack.callback(procs.stop_all)
        recorder = None
        if trace is not None:
            from aeb_hil.hil_runner.trace import TraceRecorder

            rec_bus = stack.enter_context(open_bus(config))
            recorder = stack.enter_context(TraceRecorder(rec_bus, trace, threaded=True))
        bus_args = _bus_args(config)
        mode = scenario.mode
        if dut_external:
            if dut_cmd:
                procs.start("DUT", shlex.split(dut_cmd), workdir / "dut.log")
        else:
            procs.start(
                "ECU",
                [
                    *_node_command("aeb_hil.ecu_emulator.node"),
                    "--system",
                    scenario.system,
                    "--mode",
                    mode,
                    *bus_args,
                ],
                workdir / "ecu.log",
            )
        truth_path = workdir / "truth.npz"
        plant = procs.start(
            "plant",
            [
                *_node_command("aeb_hil.plant.node"),
                "--mode",
                mode,
                "--scenario",
                json.dumps(scenario.to_dict()),
                "--truth",
                str(truth_path),
                "--start-timeout",
                str(start_timeout_s),
                *bus_args,
            ],
            workdir / "plant.log",
        )
        plant_started = time.monotonic()
        deadline = plant_started + start_timeout_s + 20 * scenario.max_duration_s
        to_kill = parse_kill(kill)
        killed_at: float | None = None

        def _detail(log: Path) -> str:
            tail = _tail(log)
            text = f": {tail}" if tail else ""
            if killed_at is not None:
                text += f" (killed by --kill; detected {time.monotonic() - killed_at:.3f} s later)"
            return text

        while plant.poll() is None:
            if to_kill is not None and time.monotonic() - plant_started >= to_kill[1]:
                victim = procs.procs.get(to_kill[0])
                if victim is None:
                    raise HilError(f"--kill: no {to_kill[0]} process in this run")
                _signal_group(victim, 9)
                killed_at = time.monotonic()
                to_kill = None
            dead = procs.dead()
            if dead is not None and dead[0] != "plant":
                name, code = dead
                log = workdir / ("dut.log" if name == "DUT" else "ecu.log")
                raise HilError(
                    f"{name} process exited with status {code} during the run{_detail(log)}"
                )
            if time.monotonic() > deadline:
                raise HilError("run timed out: the plant did not finish")
            time.sleep(PROCESS_POLL_S)
        if plant.returncode != 0:
            raise HilError(
                f"plant process exited with status {plant.returncode} during the run"
                f"{_detail(workdir / 'plant.log')}"
            )
        procs.stop_all()
        truth = load_truth(truth_path)
        count = None
        if recorder is not None:
            recorder.drain()
            count = recorder.count
    return RunResult(result_record(scenario, truth), truth, count)


def run_key() -> bytes:
    """The V2X key of a run: $AEB_HIL_V2X_KEY when the user provisioned one, else random."""
    return load_key() or secrets.token_bytes(16)


def _private_bus(config: Mapping[str, Any] | None) -> bool:
    """Whether the run would get a private broker (nobody else can be on it)."""
    from aeb_hil.hil_runner.transport import vcan_available

    origin = getattr(config, "origin", "arguments") if config is not None else "default"
    return origin == "default" and not vcan_available()


def load_truth(path: Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as data:
        truth: dict[str, Any] = {k: data[k] for k in data.files if k != "meta"}
        meta = json.loads(str(data["meta"]))
    truth.update(meta)
    return truth
