"""One realtime run as separate processes on a broker, recorded, optionally under background load.

    python benchmarks/realtime.py [--system radar] [--field open] [--load 0.8] [--trace rt.log]

``aeb-ecu --mode realtime`` and ``aeb-plant --mode realtime`` (as
``python -m aeb_hil.ecu_emulator.cli`` and ``python -m aeb_hil.plant.cli``, the console scripts'
modules) are started on a python-can-remote
broker of this project (``aeb_hil.bus.broker``, 127.0.0.1); this process records every frame
(``TraceRecorder``, threaded) from before the first node starts until after the last one ended,
and, with ``--load``, runs ``benchmarks/loadgen.py`` as a third process for the whole run. The
plant's own step-period figures are read from the line it prints at the end of a realtime run.

Trace timestamps are the broker's ``time.time()`` when it fanned the frame out (see
``aeb_hil.bus.broker``): a period measured on them includes the sender's scheduling and the
sender-to-broker hop, not the receiver's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import can  # noqa: E402

from aeb_hil.bus.broker import BrokerProcess  # noqa: E402
from aeb_hil.bus.config import open_bus  # noqa: E402
from aeb_hil.hil_runner.scenario import Scenario  # noqa: E402
from aeb_hil.hil_runner.trace import (  # noqa: E402
    TraceRecorder,
    TraceStats,
    read_trace,
    stats_codec,
    trace_stats,
)

LOADGEN = Path(__file__).resolve().parent / "loadgen.py"
PLANT_STATS = re.compile(
    r"step period ms: p50 (?P<p50>[\d.]+) p99 (?P<p99>[\d.]+) max (?P<max>[\d.]+), "
    r"(?P<misses>\d+) deadline misses"
)
PLANT_END = re.compile(r"plant: (?P<reason>\S+) after (?P<sim>[\d.]+) s simulated")
ECU_SEND = re.compile(
    r"tick deadline -> AEB_BrakeRequest sent ms: p50 (?P<p50>[\d.]+) p99 (?P<p99>[\d.]+) "
    r"max (?P<max>[\d.]+), (?P<ticks>\d+) ticks"
    r"(?: \(of it the wake-up: p50 (?P<wake50>[\d.]+) p99 (?P<wake99>[\d.]+)\))?"
)
NODE_STOP_TIMEOUT_S = 5.0
RUN_TIMEOUT_S = 180.0


@dataclass
class RealtimeRun:
    """What one realtime run showed: the plant's own figures and the recorded trace."""

    scenario: dict[str, Any]
    wall_s: float
    plant_output: str
    plant_period_p50_ms: float | None
    plant_period_p99_ms: float | None
    plant_period_max_ms: float | None
    plant_misses_over_2ms: int | None
    ecu_send_p50_ms: float | None  # the ECU's own: tick deadline -> AEB_BrakeRequest sent
    ecu_send_p99_ms: float | None
    ecu_send_max_ms: float | None
    ecu_wake_p50_ms: float | None  # the wake-up's share of it (the ECU's pacer lateness)
    ecu_wake_p99_ms: float | None
    end_reason: str | None
    simulated_s: float | None
    recorded: int
    trace_path: Path
    stats: TraceStats = field(repr=False)
    loadgen: dict[str, Any] | None = None
    background_recorded: int | None = None
    background_digest: str | None = None
    errors: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-able figures of this run."""
        ecu = self.stats.ecu
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "wall_s": self.wall_s,
            "end_reason": self.end_reason,
            "simulated_s": self.simulated_s,
            "plant_period_p50_ms": self.plant_period_p50_ms,
            "plant_period_p99_ms": self.plant_period_p99_ms,
            "plant_period_max_ms": self.plant_period_max_ms,
            "plant_misses_over_2ms": self.plant_misses_over_2ms,
            "ecu_send_p50_ms": self.ecu_send_p50_ms,
            "ecu_send_p99_ms": self.ecu_send_p99_ms,
            "ecu_send_max_ms": self.ecu_send_max_ms,
            "ecu_wake_p50_ms": self.ecu_wake_p50_ms,
            "ecu_wake_p99_ms": self.ecu_wake_p99_ms,
            "recorded": self.recorded,
            "ecu_period_p99_ms": _ms(ecu.period_p99_s) if ecu else None,
            "ecu_on_time": ecu.within_tolerance if ecu else None,
            "reaction_latencies_ms": [
                _ms(r.latency_s) for r in (ecu.reactions if ecu else ()) if r.latency_s is not None
            ],
            "counter_gaps": sum(m.counter_gaps for m in self.stats.messages),
            "errors": self.errors,
        }
        if self.loadgen is not None:
            out["loadgen"] = self.loadgen
            out["background_recorded"] = self.background_recorded
            out["background_identical"] = self.background_digest == self.loadgen.get("digest")
        return out


def _ms(value: float | None) -> float | None:
    return None if value is None else value * 1000.0


def node_env(workdir: Path | None = None) -> dict[str, str]:
    """The environment of the node processes: ours, plus a random V2X key for this run in a
    0600 file of ``workdir`` (the runner provisions a per-run key the same way)."""
    env = dict(os.environ)
    if workdir is not None:
        from aeb_hil.dbc.secoc import KEY_FILE_ENV, STORE_ENV, write_key_file

        env[KEY_FILE_ENV] = str(write_key_file(secrets.token_bytes(16), workdir))
        env[STORE_ENV] = str(workdir / "secoc")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def _module(name: str) -> list[str]:
    return [sys.executable, "-m", name]


def _start(argv: list[str], log: Any, env: dict[str, str], **kw: Any) -> subprocess.Popen[Any]:
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, **kw)


def _stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(NODE_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _stop_generator(gen: subprocess.Popen[str]) -> dict[str, Any] | None:
    """Close the generator's stdin (its signal to stop); its JSON line, None if it gave none."""
    assert gen.stdin is not None and gen.stdout is not None
    gen.stdin.close()
    try:
        out = gen.stdout.read()
        gen.wait(NODE_STOP_TIMEOUT_S)
    finally:
        _stop(gen)
    lines = out.strip().splitlines()
    return json.loads(lines[-1]) if lines else None


def realtime_run(
    url: str,
    scenario: dict[str, Any],
    trace_path: Path,
    *,
    load: float | None = None,
    load_seed: int = 1,
    start_timeout_s: float = 30.0,
) -> RealtimeRun:
    """Run ``scenario`` (a ``hil_runner.scenario.Scenario`` dict) in realtime on the broker at
    ``url``; record the bus to ``trace_path``; with ``load``, background traffic meanwhile."""
    bus_args = ["-i", "remote", "-c", url]
    system = str(scenario.get("system", "radar"))
    plant_scenario = {**scenario, "mode": "realtime"}
    errors: list[str] = []
    gen_result: dict[str, Any] | None = None
    with tempfile.TemporaryDirectory(prefix="aeb-bench-rt-") as tmp:
        env = node_env(Path(tmp))
        ecu_log = Path(tmp) / "ecu.log"
        plant_log = Path(tmp) / "plant.log"
        with open_bus({"interface": "remote", "channel": url}) as rec_bus:
            recorder = TraceRecorder(rec_bus, trace_path, threaded=True)
            gen = None
            try:
                if load is not None:
                    gen = subprocess.Popen(
                        [
                            sys.executable,
                            str(LOADGEN),
                            *bus_args,
                            "--load",
                            str(load),
                            "--seed",
                            str(load_seed),
                        ],
                        stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE,
                        text=True,
                        env=env,
                    )
                    assert gen.stdout is not None
                    if gen.stdout.readline().strip() != "READY":
                        raise RuntimeError("the load generator did not start")
                started = time.perf_counter()
                with ecu_log.open("wb") as elog, plant_log.open("wb") as plog:
                    ecu = _start(
                        [
                            *_module("aeb_hil.ecu_emulator.cli"),
                            "--system",
                            system,
                            "--mode",
                            "realtime",
                            *bus_args,
                        ],
                        elog,
                        env,
                    )
                    plant = _start(
                        [
                            *_module("aeb_hil.plant.cli"),
                            "--mode",
                            "realtime",
                            "--config",
                            json.dumps(Scenario(**plant_scenario).plant_config().to_dict()),
                            "--start-timeout",
                            str(start_timeout_s),
                            *bus_args,
                        ],
                        plog,
                        env,
                    )
                    try:
                        plant.wait(RUN_TIMEOUT_S)
                    except subprocess.TimeoutExpired:
                        errors.append("plant did not finish")
                    finally:
                        wall_s = time.perf_counter() - started
                        _stop(plant)
                        if ecu.poll() is not None:
                            errors.append(f"ECU exited early with status {ecu.returncode}")
                        _stop(ecu)
                if plant.returncode:
                    errors.append(f"plant exited with status {plant.returncode}")
            finally:
                try:
                    if gen is not None:
                        gen_result = _stop_generator(gen)
                finally:
                    recorder.close()
            recorded = recorder.count
        plant_out = plant_log.read_text(errors="replace")
        ecu_out = ecu_log.read_text(errors="replace") if ecu_log.exists() else ""
        if errors:
            errors.append("ECU log: " + " | ".join(ecu_out.splitlines()[-5:]))
            errors.append("plant log: " + " | ".join(plant_out.splitlines()[-5:]))
    stats = trace_stats(read_trace(trace_path), stats_codec(_dbcs()))
    m = PLANT_STATS.search(plant_out)
    end = PLANT_END.search(plant_out)
    sent = ECU_SEND.search(ecu_out)
    run = RealtimeRun(
        scenario=plant_scenario,
        wall_s=wall_s,
        plant_output=plant_out,
        plant_period_p50_ms=float(m["p50"]) if m else None,
        plant_period_p99_ms=float(m["p99"]) if m else None,
        plant_period_max_ms=float(m["max"]) if m else None,
        plant_misses_over_2ms=int(m["misses"]) if m else None,
        ecu_send_p50_ms=float(sent["p50"]) if sent else None,
        ecu_send_p99_ms=float(sent["p99"]) if sent else None,
        ecu_send_max_ms=float(sent["max"]) if sent else None,
        ecu_wake_p50_ms=float(sent["wake50"]) if sent and sent["wake50"] else None,
        ecu_wake_p99_ms=float(sent["wake99"]) if sent and sent["wake99"] else None,
        end_reason=end["reason"] if end else None,
        simulated_s=float(end["sim"]) if end else None,
        recorded=recorded,
        trace_path=trace_path,
        stats=stats,
        loadgen=gen_result,
        errors=errors,
    )
    if gen_result is not None:
        _background(run)
    return run


def _dbcs() -> tuple[Path, ...]:
    from aeb_hil.dbc.codec import DEFAULT_DBCS

    return tuple(DEFAULT_DBCS)


def _background(run: RealtimeRun) -> None:
    """Count and digest the recorded frames of IDs no DBC uses (the generator's)."""
    sys.path.insert(0, str(LOADGEN.parent))
    from loadgen import frames_digest, free_ids

    free = set(int(i) for i in free_ids(_dbcs()))
    frames = [m for m in read_trace(run.trace_path) if _is_background(m, free)]
    run.background_recorded = len(frames)
    run.background_digest = frames_digest(frames)


def _is_background(msg: can.Message, free: set[int]) -> bool:
    return not msg.is_extended_id and not msg.is_error_frame and msg.arbitration_id in free


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="radar")
    parser.add_argument("--field", default="open")
    parser.add_argument("--ego-kph", type=float, default=60.0)
    parser.add_argument("--target-kph", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--load", type=float, default=None, help="background bus load (0.8)")
    parser.add_argument("--trace", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    can.set_logging_level("error")
    scenario = {
        "system": args.system,
        "field": args.field,
        "ego_kph": args.ego_kph,
        "target_kph": args.target_kph,
        "seed": args.seed,
    }
    with tempfile.TemporaryDirectory() as tmp, BrokerProcess.start(0) as broker:
        trace = args.trace or Path(tmp) / "rt.log"
        run = realtime_run(broker.url, scenario, trace, load=args.load)
    summary = run.summary()
    for key, value in summary.items():
        print(f"{key:<24} {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=1))
    return 1 if run.errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
