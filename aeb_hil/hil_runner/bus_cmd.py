"""``hil bus``: run the shared loopback broker in the foreground, report or stop it."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import tempfile
import time
from pathlib import Path

from aeb_hil.bus.broker import BROKER_STOP_TIMEOUT_S, new_token, serve_broker
from aeb_hil.bus.config import (
    DEFAULT_BROKER_PORT,
    LOOPBACK_HOST,
    broker_answers,
    broker_url,
    bus_config_from_args,
    read_shared_token,
    vcan_available,
    write_shared_token,
)
from aeb_hil.bus.errors import HilError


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
        raise HilError(f"a bus broker already answers on port {args.port} (`hil bus --status`)")
    pidfile = _pidfile(args.port)
    token = new_token()

    def ready(port: int) -> None:
        pidfile.write_text(f"{os.getpid()}\n")
        token_file = write_shared_token(port, token)
        url = broker_url(port, token)
        print(f"bus broker on {url} (loopback only; the path is the bus token); Ctrl-C stops")
        print(f"  other tools: -i remote -c {url}")
        print(f"  the token is also in {token_file} (mode 0600)", flush=True)

    try:
        serve_broker(args.port, token=token, on_ready=ready)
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
    token = read_shared_token(port)
    shown = broker_url(port, token) if token else f"{broker_url(port)} (token unknown)"
    print(f"broker {shown}: {state}")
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
