"""Runs whose nodes are OS processes on a shared bus (the ``lockstep`` and ``realtime`` modes).

The runner starts ``aeb-ecu`` (or the DUT command) and ``aeb-plant`` in sessions of their own,
hands them the bus through python-can's ``CAN_INTERFACE``/``CAN_CHANNEL`` variables and the
run's V2X key through ``$AEB_HIL_V2X_KEY``, watches them, and reads the plant's ground truth
when it has finished. A node that dies, or a plant that does not finish, ends the run with one
:class:`~aeb_hil.bus.errors.HilError` naming it; nothing is left running.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from aeb_hil.bus.broker import default_bus_session, session_env
from aeb_hil.bus.config import open_bus, vcan_available
from aeb_hil.bus.errors import HilError
from aeb_hil.dbc.secoc import KEY_ENV
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import RunResult, result_record, run_key
from aeb_hil.plant.truth import load_truth

PROCESS_POLL_S = 0.05
STOP_GRACE_S = 2.0
ECU_MODULE = "aeb_hil.ecu_emulator.cli"
PLANT_MODULE = "aeb_hil.plant.cli"
RUN_TIME_FACTOR = 20  # a run may take this many times its simulated time before it times out
KILL_NODES = {"ecu": "ECU", "dut": "DUT", "plant": "plant"}


def parse_kill(kill: str | None) -> tuple[str, float] | None:
    """``"ecu@2.5"`` -> ("ECU", 2.5); None stays None."""
    if not kill:
        return None
    node, _, when = kill.partition("@")
    try:
        seconds = float(when)
    except ValueError:
        seconds = -1.0
    if node.lower() not in KILL_NODES or not seconds >= 0:
        raise HilError(f"--kill: {kill!r} is not NODE@SECONDS with NODE ecu, dut or plant")
    return KILL_NODES[node.lower()], seconds


def _bus_args(config: Mapping[str, Any]) -> list[str]:
    args = ["-i", str(config["interface"]), "-c", str(config["channel"])]
    extra = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    if extra:
        args += ["--bus-kwargs", *(f"{k}={v}" for k, v in extra.items())]
    return args


def _node_command(module: str) -> list[str]:
    return [sys.executable, "-m", module]


class Processes:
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

    def stop_all(self, grace_s: float = STOP_GRACE_S) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                signal_group(proc, 15)
        deadline = time.monotonic() + grace_s
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                signal_group(proc, 9)
                proc.wait()


def signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(text[-lines:])


def private_bus(config: Mapping[str, Any] | None) -> bool:
    """Whether the run would get a private broker (nobody else can be on it)."""
    origin = getattr(config, "origin", "arguments") if config is not None else "default"
    return origin == "default" and not vcan_available()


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
    if dut_external and not dut_cmd and private_bus(bus_config):
        raise HilError(
            "an ECU already on the bus needs a bus it can share: give -i socketcan -c vcan0, "
            "or start `hil bus` and pass -c ws://127.0.0.1:54701/ (or use --dut-cmd)"
        )
    to_kill = parse_kill(kill)
    with ExitStack() as stack:
        config = stack.enter_context(default_bus_session(bus_config))
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="aeb-hil-run-")))
        # children (our nodes and a DUT command) find the bus through python-can's variables;
        # the run's V2X key is configuration of the gateway (plant) and the ECU, never code
        procs = Processes({**session_env(config), KEY_ENV: run_key().hex()})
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
            ecu_argv = [*_node_command(ECU_MODULE), "--system", scenario.system, "--mode", mode]
            procs.start("ECU", [*ecu_argv, *bus_args], workdir / "ecu.log")
        truth_path = workdir / "truth.npz"
        plant = procs.start(
            "plant",
            [
                *_node_command(PLANT_MODULE),
                "--mode",
                mode,
                "--config",
                json.dumps(scenario.plant_config().to_dict()),
                "--truth",
                str(truth_path),
                "--start-timeout",
                str(start_timeout_s),
                *bus_args,
            ],
            workdir / "plant.log",
        )
        _watch(scenario, procs, plant, workdir, start_timeout_s, to_kill)
        procs.stop_all()
        truth = load_truth(truth_path)
        count = None
        if recorder is not None:
            recorder.drain()
            count = recorder.count
    return RunResult(result_record(scenario, truth), truth, count)


def _watch(
    scenario: Scenario,
    procs: Processes,
    plant: subprocess.Popen[bytes],
    workdir: Path,
    start_timeout_s: float,
    to_kill: tuple[str, float] | None,
) -> None:
    """Wait for the plant to finish; a dead node or a run over time is a HilError."""
    plant_started = time.monotonic()
    deadline = plant_started + start_timeout_s + RUN_TIME_FACTOR * scenario.max_duration_s
    killed_at: float | None = None

    def detail(log: Path) -> str:
        text = tail(log)
        text = f": {text}" if text else ""
        if killed_at is not None:
            text += f" (killed by --kill; detected {time.monotonic() - killed_at:.3f} s later)"
        return text

    while plant.poll() is None:
        if to_kill is not None and time.monotonic() - plant_started >= to_kill[1]:
            victim = procs.procs.get(to_kill[0])
            if victim is None:
                raise HilError(f"--kill: no {to_kill[0]} process in this run")
            signal_group(victim, 9)
            killed_at = time.monotonic()
            to_kill = None
        dead = procs.dead()
        if dead is not None and dead[0] != "plant":
            name, code = dead
            log = workdir / ("dut.log" if name == "DUT" else "ecu.log")
            raise HilError(f"{name} process exited with status {code} during the run{detail(log)}")
        if time.monotonic() > deadline:
            raise HilError("run timed out: the plant did not finish")
        time.sleep(PROCESS_POLL_S)
    if plant.returncode != 0:
        raise HilError(
            f"plant process exited with status {plant.returncode} during the run"
            f"{detail(workdir / 'plant.log')}"
        )
