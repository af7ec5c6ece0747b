"""Which bus a tool opens: python-can's own arguments, environment and config file, then vcan0.

Every process opens its bus with python-can's own arguments (``-i/--interface``,
``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs``...) or, when none is given, python-can's
environment variables (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) and
config file (``~/.canrc``...). With no interface anywhere the tools pick ``socketcan``/``vcan0``
when that interface exists, else the default transport of a machine without SocketCAN: the
loopback broker of :mod:`aeb_hil.bus.broker` (``interface="remote"``,
``channel="ws://127.0.0.1:PORT/"``).
"""

from __future__ import annotations

import argparse
import http.client
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import can
import can.cli
import can.util

from aeb_hil.bus.errors import HilError

#: can_remote's own default port (``can_remote.DEFAULT_PORT``): the shared broker of ``hil bus``
DEFAULT_BROKER_PORT = 54701
LOOPBACK_HOST = "127.0.0.1"
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
VCAN_CHANNEL = "vcan0"
SYS_CLASS_NET = Path("/sys/class/net")
BROKER_PROBE_TIMEOUT_S = 1.0

# python-can's bus arguments (can.cli.add_bus_arguments) -> bus config keys
_BUS_ARG_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "can_filters")


# --- bus arguments and configuration ---------------------------------------------------------
def add_bus_arguments(parser: argparse.ArgumentParser, *, filter_arg: bool = False) -> None:
    """Add python-can's own bus arguments: ``-i``, ``-c``, ``-b``, ``--fd``, ``--bus-kwargs``...

    The interface list (two dozen names) is moved from the usage line into the help text."""
    can.cli.add_bus_arguments(parser, filter_arg=filter_arg)
    for action in parser._actions:
        if "--interface" in action.option_strings and action.choices:
            names = ", ".join(str(c) for c in action.choices)
            action.metavar = "INTERFACE"
            action.help = f"{action.help or 'python-can interface'} (one of: {names})"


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


def broker_url(port: int, token: str | None = None, host: str = LOOPBACK_HOST) -> str:
    """``ws://127.0.0.1:PORT/TOKEN``: a client joins the broker's bus only with its token."""
    return f"ws://{host}:{port}/{token or ''}"


def _runtime_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR")
    path = (
        Path(base) / "aeb-hil" if base else Path(tempfile.gettempdir()) / f"aeb-hil-{os.getuid()}"
    )
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    return path


def shared_token_path(port: int) -> Path:
    """Where the token of the shared broker on ``port`` (``hil bus``) is kept (0600)."""
    return _runtime_dir() / f"bus-{port}.token"


def read_shared_token(port: int) -> str | None:
    try:
        return shared_token_path(port).read_text().strip() or None
    except OSError:
        return None


def write_shared_token(port: int, token: str) -> Path:
    path = shared_token_path(port)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(token + "\n")
    return path


def default_bus_config(*, broker_port: int = DEFAULT_BROKER_PORT) -> BusConfig:
    """The bus with nothing chosen: ``socketcan``/``vcan0`` if it exists, else the local broker
    (``hil bus``; its token is read from :func:`shared_token_path`)."""
    if vcan_available():
        return BusConfig({"interface": "socketcan", "channel": VCAN_CHANNEL}, origin="default")
    url = broker_url(broker_port, read_shared_token(broker_port))
    return BusConfig({"interface": "remote", "channel": url}, origin="default")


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
                origin = name  # a channel chosen without an interface is still a choice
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
    except AssertionError as exc:  # can_remote: the broker did not accept the websocket
        if port is not None and "status" in str(exc):
            raise HilError(
                f"cannot open bus {where}: the broker refused it: a broker's URL carries its "
                "bus token (`hil bus --status` shows the shared one)"
            ) from exc
        raise HilError(f"cannot open bus {where}: {exc or type(exc).__name__}") from exc
    except Exception as exc:  # every backend raises its own types (CanError, OSError, assert...)
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise HilError(f"cannot open bus {where}: {text}") from exc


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
