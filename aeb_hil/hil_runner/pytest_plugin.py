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
loopback broker), ``--hil-start-timeout``, ``--hil-process-per-run``.

Lockstep runs of our own ECU emulator share one plant and one ECU process across the whole test
session (:class:`aeb_hil.hil_runner.persistent.LockstepSession`: every run still starts from
fresh nodes, its own RunId and V2X key), which saves about 1 s of process start per run;
``--hil-process-per-run`` starts them for every run. A DUT of yours (``--hil-dut-cmd``) is
started per run.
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
    group.addoption(
        "--hil-process-per-run",
        action="store_true",
        help="lockstep with our ECU: start the plant and the ECU for every run (default: one "
        "plant and one ECU process for the session, reset between runs)",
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


class _LazySession:
    """The session's persistent lockstep nodes, started at the first lockstep run."""

    def __init__(self, bus_config: dict[str, Any] | None, start_timeout_s: float) -> None:
        self.bus_config = bus_config
        self.start_timeout_s = start_timeout_s
        self.session: Any = None

    def run(self, scenario: Scenario) -> dict[str, Any]:
        if self.session is None:
            from aeb_hil.hil_runner.persistent import LockstepSession

            session = LockstepSession(
                bus_config=self.bus_config, start_timeout_s=self.start_timeout_s
            )
            self.session = session.__enter__()
        return dict(self.session.run(scenario).record)

    def close(self) -> None:
        if self.session is not None:
            self.session.__exit__(None, None, None)
            self.session = None


@pytest.fixture(scope="session")
def hil_lockstep_session(
    request: pytest.FixtureRequest, hil_bus_config: dict[str, Any] | None
) -> Iterator[_LazySession]:
    """Lockstep nodes (our plant and ECU) shared by the session's runs; stopped at its end."""
    lazy = _LazySession(hil_bus_config, float(request.config.getoption("--hil-start-timeout")))
    try:
        yield lazy
    finally:
        lazy.close()


@pytest.fixture
def hil_plant(
    request: pytest.FixtureRequest,
    hil_bus_config: dict[str, Any] | None,
    hil_lockstep_session: _LazySession,
) -> Callable[..., dict[str, Any]]:
    """Run the plant (and the DUT given by the options) for one scenario: ``hil_plant(scenario)``
    returns the result record. The plant process is stopped when the run ends or fails (or, in
    lockstep with our ECU, at the end of the session)."""
    from aeb_hil.hil_runner.sim import run

    dut_cmd = request.config.getoption("--hil-dut-cmd")
    external = bool(dut_cmd) or bool(request.config.getoption("--hil-dut-on-bus"))
    timeout = float(request.config.getoption("--hil-start-timeout"))
    reuse = not external and not request.config.getoption("--hil-process-per-run")

    def _run(scenario: Scenario) -> dict[str, Any]:
        if reuse and scenario.mode == "lockstep":
            return hil_lockstep_session.run(scenario)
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
