"""Issue 15: python-can's own tools on the bench's default bus (the loopback broker, whose URL
carries the bus token): ``python -m can.logger`` records it, ``python -m can.viewer`` shows it."""

from __future__ import annotations

import os
import pty
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from aeb_hil.bus.broker import BrokerProcess, ensure_broker
from aeb_hil.hil_runner.trace import read_trace

FRAMES = 50
ID = 0x123
pytestmark = pytest.mark.slow  # python-can's start-up in three processes: ~10 s


@pytest.fixture
def broker() -> Iterator[BrokerProcess]:
    _url, handle = ensure_broker(0)  # a private broker, as `hil bus` runs the shared one
    yield handle
    handle.stop()


# can.logger as a terminal starts it: SIGINT is Ctrl-C (KeyboardInterrupt) even when this test
# runs under a parent that ignores SIGINT (a background job of a shell: Python then leaves it
# ignored and the logger would never stop); faulthandler on SIGUSR1 shows where a hung one is
LOGGER = (
    "import faulthandler, runpy, signal, sys; "
    "signal.signal(signal.SIGINT, signal.default_int_handler); "
    "faulthandler.register(signal.SIGUSR1); "
    "sys.argv[0] = 'can.logger'; runpy.run_module('can.logger', run_name='__main__')"
)


def test_can_logger_records_the_default_bus(broker: BrokerProcess, tmp_path: Path) -> None:
    out = tmp_path / "logged.log"
    proc = subprocess.Popen(
        [sys.executable, "-c", LOGGER, "-i", "remote", "-c", broker.url, "-f", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sent = 0
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # "Connected to RemoteBus: ..." once it is on the bus
        assert "Connected" in line, line + (proc.stderr.read() if proc.stderr else "")
        # frames until the logger's file buffer has reached the disk: it is in its receive loop
        # (a SIGINT before that loop is not the Ctrl-C this test is about)
        deadline = time.monotonic() + 20
        with can.Bus(interface="remote", channel=broker.url) as bus:
            while time.monotonic() < deadline and not (out.exists() and out.stat().st_size):
                for _ in range(FRAMES):
                    data = sent.to_bytes(2, "big") + b"\xa5"
                    bus.send(can.Message(arbitration_id=ID, data=data, is_extended_id=False))
                    sent += 1
                time.sleep(0.05)
        assert out.exists() and out.stat().st_size, f"can.logger wrote nothing of {sent} frames"
        time.sleep(0.5)  # the rest of the frames over loopback TCP
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)  # faulthandler: the logger's stacks on stderr
            time.sleep(1.0)
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"can.logger did not stop within 20 s of SIGINT; its stacks: {err}")
    frames = [m for m in read_trace(out) if m.arbitration_id == ID]
    assert [int.from_bytes(m.data[:2], "big") for m in frames] == list(range(sent))


def test_can_viewer_shows_the_default_bus(broker: BrokerProcess) -> None:
    pid, fd = pty.fork()  # can.viewer is a curses program: it needs a terminal
    if pid == 0:  # pragma: no cover - the child
        os.execv(
            sys.executable, [sys.executable, "-m", "can.viewer", "-i", "remote", "-c", broker.url]
        )
    screen = b""

    def shown() -> bool:  # curses writes the row in pieces: the ID can come a read before the data
        return b"0x123" in screen and b"01 02" in screen

    try:
        with can.Bus(interface="remote", channel=broker.url) as bus:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not shown():
                bus.send(can.Message(arbitration_id=ID, data=b"\x01\x02", is_extended_id=False))
                ready, _, _ = select.select([fd], [], [], 0.2)
                if ready:
                    try:
                        screen += os.read(fd, 65536)
                    except OSError:
                        break
        assert shown(), screen[-400:]
    finally:
        os.write(fd, b"q")
        _, status = os.waitpid(pid, 0)
        os.close(fd)
    assert os.waitstatus_to_exitcode(status) == 0
