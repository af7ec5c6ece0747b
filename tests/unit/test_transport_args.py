"""Bus arguments, environment/config-file fallback, default selection, open_bus errors, sessions."""

from __future__ import annotations

import argparse
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import can.util
import pytest

from aeb_hil.bus import broker as transport
from aeb_hil.bus import config as bus_config
from aeb_hil.bus.broker import default_bus_session, ensure_broker, live_brokers
from aeb_hil.bus.config import (
    BusConfig,
    add_bus_arguments,
    broker_answers,
    bus_config_from_args,
    open_bus,
)
from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner.cli import main
from aeb_hil.hil_runner.processes import private_bus


@pytest.fixture(autouse=True)
def clean_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[Path]:
    """No CAN_* variables, no config file, no can.rc, no vcan0: each test sets what it needs."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "no-such.canrc")])
    monkeypatch.setattr(can, "rc", {})
    sys_net = tmp_path / "sys-class-net"
    sys_net.mkdir()
    monkeypatch.setattr(bus_config, "SYS_CLASS_NET", sys_net)
    yield sys_net


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(argv)


def _closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


# --- configuration ---------------------------------------------------------------------------
def test_python_can_arguments_are_used() -> None:
    args = _parse(
        ["-i", "virtual", "-c", "bench", "-b", "500000", "--bus-kwargs", "receive_own_messages=1"]
    )
    config = bus_config_from_args(args)
    assert isinstance(config, dict) and config.origin == "arguments"
    assert config["interface"] == "virtual"
    assert config["channel"] == "bench"
    assert config["bitrate"] == 500000
    assert config["receive_own_messages"] == 1


def test_environment_is_used_without_arguments(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    config = bus_config_from_args(_parse([]))
    assert (config["interface"], config["channel"], config.origin) == (
        "virtual",
        "from-env",
        "environment",
    )


def test_arguments_win_over_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "can7")
    config = bus_config_from_args(_parse(["-i", "virtual", "-c", "mine"]))
    assert (config["interface"], config["channel"]) == ("virtual", "mine")


def test_config_file_is_used_last(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    rc = tmp_path / "canrc"
    rc.write_text("[default]\ninterface = virtual\nchannel = from-file\nbitrate = 250000\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(rc)])
    config = bus_config_from_args(None)
    assert (config["interface"], config["channel"], config.origin) == (
        "virtual",
        "from-file",
        "config file",
    )
    assert config["bitrate"] == 250000
    monkeypatch.setenv("CAN_CHANNEL", "env-wins")
    assert bus_config_from_args(None)["channel"] == "env-wins"


def test_default_is_the_local_broker_without_vcan0() -> None:
    config = bus_config_from_args(None)
    assert config.origin == "default"
    assert config["interface"] == "remote"
    assert config["channel"] == f"ws://127.0.0.1:{transport.DEFAULT_BROKER_PORT}/"


def test_default_is_vcan0_when_it_exists(clean_can_config: Path) -> None:
    (clean_can_config / "vcan0").mkdir()
    config = bus_config_from_args(None)
    assert (config["interface"], config["channel"], config.origin) == (
        "socketcan",
        "vcan0",
        "default",
    )


@pytest.mark.parametrize(
    ("channel", "interface"),
    [("ws://127.0.0.1:5000/", "remote"), ("can3", "socketcan"), ("vcan0", "socketcan")],
)
def test_channel_without_interface_picks_the_interface(channel: str, interface: str) -> None:
    config = bus_config_from_args(_parse(["-c", channel]))
    assert (config["interface"], config["channel"]) == (interface, channel)
    # a chosen channel is a chosen bus: a run uses it (and a DUT already on it can be tested),
    # it does not fall back to a private broker
    assert config.origin == "arguments"
    assert not private_bus(config)


# --- opening ---------------------------------------------------------------------------------
def test_open_bus_opens_a_virtual_bus() -> None:
    config = BusConfig({"interface": "virtual", "channel": f"t-{uuid.uuid4().hex}"})
    with open_bus(config) as first, open_bus(config) as second:
        first.send(can.Message(arbitration_id=1, data=[7], is_extended_id=False))
        msg = second.recv(1.0)
        assert msg is not None and bytes(msg.data) == b"\x07"


@pytest.mark.parametrize(
    ("config", "names"),
    [
        pytest.param(
            {"interface": "socketcan", "channel": "vcan9"},
            "socketcan channel vcan9",
            id="missing-socketcan-channel",
        ),
        ({"interface": "no-such-interface", "channel": "x"}, "no-such-interface channel x"),
    ],
)
def test_open_bus_failure_is_one_line_naming_the_bus(config: dict[str, str], names: str) -> None:
    with pytest.raises(HilError) as info:
        open_bus(config)
    text = str(info.value)
    assert names in text and "\n" not in text


def test_open_bus_without_broker_says_how_to_start_one() -> None:
    port = _closed_port()
    with pytest.raises(HilError, match=f"hil bus --port {port}"):
        open_bus({"interface": "remote", "channel": f"ws://127.0.0.1:{port}/"})


def test_cli_reports_a_bus_that_cannot_be_opened(capsys: pytest.CaptureFixture[str]) -> None:
    port = _closed_port()
    code = main(["trace", "record", "x.log", "-i", "remote", "-c", f"ws://127.0.0.1:{port}/"])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("error: cannot open bus remote") and err.count("\n") == 1


# --- the broker inside (in-process): vcan semantics ----------------------------------------------
def test_hub_bus_fans_out_to_all_others_in_one_order_and_never_echoes() -> None:
    channel = f"hub-{uuid.uuid4().hex}"
    a, b, c = (transport.HubBus(channel) for _ in range(3))
    own = transport.HubBus(channel, receive_own_messages=True)
    try:
        for i in range(5):
            (a if i % 2 else b).send(can.Message(arbitration_id=i, is_extended_id=False))
        assert a.recv(0) is not None  # b's frames reach a
        got = {
            name: [m.arbitration_id for m in iter(lambda bus=bus: bus.recv(0), None)]
            for name, bus in (("a", a), ("b", b), ("c", c), ("own", own))
        }
        assert got["a"] == [2, 4]  # b sent 0, 2, 4 (a's first was taken above); none of a's own
        assert got["b"] == [1, 3]
        assert got["c"] == got["own"] == [0, 1, 2, 3, 4]  # one total order for every receiver
        own.send(can.Message(arbitration_id=9, is_extended_id=False))
        echo = own.recv(0)
        assert echo is not None and echo.arbitration_id == 9 and not echo.is_rx
    finally:
        for bus in (a, b, c, own):
            bus.shutdown()


# --- broker processes and sessions ---------------------------------------------------------
def test_ensure_broker_starts_and_reuses() -> None:
    url, first = ensure_broker(0)
    try:
        assert first.owned and broker_answers(first.port)
        # the URL carries the broker's unguessable token (issue 13)
        assert first.token and len(first.token) >= 32
        assert url == f"ws://127.0.0.1:{first.port}/{first.token}"
        again_url, again = ensure_broker(first.port)
        assert again_url == url and not again.owned
        again.stop()  # a reused broker is not ours to stop
        assert broker_answers(first.port)
    finally:
        first.stop()
    assert not broker_answers(first.port)
    assert first not in live_brokers()


def test_default_session_starts_a_private_broker_and_stops_it() -> None:
    with default_bus_session(None) as config:
        assert config["interface"] == "remote"
        port = transport._remote_port(config)
        assert port is not None and port != transport.DEFAULT_BROKER_PORT
        assert broker_answers(port)
        with open_bus(config) as bus:
            assert "aeb-hil" in bus.channel_info
    assert not broker_answers(port)


def test_session_with_a_chosen_non_remote_bus_starts_nothing() -> None:
    chosen = BusConfig({"interface": "virtual", "channel": "x"}, origin="arguments")
    before = len(live_brokers())
    with default_bus_session(chosen) as config:
        assert dict(config) == dict(chosen)
        assert len(live_brokers()) == before


def test_session_on_a_running_broker_reuses_it() -> None:
    url, broker = ensure_broker(0)
    try:
        chosen = BusConfig({"interface": "remote", "channel": url}, origin="environment")
        with default_bus_session(chosen) as config:
            assert config["channel"] == url
            assert live_brokers() == [broker]
        assert broker_answers(broker.port)
    finally:
        broker.stop()


def test_hil_bus_status_reports_the_bus(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "statuschan")
    assert main(["bus", "--status", "--port", str(_closed_port())]) == 0
    out = capsys.readouterr().out
    assert "bus: virtual statuschan (environment)" in out
    assert "not running" in out
