"""Shared fixtures: a fresh codec, a pair of virtual buses, and a check that nothing is left open.

The autouse check fails a test (in its teardown) that leaves a python-can bus open, a non-daemon
thread running or a bus broker process alive. Buses are tracked by wrapping ``can.BusABC.__init__``
once per session; the buses created during a test are held until its end, so a bus dropped
without ``shutdown()`` cannot hide from the check by being garbage-collected. A test that must
leave something running can opt out with ``@pytest.mark.no_leak_check``.
"""

from __future__ import annotations

import functools
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

import can
import pytest

from aeb_hil.dbc.codec import Codec

pytest_plugins = ["pytester"]

THREAD_GRACE_S = 2.0  # a thread that is just finishing (e.g. a joined notifier) may take a moment

_created: list[can.BusABC] = []  # buses created during the current test (strong refs)
_tracking = False


def _install_bus_tracking() -> None:
    global _tracking
    if _tracking:
        return
    original = can.BusABC.__init__

    @functools.wraps(original)
    def tracked_init(self: can.BusABC, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        _created.append(self)

    can.BusABC.__init__ = tracked_init  # type: ignore[method-assign]
    _tracking = True


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "no_leak_check: do not check for buses/threads/brokers left open by this test"
    )
    _install_bus_tracking()


@pytest.fixture
def codec() -> Codec:
    """A fresh codec of vehicle.dbc and hil.dbc (its own counters and receive state)."""
    return Codec()


@pytest.fixture
def virtual_bus_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """Two python-can ``virtual`` buses on a channel of their own; shut down afterwards."""
    channel = f"test-{uuid.uuid4().hex}"
    first = can.Bus(interface="virtual", channel=channel)
    second = can.Bus(interface="virtual", channel=channel)
    try:
        yield first, second
    finally:
        first.shutdown()
        second.shutdown()


def _is_open(bus: can.BusABC) -> bool:
    return not getattr(bus, "_is_shutdown", True)


def _new_threads(before: set[threading.Thread]) -> list[threading.Thread]:
    return [
        t
        for t in threading.enumerate()
        if t not in before and t.is_alive() and not t.daemon and t is not threading.current_thread()
    ]


@pytest.fixture(autouse=True)
def _nothing_left_open(request: pytest.FixtureRequest) -> Iterator[None]:
    threads_before = set(threading.enumerate())
    _created.clear()
    yield
    created = list(_created)
    _created.clear()
    if request.node.get_closest_marker("no_leak_check"):
        return
    problems = []
    open_buses = [bus for bus in created if _is_open(bus)]
    for bus in open_buses:
        problems.append(f"bus left open: {type(bus).__name__} {getattr(bus, 'channel_info', '')}")
        try:
            bus.shutdown()  # do not let the leak spill into later tests
        except Exception as exc:
            problems.append(f"  and its shutdown() raised {type(exc).__name__}: {exc}")
    threads = _new_threads(threads_before)
    deadline = time.monotonic() + THREAD_GRACE_S
    for thread in threads:
        thread.join(max(0.0, deadline - time.monotonic()))
    problems += [f"non-daemon thread left running: {t.name}" for t in threads if t.is_alive()]
    transport = sys.modules.get("aeb_hil.bus.broker")  # only if the test used it
    if transport is not None:
        for broker in transport.live_brokers():
            problems.append(f"bus broker left running: {broker!r}")
            broker.stop()
    if problems:
        pytest.fail("; ".join(problems), pytrace=False)
