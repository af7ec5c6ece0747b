"""Two real OS processes on the default transport: every frame to the other, none echoed, in order.

Each peer opens its bus from python-can's environment variables (``CAN_INTERFACE``/``CAN_CHANNEL``,
as a runner passes them to its children), waits for GO, then sends FRAMES frames of its own message
(``HIL_Tick`` or ``HIL_TickDone``, ``Step`` = sequence number) while a Notifier receives, then an
END frame. When it has the other's END it sends FIN and stops at the other's FIN. With the broker's
single total order, a peer that has seen the other's FIN has also seen any echo of its own frames,
so "no echo" is checked exactly, not by waiting.
"""

from __future__ import annotations

import http.client
import json
import os
import socket
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from aeb_hil.bus.broker import BrokerProcess, ensure_broker, session_env
from aeb_hil.bus.config import broker_answers, open_bus
from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.cli import main

FRAMES = 1000
REPO = Path(__file__).resolve().parents[2]

PEER = textwrap.dedent(
    """
    import json, queue, sys, time
    import can
    from aeb_hil.dbc.codec import Codec
    from aeb_hil.bus.config import bus_config_from_args, open_bus

    own, other, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])
    DATA, END, FIN = 0, 1, 2  # RunId of data frames, end of data, finish
    codec = Codec()
    extra = {"NodeId": 1} if "NodeId" in [s.name for s in codec.message(own).signals] else {}
    inbox = queue.Queue()
    received, echoes, unknown = [], 0, 0
    with open_bus(bus_config_from_args(None)) as bus:
        notifier = can.Notifier(bus, [inbox.put])
        print("READY", bus.channel_info, flush=True)
        if sys.stdin.readline().strip() != "GO":
            sys.exit("no GO")
        deadline = time.monotonic() + 60
        for step in range(frames):
            bus.send(codec.encode(own, {"Step": step, "RunId": DATA, **extra}))
        bus.send(codec.encode(own, {"Step": frames, "RunId": END, **extra}))
        while time.monotonic() < deadline:
            try:
                msg = inbox.get(timeout=1.0)
            except queue.Empty:
                continue
            frame = codec.decode(msg)
            if frame is None:
                unknown += 1
                continue
            if frame.name == own:
                echoes += 1
                continue
            run_id = frame.signals["RunId"]
            if run_id == DATA:
                received.append(frame.signals["Step"])
            elif run_id == END:
                bus.send(codec.encode(own, {"Step": frames, "RunId": FIN, **extra}))
            elif run_id == FIN:
                break
        notifier.stop()
        if notifier.exception is not None:
            raise notifier.exception
    print(json.dumps({"received": received, "echoes": echoes, "unknown": unknown}), flush=True)
    """
)


@pytest.fixture
def broker() -> Iterator[BrokerProcess]:
    url, handle = ensure_broker(0)  # a private broker: parallel test runs do not meet
    assert handle.owned and url == handle.url
    yield handle
    handle.stop()
    assert not handle.running


def _start_peer(script: Path, own: str, other: str, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(script), own, other, str(FRAMES)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env=env,
    )


def test_two_processes_get_every_frame_of_the_other_in_order_without_echo(
    broker: BrokerProcess, tmp_path: Path
) -> None:
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    env = {**os.environ, **session_env({"interface": "remote", "channel": broker.url})}
    env.pop("CAN_CONFIG", None)
    peers = {
        "HIL_Tick": _start_peer(script, "HIL_Tick", "HIL_TickDone", env),
        "HIL_TickDone": _start_peer(script, "HIL_TickDone", "HIL_Tick", env),
    }
    try:
        for proc in peers.values():
            assert proc.stdout is not None
            ready = proc.stdout.readline()
            assert ready.startswith("READY"), proc.stderr.read() if proc.stderr else ready
            assert broker.url in ready
        for proc in peers.values():  # both are on the bus: nothing sent from now on is missed
            assert proc.stdin is not None
            proc.stdin.write("GO\n")
            proc.stdin.flush()
        results = {}
        for name, proc in peers.items():
            out, err = proc.communicate(timeout=90)
            assert proc.returncode == 0, err
            results[name] = json.loads(out.strip().splitlines()[-1])
    finally:
        for proc in peers.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    for result in results.values():
        assert result["received"] == list(range(FRAMES))  # every frame, in order, no duplicate
        assert result["echoes"] == 0
        assert result["unknown"] == 0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_hil_bus_runs_in_the_foreground_until_stopped(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "bus", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith(f"bus broker on ws://127.0.0.1:{port}/"), line
        assert broker_answers(port)
        assert main(["bus", "--status", "--port", str(port)]) == 0
        status = capsys.readouterr().out
        token = line.split(f"ws://127.0.0.1:{port}/")[1].split()[0]
        assert len(token) >= 32  # the bus token (issue 13)
        assert f"broker ws://127.0.0.1:{port}/{token}: answering" in status
        assert main(["bus", "--port", str(port)]) == 1  # a second one on the same port
        assert "already answers" in capsys.readouterr().err
        assert main(["bus", "--stop", "--port", str(port)]) == 0
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "bus broker stopped" in out
    assert not broker_answers(port)


# --- issue 13: the broker serves no files, refuses browsers and clients without the token -------
def _http(port: int, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request("GET", path, headers=headers or {})
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


WS_HEADERS = {
    "Upgrade": "websocket",
    "Connection": "Upgrade",
    "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
    "Sec-WebSocket-Version": "13",
}


def test_the_broker_serves_no_file_not_even_by_path_traversal() -> None:
    with BrokerProcess.start() as broker:
        for path in ("/", "/index.html", "/../../../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd"):
            status, body = _http(broker.port, path)
            assert status == 404, path
            assert b"root:" not in body


def test_the_broker_refuses_browsers_and_clients_without_the_token() -> None:
    with BrokerProcess.start() as broker:
        assert broker.token
        status, _ = _http(broker.port, "/", WS_HEADERS)
        assert status == 403  # no token
        status, _ = _http(broker.port, "/" + "x" * len(broker.token), WS_HEADERS)
        assert status == 403  # a wrong one
        origin = {**WS_HEADERS, "Origin": "http://evil.example"}
        status, _ = _http(broker.port, "/" + broker.token, origin)
        assert status == 403  # a web page in a local browser, even with the right token
        with pytest.raises(HilError, match="refused"):
            open_bus({"interface": "remote", "channel": f"ws://127.0.0.1:{broker.port}/"})
        with open_bus({"interface": "remote", "channel": broker.url}) as bus:
            assert "aeb-hil" in bus.channel_info
