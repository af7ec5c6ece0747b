"""Nothing lost at 80 % bus load: a realtime run on the default multi-process transport (the
broker) with ``cangen``-like background traffic; the trace recorder keeps every frame and the ECU
keeps sending its brake request.

Background: ``benchmarks/loadgen.py`` at 80 % of 500 kbit/s with worst-case stuffed frame lengths
(random 11-bit IDs that no DBC uses, random DLC 0..8 and payload: about 4,200 frames/s; 2,963/s
if every frame had 8 bytes). It reports how many frames it sent and a SHA-256 over them in send
order; the recorder's file must hold exactly those frames, in that order. The run's own frames
carry alive counters: no protected message may show a counter gap.

ECU period tolerance: the p99 of the recorded AEB_BrakeRequest intervals must stay below the
plant's brake-command timeout (``PlantConfig.command_timeout_cycles`` x the DBC cycle time =
30 ms): past it the plant drops the command and the brake falls back to the driver, so that is
where a late request starts to change the run. 10 ms +- 5 % is the target on an idle machine
(``benchmarks/run.py`` reports it); this machine has 2 cores shared by the broker, the plant (which
spins for its 1 ms steps), the ECU, the generator and this recorder, and the OS may hold a
runnable process back for a scheduler slice of several milliseconds, so the test asserts the
functional bound rather than the timing target.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from aeb_hil.bus.broker import BrokerProcess
from aeb_hil.bus.config import BusConfig, open_bus
from aeb_hil.dbc.codec import Codec
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.trace import TraceRecorder, read_trace, stats_codec, trace_stats
from aeb_hil.plant.config import PlantConfig

REPO = Path(__file__).resolve().parents[2]
LOADGEN = REPO / "benchmarks" / "loadgen.py"
LOAD = 0.8
SEED = 7

pytestmark = pytest.mark.slow

sys.path.insert(0, str(LOADGEN.parent))
from loadgen import frames_digest, free_ids  # noqa: E402


@pytest.fixture
def broker() -> Iterator[BrokerProcess]:
    with BrokerProcess.start(0) as handle:
        yield handle


def _start_generator(url: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            str(LOADGEN),
            "-i",
            "remote",
            "-c",
            url,
            "--load",
            f"{LOAD}",
            "--seed",
            f"{SEED}",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    if line != "READY":
        proc.kill()
        proc.wait()
        pytest.fail(f"load generator did not start: {line!r}")
    return proc


def _stop_generator(proc: subprocess.Popen[str]) -> dict[str, object]:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.close()
    out = proc.stdout.read()
    proc.wait(timeout=30)
    proc.stdout.close()
    return dict(json.loads(out.strip().splitlines()[-1]))


ATTEMPTS = 3  # runs at most, until the generator reaches the load (see the test)


def test_recorder_keeps_every_frame_at_80_percent_load(
    broker: BrokerProcess, tmp_path: Path
) -> None:
    """Every attempt is checked in full (nothing lost, in order, no counter gap, the ECU keeps
    its period). Reaching 80 % is the precondition, a property of the machine at that moment,
    not of the code: a CPU-starved 2-core machine gave 67-72 % in two CI runs (the generator
    competes with the broker, the spinning plant, the ECU and the recorder), so the run is
    repeated, up to ATTEMPTS times, until the load was really there; if it never was, the test
    is skipped with the loads it reached (every attempt's checks still had to pass)."""
    achieved: list[str] = []
    for attempt in range(ATTEMPTS):
        load, late = _attempt(broker, tmp_path / f"attempt{attempt}")
        achieved.append(f"{load:.1%}" + (f" ({late})" if late else ""))
        if LOAD - 0.05 <= load <= LOAD + 0.01 and not late:
            return
    # Nothing was lost in any attempt (checked above), but the machine never made 80 % while
    # keeping real time: the test cannot certify it and says so in the skip reason (`pytest
    # -ra` prints it) rather than pass. Seen in .ci/run on the 2-core development machine
    # (67-72 %; once the plant itself fell behind real time and the ECU's requests with it)
    # while the test alone reaches it; open under issue 14 (performance).
    pytest.skip(
        f"background load {', '.join(achieved)} in {ATTEMPTS} attempts, never 80 % (75-81 %) "
        "with the bench in real time"
    )


def _attempt(broker: BrokerProcess, tmp_path: Path) -> tuple[float, str]:
    """One realtime run under the background load, fully checked; the load achieved, and why
    the bench could not keep real time ("" when it could: then the ECU's period is checked)."""
    from aeb_hil.hil_runner.sim import run

    tmp_path.mkdir()
    trace = tmp_path / "load.log"
    config = BusConfig({"interface": "remote", "channel": broker.url}, origin="arguments")
    with open_bus(config) as bus:
        recorder = TraceRecorder(bus, trace, threaded=True)
        try:
            gen = _start_generator(broker.url)
            try:
                result = run(
                    Scenario(system="radar", field="open", mode="realtime"), bus_config=config
                )
            finally:
                sent = _stop_generator(gen)
        finally:
            recorder.close()
    assert result.record.get("end_reason"), result.record

    frames = list(read_trace(trace))
    assert len(frames) == recorder.count
    free = {int(i) for i in free_ids()}
    background = [m for m in frames if not m.is_extended_id and m.arbitration_id in free]
    # the generator's frames: all of them, the same frames, in send order
    assert len(background) == sent["sent"]
    assert frames_digest(background) == sent["digest"]

    # the run's own frames: no alive-counter gap in any protected message
    stats = trace_stats(iter(frames), stats_codec(Codec().paths))
    gaps = {m.name: m.counter_gaps for m in stats.messages if m.counter_gaps}
    assert gaps == {}
    assert stats.ecu is not None and stats.ecu.requests > 100
    load = float(sent["load"])  # type: ignore[arg-type]
    # The plant measures its own lateness: a run it judged INVALID for not keeping real time had
    # the whole machine stalled (the ECU with it), so its request period says nothing about the
    # ECU; the attempt then does not count (as a missed load does not).
    late = [r for r in result.record["invalid_reasons"] if "real time" in r or "overrun" in r]
    if late:
        return load, late[0].split(":")[0]
    cycle_s = Codec().cycle_time_s("AEB_BrakeRequest")
    assert cycle_s is not None
    timeout_s = PlantConfig().command_timeout_cycles * cycle_s
    assert stats.ecu.period_p99_s is not None
    assert stats.ecu.period_p99_s < timeout_s, (
        f"AEB_BrakeRequest period p99 {stats.ecu.period_p99_s * 1000:.1f} ms >= the plant's "
        f"command timeout {timeout_s * 1000:.0f} ms"
    )
    return load, ""
