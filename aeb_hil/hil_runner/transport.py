"""Which bus the tools open, and the default multi-process bus of a machine without SocketCAN.

Every process opens its bus with python-can's own arguments (``-i/--interface``, ``-c/--channel``,
``-b/--bitrate``, ``--bus-kwargs``...) or, when none is given, python-can's environment variables
(``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) and config file
(``~/.canrc``...). With no interface anywhere the tools pick ``socketcan``/``vcan0`` when that
interface exists, else the default transport below.

Default transport: python-can-remote (``interface="remote"``, ``channel="ws://127.0.0.1:PORT/"``).
The clients are the stock ``can_remote`` clients, so python-can's own tools work on the bench bus
too (``python -m can.logger -i remote -c ws://127.0.0.1:54701/``). The broker is can_remote's
``RemoteServer`` run by this module (``python -m aeb_hil.hil_runner.transport --port N``),
always bound to 127.0.0.1, with one change: inside the broker each client is a
:class:`_HubBus`, a ``virtual`` bus whose fan-out holds the channel lock. Read from can_remote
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
  different receivers. ``_HubBus`` holds the lock for the whole fan-out: one total order for all
  receivers, as on a real bus, and no receiver skipped;
- loopback only: the broker binds 127.0.0.1 (can_remote's own default is 0.0.0.0);
- not given: timestamps of received frames are the broker's ``time.time()`` when it fanned the
  frame out (the sender's timestamp is replaced, as the kernel does on vcan); there is no
  arbitration, error frames or bus-off; ``bus.send`` never blocks and never reports a full bus.

A run that starts its own processes uses :func:`default_bus_session`: with the default (not a
chosen) bus it starts a private broker on a free port, so concurrent runs do not hear each other,
and stops it at exit. ``hil bus`` runs a shared broker on :data:`DEFAULT_BROKER_PORT` in the
foreground for tools started by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import http.client
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlparse

import can
import can.cli
import can.util
from can.interfaces.virtual import VirtualBus, channels_lock

from aeb_hil.hil_runner.errors import HilError

#: can_remote's own default port (``can_remote.DEFAULT_PORT``): the shared broker of ``hil bus``
DEFAULT_BROKER_PORT = 54701
LOOPBACK_HOST = "127.0.0.1"
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
VCAN_CHANNEL = "vcan0"
SYS_CLASS_NET = Path("/sys/class/net")
BROKER_START_TIMEOUT_S = 15.0  # Python start-up plus imports; slow on emulated CPUs
BROKER_STOP_TIMEOUT_S = 3.0
BROKER_PROBE_TIMEOUT_S = 1.0
HUB_INTERFACE = "aeb-hil-hub"  # registered only inside the broker process
HUB_CHANNEL = "aeb-hil"
READY_PREFIX = "READY "

# python-can's bus arguments (can.cli.add_bus_arguments) -> bus config keys
_BUS_ARG_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "can_filters")


# --- bus arguments and configuration ---------------------------------------------------------
def add_bus_arguments(parser: argparse.ArgumentParser, *, filter_arg: bool = False) -> None:
    """Add python-can's own bus arguments: ``-i``, ``-c``, ``-b``, ``--fd``, ``--bus-kwargs``..."""
    can.cli.add_bus_arguments(parser, filter_arg=filter_arg)


class BusConfig(dict[str, Any]):
    """Keyword arguments for ``can.Bus`` (a plain dict), plus where they came from.

    ``origin`` is ``"arguments"``, ``"environment"``, ``"config file"``, ``"default"`` (nothing
    chosen anywhere) or ``"session"`` (made by :func:`default_bus_session`).
    """

    def __init__(self, data: Mapping[str, Any] | None = None, origin: str = "arguments") -> None:
        super().__init__(data or {})
        self.origin = origin

    def describe(self) -> str:
        return f"{self.get('interface')} {self.get('channel')} ({self.origin})"


def vcan_available(name: str = VCAN_CHANNEL, sys_net: Path | None = None) -> bool:
    """Whether the SocketCAN interface ``name`` exists (``/sys/class/net/NAME``)."""
    return ((sys_net or SYS_CLASS_NET) / name).exists()


def broker_url(port: int, host: str = LOOPBACK_HOST) -> str:
    return f"ws://{host}:{port}/"


def default_bus_config(*, broker_port: int = DEFAULT_BROKER_PORT) -> BusConfig:
    """The bus with nothing chosen: ``socketcan``/``vcan0`` if it exists, else the local broker."""
    if vcan_available():
        return BusConfig({"interface": "socketcan", "channel": VCAN_CHANNEL}, origin="default")
    return BusConfig({"interface": "remote", "channel": broker_url(broker_port)}, origin="default")


def _given_from_args(args: argparse.Namespace | None) -> dict[str, Any]:
    given: dict[str, Any] = {}
    if args is None:
        return given
    for key in _BUS_ARG_KEYS:
        value = getattr(args, key, None)
        if value is not None:
            given[key] = value
    given.update(getattr(args, "bus_kwargs", None) or {})
    return given


def bus_config_from_args(args: argparse.Namespace | None = None) -> BusConfig:
    """The bus of parsed :func:`add_bus_arguments`, else environment/config file, else the default.

    Arguments win over ``CAN_*`` environment variables, which win over the config file
    (``can.util.load_config``). With no interface anywhere: a channel that is a ``ws://`` URL
    means ``remote``, any other channel ``socketcan``, no channel the default
    (:func:`default_bus_config`).
    """
    given = _given_from_args(args)
    sources: list[tuple[str, Mapping[str, Any]]] = [
        ("arguments", given),
        ("arguments", can.rc),
        ("environment", can.util.load_environment_config()),
        ("config file", can.util.load_file_config()),
    ]
    origin = "default"
    interface = channel = None
    for name, source in sources:
        value = source.get("interface") or source.get("bustype")
        if value and interface is None:
            interface, origin = value, name
        if source.get("channel") and channel is None:
            channel = source["channel"]
    if interface is None:
        if channel is None:
            default = default_bus_config()
            given.update(default)
        elif str(channel).startswith(("ws://", "wss://")):
            given["interface"] = "remote"
        else:
            given["interface"] = "socketcan"
    try:
        config = can.util.load_config(config=given)
    except (NotImplementedError, ValueError, TypeError) as exc:  # unknown interface, bad port...
        raise HilError(f"bad bus configuration: {exc}") from None
    return BusConfig(config, origin=origin)


# --- opening a bus ---------------------------------------------------------------------------
def _remote_port(config: Mapping[str, Any]) -> int | None:
    """The port of a ``remote`` config on loopback (a broker this machine can run), else None."""
    if config.get("interface") != "remote":
        return None
    url = urlparse(str(config.get("channel") or ""))
    if url.scheme != "ws" or url.hostname not in LOOPBACK_NAMES:
        return None
    try:
        return url.port or None
    except ValueError:
        return None


def open_bus(config: Mapping[str, Any] | None = None, **overrides: Any) -> can.BusABC:
    """Open the bus ``config`` (e.g. from :func:`bus_config_from_args`) with ``overrides``.

    Raises :class:`HilError` with one line naming interface and channel if it cannot be opened.
    """
    cfg: dict[str, Any] = dict(config or {})
    cfg.update(overrides)
    if not cfg.get("interface"):
        cfg = {**default_bus_config(), **{k: v for k, v in cfg.items() if v is not None}}
    interface = cfg.pop("interface")
    channel = cfg.pop("channel", None)
    where = f"{interface} channel {channel}"
    port = _remote_port({"interface": interface, "channel": channel})
    if port is not None and not broker_answers(port):
        raise HilError(
            f"cannot open bus {where}: no bus broker answers there "
            f"(start one with `hil bus --port {port}`)"
        )
    try:
        return can.Bus(channel=channel, interface=interface, ignore_config=True, **cfg)
    except Exception as exc:  # every backend raises its own types (CanError, OSError, assert...)
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise HilError(f"cannot open bus {where}: {text}") from exc


# --- the broker ------------------------------------------------------------------------------
class _HubBus(VirtualBus):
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


def serve_broker(
    port: int = DEFAULT_BROKER_PORT, *, on_ready: Callable[[int], None] | None = None
) -> None:
    """Run the can_remote broker on 127.0.0.1:``port`` (0 = a free port) until interrupted.

    ``on_ready(port)`` is called once the socket listens. SIGTERM stops it like Ctrl-C.
    """
    from can.interfaces import BACKENDS
    from can_remote.server import RemoteServer

    BACKENDS[HUB_INTERFACE] = (_HubBus.__module__, _HubBus.__name__)
    server = RemoteServer(
        LOOPBACK_HOST, port, interface=HUB_INTERFACE, channel=HUB_CHANNEL, ignore_config=True
    )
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


def broker_answers(port: int, timeout_s: float = BROKER_PROBE_TIMEOUT_S) -> bool:
    """Whether a python-can-remote broker answers HTTP on 127.0.0.1:``port``.

    A HEAD request is answered by the broker's HTTP handler without joining the bus; its
    ``Server`` header names python-can.
    """
    conn = http.client.HTTPConnection(LOOPBACK_HOST, port, timeout=timeout_s)
    try:
        conn.request("HEAD", "/")
        response = conn.getresponse()
        response.read()
        return "python-can/" in (response.getheader("Server") or "")
    except (OSError, http.client.HTTPException):
        return False
    finally:
        conn.close()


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
    ) -> None:
        self.port = port
        self.proc = proc
        self._stderr = stderr
        if proc is not None:
            _LIVE_BROKERS.add(self)

    @property
    def url(self) -> str:
        return broker_url(self.port)

    @property
    def owned(self) -> bool:
        return self.proc is not None

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @classmethod
    def start(cls, port: int = 0, timeout_s: float = BROKER_START_TIMEOUT_S) -> BrokerProcess:
        """Start ``python -m aeb_hil.hil_runner.transport --port PORT``; wait until it listens."""
        stderr = tempfile.TemporaryFile()
        argv = [sys.executable, "-m", "aeb_hil.hil_runner.transport", "--port", str(port)]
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
        assert proc.stdout is not None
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
        return cls(int(line[len(READY_PREFIX) :]), proc, stderr)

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


def ensure_broker(port: int | None = None) -> tuple[str, BrokerProcess]:
    """A broker to use: ``port`` None = :data:`DEFAULT_BROKER_PORT`, 0 = a new one on a free port.

    On a fixed port a broker that already answers is reused (the handle does not own it and its
    ``stop()`` does nothing); otherwise one is started. Returns ``(url, handle)``.
    """
    if port is None:
        port = DEFAULT_BROKER_PORT
    if port and broker_answers(port):
        reused = BrokerProcess(port)
        return reused.url, reused
    try:
        broker = BrokerProcess.start(port)
    except HilError:
        if port and broker_answers(port):  # another process started one meanwhile
            reused = BrokerProcess(port)
            return reused.url, reused
        raise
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


# --- hil bus ---------------------------------------------------------------------------------
def _pidfile(port: int) -> Path:
    return Path(tempfile.gettempdir()) / f"aeb-hil-broker-{os.getuid()}-{port}.pid"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "bus",
        help="run the default bus broker, or show which bus the tools use",
        description=(
            "Run the default multi-process bus (a python-can-remote broker on 127.0.0.1) in the "
            "foreground until Ctrl-C, or report which bus the tools would open right now."
        ),
    )
    p.add_argument(
        "--port", type=int, default=DEFAULT_BROKER_PORT, help="broker port (default %(default)s)"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--status", action="store_true", help="show which bus the tools would use")
    mode.add_argument("--stop", action="store_true", help="stop a broker started by `hil bus`")
    p.set_defaults(func=cmd_bus)


def cmd_bus(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise HilError(f"--port must be 1..65535, got {args.port}")
    if args.status:
        return _bus_status(args.port)
    if args.stop:
        return _bus_stop(args.port)
    if broker_answers(args.port):
        raise HilError(f"a bus broker already answers at {broker_url(args.port)}")
    pidfile = _pidfile(args.port)

    def ready(port: int) -> None:
        pidfile.write_text(f"{os.getpid()}\n")
        print(f"bus broker on {broker_url(port)} (loopback only); Ctrl-C stops", flush=True)
        print(f"  other tools: -i remote -c {broker_url(port)}", flush=True)

    try:
        serve_broker(args.port, on_ready=ready)
    except OSError as exc:
        raise HilError(f"cannot listen on {LOOPBACK_HOST}:{args.port}: {exc.strerror}") from None
    finally:
        with contextlib.suppress(OSError):
            pidfile.unlink()
    print("bus broker stopped", flush=True)
    return 0


def _bus_status(port: int) -> int:
    config = bus_config_from_args(None)
    print(f"bus: {config.describe()}")
    print(f"vcan0: {'present' if vcan_available() else 'absent (no SocketCAN vcan0)'}")
    state = "answering" if broker_answers(port) else "not running"
    print(f"broker {broker_url(port)}: {state}")
    return 0


def _bus_stop(port: int) -> int:
    pidfile = _pidfile(port)
    try:
        pid = int(pidfile.read_text().strip())
    except (OSError, ValueError):
        raise HilError(f"no broker started by `hil bus` on port {port}") from None
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        cmdline = b""
    if b"hil" not in cmdline:
        with contextlib.suppress(OSError):
            pidfile.unlink()
        raise HilError(f"the broker of port {port} (pid {pid}) is not running")
    os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + BROKER_STOP_TIMEOUT_S
    while broker_answers(port) and time.monotonic() < deadline:
        time.sleep(0.05)
    print(f"stopped the bus broker on port {port} (pid {pid})")
    return 0


# --- python -m aeb_hil.hil_runner.transport: the broker child of BrokerProcess ---------------
def _broker_main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m aeb_hil.hil_runner.transport")
    parser.add_argument("--port", type=int, default=DEFAULT_BROKER_PORT)
    args = parser.parse_args(argv)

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
        serve_broker(args.port, on_ready=ready)
    except OSError as exc:
        print(f"error: cannot listen on {LOOPBACK_HOST}:{args.port}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(_broker_main())
