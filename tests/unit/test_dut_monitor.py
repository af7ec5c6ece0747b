"""What the plant notices about the DUT (plant/dut_monitor.py): boundaries in integer time."""

from __future__ import annotations

import pytest

from aeb_hil.bus.clock import NS_PER_MS
from aeb_hil.dbc.codec import E2EStatus
from aeb_hil.plant.dut_monitor import HUNG_AFTER_NS, BenchMonitor, DutMonitor

MS = NS_PER_MS


def _monitor() -> DutMonitor:
    return DutMonitor(command_timeout_ns=30 * MS, start_window_ns=40 * MS)


def test_silent_at_start_after_the_start_window_only() -> None:
    m = _monitor()
    m.check(40 * MS, fresh=False)
    assert not m.faults
    m.check(41 * MS, fresh=False)
    assert [f["kind"] for f in m.as_list()] == ["silent-at-start"]


@pytest.mark.parametrize(
    ("stale_steps_ms", "kinds"),
    [
        ((), []),
        ((60,), ["timeout"]),
        ((60, 60 + HUNG_AFTER_NS // MS - 1), ["timeout"]),
        ((60, 60 + HUNG_AFTER_NS // MS), ["hung", "timeout"]),
    ],
)
def test_timeout_then_hung(stale_steps_ms: tuple[int, ...], kinds: list[str]) -> None:
    m = _monitor()
    m.on_command(10 * MS)
    m.check(20 * MS, fresh=True)
    for t in stale_steps_ms:
        m.check(t * MS, fresh=False)
    assert sorted(f["kind"] for f in m.as_list()) == kinds
    if stale_steps_ms:
        timeout = next(f for f in m.as_list() if f["kind"] == "timeout")
        assert timeout["t_s"] == pytest.approx(0.060)


def test_each_kind_once_with_a_count_and_fresh_again_resets_the_silence() -> None:
    m = _monitor()
    m.on_command(10 * MS)
    for t in (50, 100):
        m.check(t * MS, fresh=False)
        m.check((t + 10) * MS, fresh=True)
    m.on_frame("AEB_BrakeRequest", E2EStatus.BAD_CRC, 70 * MS)
    m.on_frame("AEB_BrakeRequest", E2EStatus.REPEATED, 80 * MS)
    m.on_frame("AEB_Status", E2EStatus.BAD_VALUE, 90 * MS)
    m.on_frame("AEB_Status", E2EStatus.OK, 95 * MS)
    m.on_frame("AEB_Status", E2EStatus.OK_SOME_LOST, 96 * MS)  # a lost frame is not a fault
    faults = {f["kind"]: f for f in m.as_list()}
    assert set(faults) == {"timeout", "e2e", "range"}
    assert faults["timeout"]["count"] == 2 and faults["e2e"]["count"] == 2
    assert "bad CRC" in faults["e2e"]["detail"] and faults["e2e"]["t_s"] == pytest.approx(0.07)
    assert "hung" not in faults


def test_bench_reasons_are_listed_once_with_counts() -> None:
    b = BenchMonitor()
    for _ in range(3):
        b.add("foreign-ESC_VehicleSpeed", "another sender of ESC_VehicleSpeed")
    b.add("second-sender", "a second sender")
    assert b.as_list() == ["another sender of ESC_VehicleSpeed (3 times)", "a second sender"]
