"""The default multi-process bus of a machine without SocketCAN: a loopback broker.

Which bus a tool opens is decided in :mod:`aeb_hil.bus.config`; with no bus chosen anywhere and
no vcan0, it is the one below.

Default transport: python-can-remote (``interface="remote"``, ``channel="ws://127.0.0.1:PORT/"``).
The clients are the stock ``can_remote`` clients, so python-can's own tools work on the bench bus
too (``python -m can.logger -i remote -c ws://127.0.0.1:54701/TOKEN``). The broker is can_remote's
``RemoteServer`` run by this module (``python -m aeb_hil.bus.broker --port N``),
always bound to 127.0.0.1, with one change: inside the broker each client is a
:class:`HubBus`, a ``virtual`` bus whose fan-out holds the channel lock. Read from can_remote
0.3.0 and python-can 4.6 and checked by tests/e2e/test_transport_processes.py and
benchmarks/transport.py:

- every frame reaches every other client: the broker gives each websocket client its own virtual
  bus on one channel; a client is on the bus once ``can.Bus(...)`` has returned (the broker joins
  the bus before it answers the bus request), like a socket bound to vcan0;
- none back to its sender: the virtual bus skips the sender's queue; ``receive_own_messages=True``
  is forwarded to the broker and honoured per client (as on SocketCAN);
- none lost, in order: TCP plus unbounded queues in the broker (a slow reader costs memory, never
  frames); a sender's frames arrive in its send order. The stock virtual bus iterates the list of
  receivers without a lock, so a client leaving during another client's fan-out can make the
  iteration skip a receiver (a lost frame) and two senders' frames can interleave differently at
  different receivers. ``HubBus`` holds the lock for the whole fan-out: one total order for all
  receivers, as on a real bus, and no receiver skipped;
- loopback only: the broker binds 127.0.0.1 (can_remote's own default is 0.0.0.0);
- hardened (issue 13): can_remote's web handler would serve any file by path traversal; ours
  serves no file at all, refuses every request that carries an ``Origin`` header (a browser),
  and lets a websocket join only with the broker's token as its path. The token is made per
  broker (a private one per run, or ``hil bus``'s, kept in a 0600 file for tools started by
  hand) and reaches the broker on its stdin;
- not given: timestamps of received frames are the broker's ``time.time()`` when it fanned the
  frame out (the sender's timestamp is replaced, as the kernel does on vcan); there is no
  arbitration, error frames or bus-off; ``bus.send`` never blocks and never reports a full bus.

A run that starts its own processes uses :func:`default_bus_session`: with the default (not a
chosen) bus it starts a private broker on a free port, so concurrent runs do not hear each other,
and stops it at exit. ``hil bus`` runs a shared broker on :data:`DEFAULT_BROKER_PORT` in the
foreground for tools started by hand.
"""

from __future__ import annotations

import contextlib
import copy
import hmac
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import IO, Any

import can
from can.interfaces.virtual import VirtualBus, channels_lock

from aeb_hil.bus import lean
from aeb_hil.bus.config import (
    DEFAULT_BROKER_PORT,
    LOOPBACK_HOST,
    VCAN_CHANNEL,
    BusConfig,
    _remote_port,
    broker_answers,
    broker_url,
    read_shared_token,
    vcan_available,
    write_shared_token,
)
from aeb_hil.bus.errors import ArgumentParser, HilError

BROKER_START_TIMEOUT_S = 15.0  # Python start-up plus imports; slow on emulated CPUs
BROKER_STOP_TIMEOUT_S = 3.0
HUB_INTERFACE = "aeb-hil-hub"  # python-can interface (entry point), used inside the broker
HUB_CHANNEL = "aeb-hil"
READY_PREFIX = "READY "
TOKEN_BYTES = 24


# --- the broker ------------------------------------------------------------------------------
class HubBus(VirtualBus):
    """The broker-side bus of one client: a ``virtual`` bus whose fan-out holds the channel lock.

    Holding ``channels_lock`` while the frame is put into every other client's queue gives all
    receivers one total order and keeps a client that joins or leaves meanwhile from making the
    iteration skip another receiver. One shallow copy is shared by all receivers: the broker only
    serialises it.
    """

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        out = copy.copy(msg)
        if not self.preserve_timestamps:
            out.timestamp = time.time()
        out.channel = self.channel_id
        out.is_rx = True
        with channels_lock:
            for bus_queue in self.channel:
                if bus_queue is self.queue:
                    if not self.receive_own_messages:
                        continue
                    own = copy.copy(out)
                    own.is_rx = False
                    bus_queue.put(own)
                else:
                    bus_queue.put(out)  # unbounded queue: never blocks, never drops


def _hardened_server(port: int, token: str) -> Any:
    """can_remote's server with our request handler: it serves no files at all (the stock one
    has a path traversal: ``GET /../../proc/<pid>/environ``), refuses requests a browser makes
    (an ``Origin`` header: a web page in a local browser must not reach the bus), and lets a
    websocket join the bus only with the run's token as its path (``ws://127.0.0.1:P/TOKEN``).
    A HEAD request is answered (``Server: python-can/...``) so that tools can tell a broker is
    there, without joining."""
    from can_remote.server import ClientRequestHandler, RemoteServer

    class Handler(ClientRequestHandler):  # type: ignore[misc]
        def do_GET(self) -> None:
            if self.headers.get("Origin") is not None:
                self.send_error(403, "requests from browsers are refused")
                return
            if self.headers.get("Upgrade", "").lower() != "websocket":
                self.send_error(404)  # no file serving, whatever the path
                return
            given = self.path.strip("/").encode()
            if not hmac.compare_digest(given, token.encode()):
                self.send_error(403, "a bus token is required")
                return
            self.start_websocket()

        def do_HEAD(self) -> None:
            self.send_response(204)
            self.end_headers()

        def send_trace_webpage(self) -> None:
            self.send_error(404)

    server = RemoteServer(
        LOOPBACK_HOST, port, interface=HUB_INTERFACE, channel=HUB_CHANNEL, ignore_config=True
    )
    server.RequestHandlerClass = Handler
    return server


def new_token() -> str:
    """An unguessable bus token (URL-safe)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def serve_broker(
    port: int = DEFAULT_BROKER_PORT,
    *,
    token: str,
    on_ready: Callable[[int], None] | None = None,
) -> None:
    """Run the hardened broker on 127.0.0.1:``port`` (0 = a free port) until interrupted; only
    clients that present ``token`` join the bus.

    ``on_ready(port)`` is called once the socket listens. SIGTERM stops it like Ctrl-C.
    """
    # HubBus is python-can's interface HUB_INTERFACE through the package's ``can.interface``
    # entry point (pyproject.toml): nothing in python-can is patched
    server = _hardened_server(port, token)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        if on_ready is not None:
            on_ready(int(server.server_port))
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


# strong references: a dropped handle of a running broker is still found (and stoppable)
_LIVE_BROKERS: set[BrokerProcess] = set()


def live_brokers() -> list[BrokerProcess]:
    """Broker processes started by this process and not stopped yet (for leak checks)."""
    return [b for b in _LIVE_BROKERS if b.running]


class BrokerProcess:
    """A broker on 127.0.0.1: a child process this object owns, or one that was already running.

    Use :meth:`start` (or :func:`ensure_broker`); :meth:`stop` ends an owned broker and does
    nothing for one that was only reused. A context manager.
    """

    def __init__(
        self,
        port: int,
        proc: subprocess.Popen[bytes] | None = None,
        stderr: IO[bytes] | None = None,
        token: str | None = None,
    ) -> None:
        self.port = port
        self.proc = proc
        self.token = token
        self._stderr = stderr
        if proc is not None:
            _LIVE_BROKERS.add(self)

    @property
    def url(self) -> str:
        """The URL clients open, with the bus token."""
        return broker_url(self.port, self.token)

    @property
    def owned(self) -> bool:
        return self.proc is not None

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @classmethod
    def start(
        cls,
        port: int = 0,
        timeout_s: float = BROKER_START_TIMEOUT_S,
        token: str | None = None,
    ) -> BrokerProcess:
        """Start ``python -m aeb_hil.bus.broker --port PORT``; wait until it listens. The token
        (a new one by default) goes to it on its stdin, never on a command line."""
        token = token or new_token()
        stderr = tempfile.TemporaryFile()
        # a broker never touches MF4: started lean (0.4 s less start-up)
        argv = [*lean.command("aeb_hil.bus.broker"), "--port", str(port)]
        try:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.PIPE,  # the broker exits when this pipe closes (we died)
                stdout=subprocess.PIPE,
                stderr=stderr,
                start_new_session=True,  # a Ctrl-C in the terminal is handled by us, not it
            )
        except OSError as exc:
            stderr.close()
            raise HilError(f"cannot start the bus broker: {exc}") from None
        assert proc.stdout is not None and proc.stdin is not None
        try:
            proc.stdin.write(token.encode("ascii") + b"\n")
            proc.stdin.flush()
        except OSError:
            pass
        line = _read_line(proc.stdout, timeout_s)
        if not line.startswith(READY_PREFIX):
            _kill(proc)
            stderr.seek(0)
            lines = stderr.read().decode(errors="replace").strip().splitlines()
            stderr.close()
            why = (
                lines[-1].removeprefix("error: ") if lines else f"no answer within {timeout_s:g} s"
            )
            raise HilError(f"cannot start the bus broker on {LOOPBACK_HOST}:{port}: {why}")
        return cls(int(line[len(READY_PREFIX) :]), proc, stderr, token)

    def stop(self, timeout_s: float = BROKER_STOP_TIMEOUT_S) -> None:
        """Stop an owned broker (close its stdin, then SIGTERM, then SIGKILL)."""
        proc = self.proc
        if proc is None:
            return
        if proc.poll() is None:
            with contextlib.suppress(OSError):
                if proc.stdin is not None:
                    proc.stdin.close()
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                _kill(proc)
        for stream in (proc.stdin, proc.stdout, self._stderr):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        _LIVE_BROKERS.discard(self)

    def __enter__(self) -> BrokerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "owned" if self.owned else "reused"
        return f"BrokerProcess({self.url}, {state})"


def _read_line(stream: IO[bytes], timeout_s: float) -> str:
    """One line from a child's stdout, or "" on timeout/EOF."""
    import selectors

    with selectors.DefaultSelector() as sel:
        sel.register(stream, selectors.EVENT_READ)
        if not sel.select(timeout_s):
            return ""
    return stream.readline().decode(errors="replace").strip()


def _kill(proc: subprocess.Popen[bytes]) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        try:
            proc.wait(timeout=BROKER_STOP_TIMEOUT_S)
            return
        except subprocess.TimeoutExpired:
            continue


def _known_token(port: int) -> str | None:
    """The token of the broker on ``port``: ours if we started it, else the shared one."""
    for broker in _LIVE_BROKERS:
        if broker.port == port and broker.running:
            return broker.token
    return read_shared_token(port)


def ensure_broker(port: int | None = None) -> tuple[str, BrokerProcess]:
    """A broker to use: ``port`` None = :data:`DEFAULT_BROKER_PORT`, 0 = a new one on a free port.

    On a fixed port a broker that already answers is reused (the handle does not own it and its
    ``stop()`` does nothing); otherwise one is started. Returns ``(url, handle)``.
    """
    if port is None:
        port = DEFAULT_BROKER_PORT
    if port and broker_answers(port):
        reused = BrokerProcess(port, token=_known_token(port))
        return reused.url, reused
    try:
        broker = BrokerProcess.start(port)
    except HilError:
        if port and broker_answers(port):  # another process started one meanwhile
            reused = BrokerProcess(port, token=_known_token(port))
            return reused.url, reused
        raise
    if port:  # a shared port: tools started by hand find the token there
        assert broker.token is not None
        write_shared_token(port, broker.token)
    return broker.url, broker


@contextlib.contextmanager
def default_bus_session(
    config: Mapping[str, Any] | None = None, *, port: int | None = None
) -> Iterator[BusConfig]:
    """The bus config for a run's processes; starts a broker when needed and stops it at exit.

    - ``config`` None or the default (``origin == "default"``): ``socketcan``/``vcan0`` when it
      exists, else a private broker (on ``port``, default a free port);
    - a ``remote`` config on loopback: the broker at its port, started if none answers;
    - any other config (SocketCAN, a real adapter): used as it is.
    """
    origin = getattr(config, "origin", "arguments") if config is not None else "default"
    if config is None or origin == "default":
        if vcan_available():
            yield BusConfig({"interface": "socketcan", "channel": VCAN_CHANNEL}, origin="default")
            return
        url, broker = ensure_broker(0 if port is None else port)
        session = BusConfig({"interface": "remote", "channel": url}, origin="session")
    else:
        remote_port = _remote_port(config)
        if remote_port is None:
            yield BusConfig(config, origin=origin)
            return
        url, broker = ensure_broker(remote_port)
        session = BusConfig(config, origin=origin)
    try:
        yield session
    finally:
        broker.stop()


def session_env(config: Mapping[str, Any]) -> dict[str, str]:
    """python-can environment variables that make a child process open ``config``."""
    env = {"CAN_INTERFACE": str(config["interface"]), "CAN_CHANNEL": str(config["channel"])}
    if config.get("bitrate"):
        env["CAN_BITRATE"] = str(config["bitrate"])
    return env


# --- python -m aeb_hil.bus.broker: the broker child of BrokerProcess ---------------
def _broker_main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m aeb_hil.bus.broker")
    parser.add_argument("--port", type=int, default=DEFAULT_BROKER_PORT)
    args = parser.parse_args(argv)
    token = _read_token_line()
    if not token:
        print("error: no bus token on stdin", file=sys.stderr)  # noqa: T201
        return 1

    def ready(port: int) -> None:
        sys.stdout.write(f"{READY_PREFIX}{port}\n")
        sys.stdout.flush()
        threading.Thread(target=_watch_parent, daemon=True).start()

    def _watch_parent() -> None:
        # EOF on stdin: the parent closed it (stop()) or died. Either way: stop serving.
        # os.read on the raw descriptor: a daemon thread blocked in the buffered sys.stdin
        # would hold its lock and abort the interpreter at shutdown.
        with contextlib.suppress(OSError):
            while os.read(0, 4096):
                pass
        os.kill(os.getpid(), signal.SIGTERM)

    try:
        serve_broker(args.port, token=token, on_ready=ready)
    except OSError as exc:
        print(f"error: cannot listen on {LOOPBACK_HOST}:{args.port}: {exc}", file=sys.stderr)  # noqa: T201
        return 1
    return 0


def _read_token_line() -> str:
    """The first line of stdin, read from the raw descriptor (the watcher thread reads on)."""
    data = b""
    while not data.endswith(b"\n"):
        chunk = os.read(0, 1)
        if not chunk:
            break
        data += chunk
    return data.decode("ascii", errors="replace").strip()


if __name__ == "__main__":
    raise SystemExit(_broker_main())
