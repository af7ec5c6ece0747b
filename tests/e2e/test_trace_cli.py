"""``hil trace`` from the command line: the fixture trace, bad input, recording as a process."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from aeb_hil.bus.broker import BrokerProcess, ensure_broker
from aeb_hil.bus.config import open_bus
from aeb_hil.dbc.codec import Codec
from aeb_hil.hil_runner.cli import main
from aeb_hil.hil_runner.trace import TraceRecorder, read_trace

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "tests" / "fixtures" / "sample.log"


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: "), err
    assert err.count("\n") == 1, err
    return err


# --- decoding the committed fixture ------------------------------------------------------------
def test_decode_of_the_fixture(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "decode", str(SAMPLE)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(SAMPLE.read_text().splitlines()) == 8
    names = [line.split()[1] for line in lines]
    assert names[:6] == ["ESC_VehicleSpeed"] * 3 + ["AEB_BrakeRequest", "ESC_VehicleSpeed"] + [
        "HIL_Tick"
    ]
    assert "VehicleSpeed=16.67" in lines[0]
    assert lines[2].endswith("[bad-crc]")
    assert "AebState=Braking" in lines[3] and "AebStage=LevelC" in lines[3]
    assert lines[4].endswith("[ok-some-lost: 1 lost]")
    assert "Step=30 RunId=7" in lines[5]
    assert lines[6].endswith("[bad-length]")
    assert lines[7].endswith("(unknown id)")


def test_stats_of_the_fixture(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "stats", str(SAMPLE)]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()}
    speed = rows["ESC_VehicleSpeed"]
    assert speed[1] == "4"  # count
    assert speed[-3:] == ["0", "1", "0"]  # no gap (the corrupted frame was there), 1 crc error
    assert rows["HIL_Tick"][-1] == "1"  # the short frame


# --- bad input -----------------------------------------------------------------------------
def _truncate(path: Path, keep: float = 0.6) -> Path:
    """Cut the file short, inside a line/object (a cut after a newline is just a shorter trace)."""
    data = path.read_bytes()
    cut = int(len(data) * keep)
    if data[cut - 1 : cut] == b"\n":
        cut -= 1
    path.write_bytes(data[:cut])
    return path


@pytest.fixture
def small_traces(tmp_path: Path, codec: Codec) -> dict[str, Path]:
    """A complete 30-frame trace in each format."""
    channel = f"cli-{uuid.uuid4().hex}"
    paths = {}
    with (
        can.Bus(interface="virtual", channel=channel) as tx,
        can.Bus(interface="virtual", channel=channel) as rx,
    ):
        for suffix in (".log", ".asc", ".blf"):
            path = tmp_path / f"small{suffix}"
            with TraceRecorder(rx, path):
                for step in range(30):
                    tx.send(codec.encode("HIL_Tick", {"Step": step, "RunId": 1}))
            paths[suffix] = path
    return paths


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
@pytest.mark.parametrize("action", ["decode", "stats"])
def test_truncated_trace_is_a_one_line_error(
    small_traces: dict[str, Path], suffix: str, action: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = small_traces[suffix]
    assert len(list(read_trace(path))) == 30  # complete before
    _truncate(path)
    assert main(["trace", action, str(path)]) == 1
    err = _one_line_error(capsys)
    assert str(path) in err and "truncated" in err


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("garbage.log", b"this is not a candump line\n", "cannot read frame 1"),
        ("garbage.blf", bytes(range(256)) * 4, "not a BLF file"),
        ("trace.csv", b"timestamp,id\n", "unknown trace format '.csv'"),
        ("noext", b"", "unknown trace format no suffix"),
    ],
)
def test_corrupt_or_unknown_trace_is_a_one_line_error(
    tmp_path: Path, name: str, content: bytes, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    assert main(["trace", "decode", str(path)]) == 1
    assert expected in _one_line_error(capsys)


def test_missing_trace_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["trace", "stats", str(tmp_path / "missing.blf")]) == 1
    assert "no such trace file" in _one_line_error(capsys)


def test_record_unknown_suffix_fails_before_opening_the_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "out.mf5"
    # the interface does not exist either: the suffix is checked first
    assert main(["trace", "record", str(path), "-i", "socketcan", "-c", "nonexistent9"]) == 1
    assert "unknown trace format '.mf5'" in _one_line_error(capsys)
    assert not path.exists()


def test_record_on_a_bus_that_cannot_be_opened(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["trace", "record", str(tmp_path / "x.log"), "-i", "socketcan", "-c", "vcan9"]) == 1
    err = _one_line_error(capsys)
    assert "cannot open bus socketcan channel vcan9" in err


def test_bad_input_from_a_real_process(tmp_path: Path) -> None:
    truncated = tmp_path / "cut.log"
    shutil.copy(SAMPLE, truncated)
    _truncate(truncated, keep=0.5)
    result = subprocess.run(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "trace", "decode", str(truncated)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert result.returncode == 1
    assert result.stderr.startswith(f"error: {truncated}: truncated")
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


# --- recording as a process on the default transport -----------------------------------------
@pytest.fixture
def broker() -> Iterator[BrokerProcess]:
    _, handle = ensure_broker(0)
    yield handle
    handle.stop()


def _start_recorder(path: Path, url: str, *extra: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "aeb_hil.hil_runner.cli", "trace", "record", str(path)]
    proc = subprocess.Popen(
        [*argv, "-i", "remote", "-c", url, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={k: v for k, v in os.environ.items() if not k.startswith("CAN_")},
    )
    assert proc.stderr is not None
    line = proc.stderr.readline()  # printed once the recorder is on the bus
    assert line.startswith(f"recording {path}"), line + proc.stderr.read()
    return proc


def _send(url: str, codec: Codec, n: int) -> list[tuple[int, bytes]]:
    sent = []
    with open_bus({"interface": "remote", "channel": url}) as bus:
        for step in range(n):
            msg = codec.encode("HIL_TickDone", {"Step": step, "NodeId": 2, "RunId": 3})
            bus.send(msg)
            sent.append((msg.arbitration_id, bytes(msg.data)))
    return sent


def test_record_process_stops_after_count_with_every_frame(
    broker: BrokerProcess, tmp_path: Path, codec: Codec
) -> None:
    path = tmp_path / "count.blf"
    proc = _start_recorder(path, broker.url, "--count", "300")
    try:
        sent = _send(broker.url, codec, 350)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "recorded 300 frames" in err
    frames = [(m.arbitration_id, bytes(m.data)) for m in read_trace(path)]
    assert frames == sent[:300]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_record_process_closes_the_file_on_a_signal(
    broker: BrokerProcess, tmp_path: Path, codec: Codec, sig: signal.Signals
) -> None:
    path = tmp_path / "signal.blf"  # BLF is only valid once its writer has closed it
    proc = _start_recorder(path, broker.url)
    try:
        sent = _send(broker.url, codec, 200)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    frames = [(m.arbitration_id, bytes(m.data)) for m in read_trace(path)]
    assert frames == sent[: len(frames)]  # a prefix, in order, nothing duplicated
    assert f"recorded {len(frames)} frames" in err
