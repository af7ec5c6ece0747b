"""pytest plugin (entry point ``pytest11``): fixtures for testing an AEB ECU on the bench.

In your own CI, with your firmware started by the runner::

    def test_blind_intersection(run_scenario):
        result = run_scenario(system="radar", field="open", ego_kph=30, target_kph=30)
        assert result["verdict"] == "PASS", result["verdict_reason"]
        assert result["brake_start_distance_m"] > 5

    $ pytest --hil-dut-cmd "./build/aeb_fw vcan0" --hil-mode realtime -i socketcan -c vcan0

Without ``--hil-dut-cmd`` the fixtures test our own ECU emulator (``aeb-ecu``). Options:
``--hil-dut-cmd`` (command that starts the ECU under test), ``--hil-dut-on-bus`` (it is already
running on the bus), ``--hil-mode`` (lockstep or realtime; inprocess runs without a bus),
``--hil-interface``/``--hil-channel`` (python-can bus; default vcan0 when present, else the
loopback broker), ``--hil-start-timeout``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from aeb_hil.hil_runner.scenario import Scenario


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("aeb-hil", "aeb-hil: test an AEB ECU on the bench")
    group.addoption("--hil-dut-cmd", default=None, help="command that starts the ECU under test")
    group.addoption(
        "--hil-dut-on-bus",
        action="store_true",
        help="the ECU under test is already running on the bus",
    )
    group.addoption(
        "--hil-mode",
        default="lockstep",
        choices=("inprocess", "lockstep", "realtime"),
        help="clock of the runs (default lockstep; realtime for ECUs without HIL_Tick)",
    )
    group.addoption("--hil-interface", default=None, help="python-can interface (e.g. socketcan)")
    group.addoption("--hil-channel", default=None, help="python-can channel (e.g. vcan0)")
    group.addoption(
        "--hil-start-timeout",
        type=float,
        default=3.0,
        help="s the plant waits for the DUT's first answer (default 3; slower: FAIL)",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "hil: a test that runs closed-loop scenarios on the bench")


@pytest.fixture(scope="session")
def hil_bus_config(request: pytest.FixtureRequest) -> dict[str, Any] | None:
    """The bus the bench uses: the options, else python-can's environment/config, else the
    default (vcan0 when it exists, else a private loopback broker per run)."""
    from aeb_hil.bus.config import BusConfig

    interface = request.config.getoption("--hil-interface")
    channel = request.config.getoption("--hil-channel")
    if interface is None and channel is None:
        return None
    config: dict[str, Any] = {}
    if interface is not None:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    if "interface" not in config:
        config["interface"] = "remote" if str(channel).startswith("ws://") else "socketcan"
    return BusConfig(config, origin="arguments")


@pytest.fixture
def hil_bus(hil_bus_config: dict[str, Any] | None) -> Iterator[can.BusABC]:
    """An open bus of the bench (vcan0 / can0 / the broker) for your own frames and asserts."""
    from aeb_hil.bus.broker import default_bus_session
    from aeb_hil.bus.config import open_bus

    with default_bus_session(hil_bus_config) as config, open_bus(config) as bus:
        yield bus


@pytest.fixture
def hil_plant(
    request: pytest.FixtureRequest, hil_bus_config: dict[str, Any] | None
) -> Callable[..., dict[str, Any]]:
    """Run the plant (and the DUT given by the options) for one scenario: ``hil_plant(scenario)``
    returns the result record. The plant process is stopped when the run ends or fails."""
    from aeb_hil.hil_runner.sim import run

    dut_cmd = request.config.getoption("--hil-dut-cmd")
    external = bool(dut_cmd) or bool(request.config.getoption("--hil-dut-on-bus"))
    timeout = float(request.config.getoption("--hil-start-timeout"))

    def _run(scenario: Scenario) -> dict[str, Any]:
        return run(
            scenario,
            bus_config=hil_bus_config,
            dut_cmd=dut_cmd,
            dut_external=external,
            start_timeout_s=timeout,
        ).record

    return _run


@pytest.fixture
def run_scenario(
    request: pytest.FixtureRequest, hil_plant: Callable[[Scenario], dict[str, Any]]
) -> Callable[..., dict[str, Any]]:
    """``run_scenario(system=..., field=..., ego_kph=..., target_kph=..., mu=..., ...)`` runs one
    closed-loop scenario (keys of :class:`hil_runner.scenario.Scenario`) and returns the result
    JSON as a dict: ``verdict`` (PASS / FAIL / INVALID), ``verdict_reason``, ``dut_faults``,
    collision, impact_speed_kph, min_gap_m, brake_start_distance_m, ... (docs/dut-contract.md)."""
    mode = request.config.getoption("--hil-mode")

    def _run(**kwargs: Any) -> dict[str, Any]:
        kwargs.setdefault("mode", mode)
        return hil_plant(Scenario(**kwargs))

    return _run
