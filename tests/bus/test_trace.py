"""Traces on python-can's virtual bus: nothing lost in any format, decoding, statistics."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from aeb_hil.dbc.codec import VEHICLE_DBC, Codec
from aeb_hil.hil_runner.busload import frame_bits_worst_case
from aeb_hil.hil_runner.cli import main
from aeb_hil.hil_runner.trace import (
    TRACE_SUFFIXES,
    TraceRecorder,
    read_trace,
    stats_codec,
    trace_stats,
)

REPO = Path(__file__).resolve().parents[2]
T0_S = 1_700_000_000.0


@pytest.fixture
def timed_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """A sender that keeps the timestamps it is given, and a receiver, on a channel of their own."""
    channel = f"trace-{uuid.uuid4().hex}"
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


def _speed(codec: Codec, t_s: float, speed_mps: float = 13.89) -> can.Message:
    signals = {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": speed_mps}
    return codec.encode("ESC_VehicleSpeed", signals, timestamp=t_s)


def _brake(codec: Codec, t_s: float) -> can.Message:
    signals = {
        "BrakeRequestActive": 1,
        "ThrottleCut": 1,
        "WarningRequest": 1,
        "DecelRequest": 6.5,
        "BrakePedalCmd": 0.4,
        "AebState": "Braking",
        "AebStage": "LevelC",
        "ActiveSystem": "TypeA",
        "ActuationMode": "Pedal",
    }
    return codec.encode("AEB_BrakeRequest", signals, timestamp=t_s)


def _mixed(codec: Codec, n: int) -> list[can.Message]:
    """n frames: speed every 10 ms, a brake request every 5th, the first 10 ms apart."""
    return [
        _brake(codec, T0_S + i * 0.01) if i % 5 == 4 else _speed(codec, T0_S + i * 0.01)
        for i in range(n)
    ]


def _key(msg: can.Message) -> tuple[int, bytes]:
    return msg.arbitration_id, bytes(msg.data)


@pytest.mark.parametrize("suffix", TRACE_SUFFIXES)
@pytest.mark.parametrize("threaded", [False, True])
def test_every_frame_sent_is_in_the_file(
    timed_pair: tuple[can.BusABC, can.BusABC],
    codec: Codec,
    tmp_path: Path,
    suffix: str,
    threaded: bool,
) -> None:
    tx, rx = timed_pair
    sent = _mixed(codec, 500)
    path = tmp_path / f"trace{suffix}"
    with TraceRecorder(rx, path, threaded=threaded) as recorder:
        for msg in sent:
            tx.send(msg)
        recorder.drain()
    assert recorder.count == len(sent)
    frames = list(read_trace(path))
    assert [_key(m) for m in frames] == [_key(m) for m in sent]
    assert frames[-1].timestamp - frames[0].timestamp == pytest.approx(
        sent[-1].timestamp - sent[0].timestamp, abs=1e-5
    )


def test_recorder_as_listener_of_a_notifier(
    timed_pair: tuple[can.BusABC, can.BusABC], codec: Codec, tmp_path: Path
) -> None:
    tx, rx = timed_pair
    path = tmp_path / "listener.log"
    recorder = TraceRecorder(None, path)
    notifier = can.Notifier(rx, [recorder], timeout=0.05)
    try:
        sent = _mixed(codec, 50)
        for msg in sent:
            tx.send(msg)
    finally:
        notifier.stop()  # stops the thread after what it has read, and stops the listener
    assert notifier.exception is None
    assert recorder.count == len(list(read_trace(path))) <= len(sent)


def _record(codec: Codec, tx: can.BusABC, rx: can.BusABC, path: Path, msgs: list[can.Message]):
    with TraceRecorder(rx, path) as recorder:
        for msg in msgs:
            tx.send(msg)
    assert recorder.count == len(msgs)


def test_log_decodes_with_cantools(
    timed_pair: tuple[can.BusABC, can.BusABC], codec: Codec, tmp_path: Path
) -> None:
    tx, rx = timed_pair
    path = tmp_path / "trace.log"
    sent = _mixed(codec, 40)
    _record(codec, tx, rx, path, sent)
    with path.open() as stdin:
        result = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(VEHICLE_DBC)],
            stdin=stdin,
            capture_output=True,
            text=True,
            timeout=60,
            cwd=REPO,
        )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == len(sent)
    assert sum("ESC_VehicleSpeed(" in line for line in lines) == 32
    assert sum("AEB_BrakeRequest(" in line for line in lines) == 8
    assert "VehicleSpeed: 13.89 m/s" in lines[0]
    assert "AebState: Braking" in lines[4]


def test_hil_trace_decode_shows_names_labels_and_e2e_marks(
    timed_pair: tuple[can.BusABC, can.BusABC],
    codec: Codec,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    tx, rx = timed_pair
    first = _speed(codec, T0_S)
    repeated = can.Message(
        arbitration_id=first.arbitration_id,
        is_extended_id=False,
        data=first.data,
        timestamp=T0_S + 0.01,
    )
    corrupted = _speed(codec, T0_S + 0.02)
    corrupted.data[0] ^= 0x01  # the checksum byte
    _speed(codec, T0_S + 0.03)  # encoded, never sent: one frame lost
    after_gap = _speed(codec, T0_S + 0.04)
    unknown_id = max(m.frame_id for m in codec.messages) + 1  # in no DBC
    unknown = can.Message(
        arbitration_id=unknown_id, is_extended_id=False, data=[1, 2, 3], timestamp=T0_S + 0.05
    )
    msgs = [first, repeated, corrupted, after_gap, _brake(codec, T0_S + 0.06), unknown]
    path = tmp_path / "marks.log"
    _record(codec, tx, rx, path, [*msgs])
    assert main(["trace", "decode", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(msgs)
    assert lines[0].split()[:2] == ["0.000000", "ESC_VehicleSpeed"]
    assert "VehicleSpeed=13.89" in lines[0] and "[" not in lines[0]
    assert lines[1].endswith("[repeated]")
    assert lines[2].endswith("[bad-crc]")
    # the receiver's view (as the ECU's codec sees it): the corrupted and the unsent frame
    assert lines[3].endswith("[ok-some-lost: 2 lost]")
    assert "AebState=Braking" in lines[4] and "ActiveSystem=TypeA" in lines[4]
    unknown_hex = f"{unknown_id:03X}"
    assert lines[5].split()[1:] == [unknown_hex, "[3]", "01", "02", "03", "(unknown", "id)"]


def test_stats_counts_gaps_and_checksum_errors(
    timed_pair: tuple[can.BusABC, can.BusABC],
    codec: Codec,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    tx, rx = timed_pair
    msgs = []
    lost = {7, 8, 30, 31, 32, 33, 34}  # dropped by the "bus": counter gaps of 2 and 5
    bad_crc = {12, 50}
    for i in range(100):
        msg = _speed(codec, T0_S + i * 0.01)
        if i in lost:
            continue
        if i in bad_crc:
            msg.data[0] ^= 0x80
        msgs.append(msg)
    brakes = [_brake(codec, T0_S + 0.005 + i * 0.01) for i in range(20)]
    path = tmp_path / "stats.blf"
    _record(codec, tx, rx, path, sorted(msgs + brakes, key=lambda m: m.timestamp))
    out = tmp_path / "stats.json"
    assert main(["trace", "stats", str(path), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "ESC_VehicleSpeed" in table and "bus load" in table
    rows = {row["name"]: row for row in json.loads(out.read_text())["messages"]}
    speed = rows["ESC_VehicleSpeed"]
    assert speed["count"] == 100 - len(lost)
    assert speed["checksum_errors"] == len(bad_crc)
    assert speed["counter_gaps"] == len(lost)
    assert rows["AEB_BrakeRequest"]["count"] == 20
    assert rows["AEB_BrakeRequest"]["counter_gaps"] == 0


def test_stats_period_jitter_and_bus_load_by_hand(codec: Codec) -> None:
    intervals_s = [0.010, 0.012, 0.010, 0.008, 0.010]
    times = [100.0]  # small: float64 resolves 1e-9 s here, not at 1.7e9 s
    for dt in intervals_s:
        times.append(times[-1] + dt)
    msgs = [_speed(codec, t) for t in times]
    stats = trace_stats(msgs, stats_codec([VEHICLE_DBC]))
    (speed,) = stats.messages
    assert speed.count == len(times)
    assert speed.cycle_time_s == pytest.approx(0.010)
    assert speed.mean_period_s == pytest.approx(sum(intervals_s) / len(intervals_s))
    # |interval - 10 ms| = 0, 2, 0, 2, 0 ms: median 0, p99 by linear interpolation 2 ms
    assert speed.jitter_p50_s == pytest.approx(0.0, abs=1e-9)
    assert speed.jitter_p99_s == pytest.approx(0.002, abs=1e-7)
    duration_s = sum(intervals_s)
    assert stats.duration_s == pytest.approx(duration_s)
    assert stats.bits == len(times) * frame_bits_worst_case(8)
    assert stats.bus_load == pytest.approx(len(times) * 135 / duration_s / 500_000)


def test_stats_of_an_empty_trace(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "empty.log"
    path.write_text("")
    assert main(["trace", "stats", str(path)]) == 0
    assert "total: 0 frames" in capsys.readouterr().out
