"""Runs whose nodes are OS processes on a shared bus (the ``lockstep`` and ``realtime`` modes).

The runner starts ``aeb-ecu`` (or the DUT command) and ``aeb-plant`` in sessions of their own,
hands them the bus through python-can's ``CAN_INTERFACE``/``CAN_CHANNEL`` variables and the
run's V2X key through ``$AEB_HIL_V2X_KEY``, watches them, and reads the plant's ground truth
when it has finished.

What the runner decides (docs/dut-contract.md, "Faults and verdicts"):

- the DUT's process exits during the run: a DUT fault ``exited`` (the run ends at once: the
  plant is stopped within one poll, :data:`PROCESS_POLL_S`), never a pass;
- a DUT command that cannot be started, a plant that dies or does not finish: the bench could
  not run the scenario, one :class:`~aeb_hil.bus.errors.HilError` naming it;
- ``--kill NODE@S``: the plant pauses at S simulated seconds (lockstep; it only reports the
  point in realtime) on a control pipe of its own, the runner kills the node, then resumes;
- in realtime, a trace whose bench frames show gaps in their alive counters lost frames: the
  run is INVALID (lockstep traces are written by the plant itself, on simulated time).

Nothing is left running.
"""

from __future__ import annotations

import json
import os
import secrets
import select
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from aeb_hil.bus import lean
from aeb_hil.bus.broker import default_bus_session, session_env
from aeb_hil.bus.config import open_bus, vcan_available
from aeb_hil.bus.errors import HilError
from aeb_hil.bus.recorder import TraceRecorder, needs_mf4_backend
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.secoc import KEY_ENV, KEY_FILE_ENV, STORE_ENV, write_key_file
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import RunResult, result_record, run_key
from aeb_hil.plant.config import RUN_ID_MAX, PlantConfig
from aeb_hil.plant.node import PlantNode, plant_schedule
from aeb_hil.plant.truth import load_truth

PROCESS_POLL_S = 0.01
STOP_GRACE_S = 2.0
PLANT_STOP_S = 10.0  # a stopped plant writes its truth within this
ECU_MODULE = "aeb_hil.ecu_emulator.cli"
PLANT_MODULE = "aeb_hil.plant.cli"
RUN_TIME_FACTOR = 20  # a run may take this many times its simulated time before it times out
DUT = "DUT"  # the device under test: our ECU emulator or the user's command
KILL_NODES = {"ecu": DUT, "dut": DUT, "plant": "plant"}
RUN_DIR_PREFIX = "aeb-hil-run-"
OWNER_FILE = "runner.pid"


def parse_kill(kill: str | None) -> tuple[str, float] | None:
    """``"ecu@2.5"`` -> ("DUT", 2.5) (ecu and dut both name the device under test)."""
    if not kill:
        return None
    node, _, when = kill.partition("@")
    try:
        seconds = float(when)
    except ValueError:
        seconds = -1.0
    if node.lower() not in KILL_NODES or not 0.0 <= seconds < 1e6:
        raise HilError(f"--kill: {kill!r} is not NODE@SECONDS with NODE ecu, dut or plant")
    return KILL_NODES[node.lower()], seconds


def remove_stale_run_dirs(root: Path | None = None) -> list[Path]:
    """Remove run directories whose runner is gone (a SIGKILLed ``hil`` cannot clean up after
    itself: the next run does). Only our own, and only those whose owner process has ended."""
    removed = []
    for path in Path(root or tempfile.gettempdir()).glob(f"{RUN_DIR_PREFIX}*"):
        try:
            if path.stat().st_uid != os.getuid():
                continue
            pid = int((path / OWNER_FILE).read_text().strip())
        except (OSError, ValueError):
            continue
        try:
            os.kill(pid, 0)
            continue  # still running
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


def _bus_args(config: Mapping[str, Any]) -> list[str]:
    args = ["-i", str(config["interface"]), "-c", str(config["channel"])]
    extra = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    if extra:
        args += ["--bus-kwargs", *(f"{k}={v}" for k, v in extra.items())]
    return args


def _node_command(module: str, *, mf4: bool = False) -> list[str]:
    """``python -m MODULE``; without ``mf4`` through :mod:`aeb_hil.bus.lean` (python-can's MF4
    backend not imported: 0.4 s less start-up per process)."""
    return [sys.executable, "-m", module] if mf4 else lean.command(module)


class Processes:
    """Child processes of a run, each in its own session so that nothing is left behind."""

    def __init__(self, env: Mapping[str, str], drop: Sequence[str] = ()) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.env = {k: v for k, v in os.environ.items() if k not in drop}
        self.env.update(env)
        # our console scripts (aeb-ecu, aeb-plant) live beside this interpreter, venv or not
        scripts = str(Path(sys.executable).parent)
        self.env["PATH"] = os.pathsep.join([scripts, self.env.get("PATH", "")])

    def start(
        self, name: str, argv: Sequence[str], log: Path, pass_fds: Sequence[int] = ()
    ) -> subprocess.Popen[bytes]:
        out = log.open("wb")
        try:
            proc = subprocess.Popen(
                list(argv),
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env=self.env,
                pass_fds=tuple(pass_fds),
            )
        except OSError as exc:
            raise HilError(f"cannot start {name} ({shlex.join(argv)}): {exc}") from None
        finally:
            out.close()
        self.procs[name] = proc
        return proc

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


@dataclass
class _Watch:
    """What the runner saw while the plant ran."""

    dut_exit: tuple[int, float] | None = None  # (status, wall s after the plant started)
    killed: list[str] = field(default_factory=list)
    stopped_plant: bool = False  # the runner stopped the plant (its DUT had gone)


class _ControlPipe:
    """The runner's end of the plant's control pipe (pause points for --kill)."""

    def __init__(self) -> None:
        self.to_plant_r, self.to_plant_w = os.pipe()
        self.from_plant_r, self.from_plant_w = os.pipe()
        self._reader: IO[str] = os.fdopen(self.from_plant_r, "r", encoding="ascii")
        self._writer: IO[str] = os.fdopen(self.to_plant_w, "w", encoding="ascii")

    @property
    def child_fds(self) -> tuple[int, int]:
        return self.to_plant_r, self.from_plant_w

    def after_start(self) -> None:
        os.close(self.to_plant_r)
        os.close(self.from_plant_w)

    def poll(self, timeout_s: float) -> str | None:
        ready, _, _ = select.select([self._reader], [], [], timeout_s)
        if not ready:
            return None
        line = self._reader.readline()
        return line.strip() if line else None

    def send(self, line: str) -> None:
        """One line to the plant (``--serve``: a run request)."""
        try:
            self._writer.write(line + "\n")
            self._writer.flush()
        except OSError as exc:
            raise HilError(f"the plant's control pipe is closed: {exc}") from None

    def resume(self) -> None:
        try:
            self._writer.write("resume\n")
            self._writer.flush()
        except OSError:
            pass

    def close(self) -> None:
        for stream in (self._reader, self._writer):
            try:
                stream.close()
            except OSError:
                pass


def run_processes(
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
    if dut_external and not dut_cmd and private_bus(bus_config):
        raise HilError(
            "an ECU already on the bus needs a bus it can share: give -i socketcan -c vcan0, "
            "or start `hil bus` and pass the URL it prints (-i remote -c "
            "ws://127.0.0.1:54701/TOKEN), or use --dut-cmd"
        )
    to_kill = parse_kill(kill)
    if to_kill is not None and to_kill[0] == DUT and dut_external and not dut_cmd:
        raise HilError("--kill ecu/dut needs a DUT the runner started (--dut-cmd)")
    remove_stale_run_dirs()
    with ExitStack() as stack:
        config = stack.enter_context(default_bus_session(bus_config))
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix=RUN_DIR_PREFIX)))
        (workdir / OWNER_FILE).write_text(f"{os.getpid()}\n")
        # children (our nodes and a DUT command) find the bus through python-can's variables;
        # the run's V2X key is configuration of the gateway (plant) and the ECU, never code,
        # handed on as a 0600 file in the run's private directory, never in the environment
        key, provisioned = run_key()
        key_env = {KEY_FILE_ENV: str(write_key_file(key, workdir))}
        if not provisioned:  # a key for this run only: its freshness lives and dies with the run
            key_env[STORE_ENV] = str(workdir / "secoc")
        procs = Processes({**session_env(config), **key_env}, drop=(KEY_ENV,))
        stack.callback(procs.stop_all)
        mode = scenario.mode
        recorder = None
        trace_path = Path(trace) if trace is not None else None
        if trace_path is not None and mode != "lockstep":
            rec_bus = stack.enter_context(open_bus(config))
            recorder = stack.enter_context(TraceRecorder(rec_bus, trace_path, threaded=True))
        bus_args = _bus_args(config)
        if dut_external:
            if dut_cmd:
                procs.start(DUT, shlex.split(dut_cmd), workdir / "dut.log")
        else:
            ecu_argv = [*_node_command(ECU_MODULE), "--system", scenario.system, "--mode", mode]
            ecu_argv += ["--actuation", actuation, "--rt", rt]
            procs.start(DUT, [*ecu_argv, *bus_args], workdir / "dut.log")
        plant_config = replace(scenario.plant_config(), run_id=secrets.randbelow(RUN_ID_MAX) + 1)
        truth_path = workdir / "truth.npz"
        mf4_trace = trace_path is not None and mode == "lockstep" and needs_mf4_backend(trace_path)
        plant_argv = [
            *_node_command(PLANT_MODULE, mf4=mf4_trace),
            "--mode",
            mode,
            "--config",
            json.dumps(plant_config.to_dict()),
            "--truth",
            str(truth_path),
            "--start-timeout",
            str(start_timeout_s),
            "--rt",
            rt,
            *bus_args,
        ]
        if trace_path is not None and mode == "lockstep":
            plant_argv += ["--trace", str(trace_path)]
        pipe = None
        if to_kill is not None:
            pipe = _ControlPipe()
            stack.callback(pipe.close)
            fds = pipe.child_fds
            plant_argv += ["--pause-at", f"{to_kill[1]:g}", "--control-fds", f"{fds[0]},{fds[1]}"]
        plant = procs.start(
            "plant", plant_argv, workdir / "plant.log", pass_fds=pipe.child_fds if pipe else ()
        )
        if pipe is not None:
            pipe.after_start()
        watch = _watch(scenario, procs, plant, workdir, start_timeout_s, to_kill, pipe)
        procs.stop_all()
        truth = _truth(truth_path, plant_config, watch)
        faults = _runner_faults(watch, truth, workdir, dut_cmd, dut_external)
        invalid: list[str] = []
        count = truth.get("trace_frames")
        if recorder is not None:
            recorder.drain()
            recorder.close()
            count = recorder.count
            invalid += _trace_loss(trace_path)
    record = result_record(scenario, truth, dut_faults=faults, invalid_reasons=invalid)
    record["bus"] = bus_label(config)
    return RunResult(record, truth, None if count is None else int(count))


def bus_label(config: Mapping[str, Any]) -> str:
    """``interface channel`` of a run's bus for its result, the broker's token left out."""
    return f"{config.get('interface')} {_without_token(config.get('channel'))}"


def _without_token(channel: object) -> str:
    """A broker URL without its token (the path), for results and reports that get shared."""
    text = str(channel)
    if text.startswith(("ws://", "wss://")):
        scheme, _, rest = text.partition("://")
        return f"{scheme}://{rest.split('/', 1)[0]}/<token>"
    return text


def _watch(
    scenario: Scenario,
    procs: Processes,
    plant: subprocess.Popen[bytes],
    workdir: Path,
    start_timeout_s: float,
    to_kill: tuple[str, float] | None,
    pipe: _ControlPipe | None,
) -> _Watch:
    """Wait for the plant to finish; stop it when the DUT's process has exited."""
    started = time.monotonic()
    deadline = started + start_timeout_s + RUN_TIME_FACTOR * scenario.max_duration_s + 10.0
    watch = _Watch()
    dut = procs.procs.get(DUT)
    while plant.poll() is None:
        line = pipe.poll(PROCESS_POLL_S) if pipe is not None else None
        if line is None and pipe is None:
            time.sleep(PROCESS_POLL_S)
        if line and line.startswith("pause") and to_kill is not None:
            victim = procs.procs.get(to_kill[0])
            if victim is None:
                raise HilError(f"--kill: no {to_kill[0]} process in this run")
            signal_group(victim, 9)
            victim.wait()
            watch.killed.append(to_kill[0])
            assert pipe is not None
            pipe.resume()
        if dut is not None and watch.dut_exit is None and dut.poll() is not None:
            watch.dut_exit = (int(dut.returncode), time.monotonic() - started)
            signal_group(plant, 15)  # the run cannot go on without its DUT: stop at once
            watch.stopped_plant = True
            deadline = min(deadline, time.monotonic() + PLANT_STOP_S)
        if time.monotonic() > deadline:
            raise HilError("run timed out: the plant did not finish")
    if plant.returncode != 0 and not (watch.dut_exit is not None and watch.stopped_plant):
        text = tail(workdir / "plant.log")
        killed = " (killed by --kill)" if "plant" in watch.killed else ""
        raise HilError(
            f"plant process exited with status {plant.returncode} during the run{killed}"
            + (f": {text}" if text else "")
        )
    if dut is not None and watch.dut_exit is None and dut.poll() is not None:
        watch.dut_exit = (int(dut.returncode), time.monotonic() - started)
    return watch


def _truth(path: Path, config: PlantConfig, watch: _Watch) -> dict[str, Any]:
    """The plant's ground truth; a plant stopped before it wrote any (its DUT exited while it
    was still starting) leaves the run at its start: the initial state, nothing happened."""
    if path.exists() or not watch.stopped_plant:
        return load_truth(path)
    plant = PlantNode(None, Codec(), config)
    plant.abort("aborted")
    return plant.truth()


def _runner_faults(
    watch: _Watch,
    truth: Mapping[str, Any],
    workdir: Path,
    dut_cmd: str | None,
    dut_external: bool,
) -> list[dict[str, Any]]:
    """The DUT faults only the runner can see: its process exited during the run."""
    if watch.dut_exit is None:
        return []
    status, _ = watch.dut_exit
    t = truth.get("t_s")
    end_s = float(t[-1]) if t is not None and len(t) else 0.0
    why = " (killed by --kill)" if DUT in watch.killed else ""
    text = tail(workdir / "dut.log")
    who = f"DUT process ({dut_cmd})" if dut_external and dut_cmd else "ECU process"
    detail = f"{who} exited with status {status}{why}" + (f": {text}" if text else "")
    return [{"t_s": round(end_s, 6), "kind": "exited", "count": 1, "detail": detail}]


def _trace_loss(path: Path | None) -> list[str]:
    """Gaps in the alive counters of the bench's own frames in a realtime trace: lost frames."""
    if path is None:
        return []
    from aeb_hil.hil_runner.trace import read_trace

    codec = Codec()
    bench_ids = {codec.frame_id(name) for name, _ in plant_schedule(codec)}
    for msg in read_trace(path):
        if msg.arbitration_id in bench_ids and not msg.is_extended_id:
            codec.decode(msg)
    gaps = codec.rx_counter_gaps + codec.rx_rejected["wrong-sequence"]
    if gaps:
        return [f"the trace lost frames: {gaps} gaps in the alive counters of the bench's frames"]
    return []
