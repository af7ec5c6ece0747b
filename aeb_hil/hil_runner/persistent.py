"""Lockstep runs on nodes that outlive a run: the runner's sweeps (``hil sweep --mode lockstep``).

A lockstep run in processes of its own (:mod:`aeb_hil.hil_runner.processes`) spends about 1 s
starting and stopping a broker, the plant and the ECU. A :class:`LockstepSession` starts them
once and runs scenario after scenario on them:

- the plant runs as ``aeb-plant --serve``: each run is one JSON request on its control pipe,
  answered ``done`` once the truth is written (:func:`aeb_hil.plant.cli.serve_runs`);
- at the end of each run the plant sends ``HIL_RunControl`` Reset with the run's ``RunId``, and
  our ECU waits for the next handshake, where it starts again as at power-on
  (:func:`aeb_hil.bus.lockstep.serve`, ``renew``);
- each run still has its own ``RunId`` and its own V2X key: the runner rewrites the key file
  (same path, atomic replace) before it asks for the run, and both nodes read it at the run's
  start, as a process started for the run would.

The ECU is started again when the next scenario needs another ``--system``, and after any run
where it misbehaved (a DUT fault) or exited: a run never inherits a suspect ECU. A plant that
dies or does not finish is the bench's error, as in a run of its own; the session starts a new
plant for the next run. Only our ECU emulator serves run after run (an outside DUT cannot be
assumed to know Reset: ``--dut-cmd`` runs start their processes per run).
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import tempfile
import time
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Any

from aeb_hil.bus.broker import default_bus_session, session_env
from aeb_hil.bus.errors import HilError
from aeb_hil.dbc.secoc import KEY_ENV, KEY_FILE_ENV, STORE_ENV, write_key_file
from aeb_hil.hil_runner.processes import (
    DUT,
    ECU_MODULE,
    OWNER_FILE,
    PLANT_MODULE,
    PLANT_STOP_S,
    PROCESS_POLL_S,
    RUN_DIR_PREFIX,
    RUN_TIME_FACTOR,
    STOP_GRACE_S,
    Processes,
    _bus_args,
    _ControlPipe,
    _node_command,
    _runner_faults,
    _Watch,
    bus_label,
    remove_stale_run_dirs,
    signal_group,
    tail,
)
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import RunResult, result_record, run_key
from aeb_hil.plant.config import RUN_ID_MAX
from aeb_hil.plant.truth import load_truth

PLANT = "plant"


class LockstepSession:
    """One broker, one serving plant and one ECU, for run after run (a context manager).

    ``run(scenario)`` gives the same :class:`RunResult` as a lockstep run in processes of its own
    (the same numbers: each run starts from fresh nodes); ``processes_started`` counts the node
    processes the session has started (the ECU again after a system change or a fault).
    """

    def __init__(
        self,
        *,
        bus_config: Any = None,
        start_timeout_s: float = 3.0,
        actuation: str = "pedal",
        rt: str = "auto",
    ) -> None:
        self.bus_config = bus_config
        self.start_timeout_s = start_timeout_s
        self.actuation = actuation
        self.rt = rt
        self.processes_started = 0
        self.runs = 0
        self._stack = ExitStack()
        self._ecu_system: str | None = None
        self._pipe: _ControlPipe | None = None

    def __enter__(self) -> LockstepSession:
        stack = self._stack
        try:
            remove_stale_run_dirs()
            self.config = stack.enter_context(default_bus_session(self.bus_config))
            self.workdir = Path(
                stack.enter_context(tempfile.TemporaryDirectory(prefix=RUN_DIR_PREFIX))
            )
            (self.workdir / OWNER_FILE).write_text(f"{os.getpid()}\n")
            self.key_path = self.workdir / "v2x-key"
            _, self._provisioned = run_key()
            env = {KEY_FILE_ENV: str(self.key_path)}
            if not self._provisioned:  # each run's own key: its freshness dies with the session
                env[STORE_ENV] = str(self.workdir / "secoc")
            self.procs = Processes({**session_env(self.config), **env}, drop=(KEY_ENV,))
            stack.callback(self._close)
            self.bus_args = _bus_args(self.config)
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stack.close()

    def _close(self) -> None:
        if self._pipe is not None:
            self._pipe.close()  # EOF: a serving plant ends after its run
            self._pipe = None
        self.procs.stop_all()

    # -- the processes ----------------------------------------------------------------------

    def _stop(self, name: str) -> None:
        proc = self.procs.procs.pop(name, None)
        if proc is None:
            return
        if name == PLANT and self._pipe is not None:
            self._pipe.close()
            self._pipe = None
        if proc.poll() is None:
            signal_group(proc, 15)
            try:
                proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                signal_group(proc, 9)
                proc.wait()
        if name == DUT:
            self._ecu_system = None

    def _ensure_ecu(self, system: str) -> None:
        proc = self.procs.procs.get(DUT)
        if proc is not None and proc.poll() is None and self._ecu_system == system:
            return
        self._stop(DUT)
        argv = [*_node_command(ECU_MODULE), "--system", system, "--mode", "lockstep"]
        argv += ["--actuation", self.actuation, "--rt", self.rt, *self.bus_args]
        self.procs.start(DUT, argv, self.workdir / "dut.log")
        self._ecu_system = system
        self.processes_started += 1

    def _ensure_plant(self) -> _ControlPipe:
        proc = self.procs.procs.get(PLANT)
        if proc is not None and proc.poll() is None and self._pipe is not None:
            return self._pipe
        self._stop(PLANT)
        pipe = _ControlPipe()
        fds = pipe.child_fds
        argv = [*_node_command(PLANT_MODULE), "--mode", "lockstep", "--serve"]
        argv += ["--control-fds", f"{fds[0]},{fds[1]}", "--rt", self.rt, *self.bus_args]
        try:
            self.procs.start(PLANT, argv, self.workdir / "plant.log", pass_fds=fds)
        finally:
            pipe.after_start()
        self._pipe = pipe
        self.processes_started += 1
        return pipe

    def _write_key(self, key: bytes) -> None:
        """The run's key at the one path both nodes read at a run's start (atomic, 0600)."""
        os.replace(write_key_file(key, self.workdir), self.key_path)

    # -- a run ------------------------------------------------------------------------------

    def run(self, scenario: Scenario) -> RunResult:
        if scenario.mode != "lockstep":
            raise HilError(f"a lockstep session runs lockstep scenarios, not {scenario.mode}")
        key, _ = run_key()
        self._write_key(key)
        self._ensure_ecu(scenario.system)
        pipe = self._ensure_plant()
        plant_config = replace(scenario.plant_config(), run_id=secrets.randbelow(RUN_ID_MAX) + 1)
        truth_path = self.workdir / "truth.npz"
        truth_path.unlink(missing_ok=True)
        request = {
            "config": plant_config.to_dict(),
            "truth": str(truth_path),
            "start_timeout": self.start_timeout_s,
        }
        try:
            pipe.send(json.dumps(request))
            watch = self._watch(scenario, pipe)
        except BaseException:
            self._stop(PLANT)  # nodes in an unknown state serve no further run
            self._stop(DUT)
            raise
        truth = load_truth(truth_path)
        faults = _runner_faults(watch, truth, self.workdir, None, False)
        if faults or truth.get("dut_faults") or watch.stopped_plant:
            self._stop(DUT)  # a suspect ECU is not handed the next run
        if watch.stopped_plant:
            self._stop(PLANT)
        self.runs += 1
        record = result_record(scenario, truth, dut_faults=faults)
        record["bus"] = bus_label(self.config)
        return RunResult(record, truth, None)

    def _watch(self, scenario: Scenario, pipe: _ControlPipe) -> _Watch:
        """Until the plant answers the run; stop its run when the ECU's process exits."""
        started = time.monotonic()
        deadline = started + self.start_timeout_s + RUN_TIME_FACTOR * scenario.max_duration_s
        deadline += 10.0
        watch = _Watch()
        plant = self.procs.procs[PLANT]
        dut = self.procs.procs.get(DUT)
        while True:
            line = pipe.poll(PROCESS_POLL_S)
            if line is not None and line.startswith("done"):
                break
            if line is not None and line.startswith("error"):
                raise HilError(f"plant refused the run: {line.partition(':')[2].strip()}")
            if dut is not None and watch.dut_exit is None and dut.poll() is not None:
                watch.dut_exit = (int(dut.returncode), time.monotonic() - started)
                signal_group(plant, 15)  # the run cannot go on without its DUT: stop at once
                watch.stopped_plant = True
                deadline = min(deadline, time.monotonic() + PLANT_STOP_S)
            if line is None and plant.poll() is not None:
                if pipe.poll(0) == "done":  # answered just before it exited (stopped)
                    break
                text = tail(self.workdir / "plant.log")
                raise HilError(
                    f"plant process exited with status {plant.returncode} during the run"
                    + (f": {text}" if text else "")
                )
            if time.monotonic() > deadline:
                raise HilError("run timed out: the plant did not finish")
        return watch
