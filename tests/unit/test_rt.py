"""Issue 14: the protections of a realtime loop (aeb_hil.bus.rt) and that a run reports them."""

from __future__ import annotations

import gc
import os
import subprocess
import sys

import pytest

from aeb_hil.bus.rt import MODES, Protections, protected


def test_auto_keeps_the_collector_out_of_the_loop_and_puts_it_back() -> None:
    assert gc.isenabled()
    with protected("auto") as p:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
        assert p == Protections("default", None, "frozen, off in the loop")
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_off_changes_nothing() -> None:
    with protected("off") as p:
        assert gc.isenabled()
        assert p.as_dict() == {"scheduler": "default", "cpu": None, "gc": "on"}


def test_the_collector_is_back_after_the_loop_raises() -> None:
    with pytest.raises(RuntimeError), protected("auto"):
        raise RuntimeError("the loop failed")
    assert gc.isenabled()


@pytest.mark.parametrize(
    ("mode", "cpu", "message"), [("fast", None, "--rt"), ("off", 10**6, "--cpu")]
)
def test_bad_settings_are_refused_by_name(mode: str, cpu: int | None, message: str) -> None:
    with pytest.raises(ValueError, match=message), protected(mode, cpu=cpu):
        pass


def test_pinning_to_one_of_this_process_cpus_is_reported() -> None:
    cpu = min(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    try:
        with protected("off", cpu=cpu) as p:
            assert p.cpu == cpu and os.sched_getaffinity(0) == {cpu}
    finally:
        os.sched_setaffinity(0, before)


def test_fifo_takes_the_strongest_policy_permitted() -> None:
    """In a child process (SCHED_FIFO would stay with the test process): root gets SCHED_FIFO,
    anyone else a nice level or the default, and each is named as it is."""
    code = (
        "import os; from aeb_hil.bus.rt import protected\n"
        "with protected('fifo') as p:\n"
        "    policy = os.sched_getscheduler(0)\n"
        "print(p.scheduler, policy == os.SCHED_FIFO)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=30
    ).stdout.split()
    scheduler, is_fifo = " ".join(out[:-1]), out[-1] == "True"
    assert is_fifo == scheduler.startswith("SCHED_FIFO"), out
    assert scheduler.startswith(("SCHED_FIFO", "nice", "default"))
    if os.geteuid() == 0:
        assert is_fifo


def test_the_modes_are_the_clis_choices() -> None:
    from aeb_hil.hil_runner.cli import main

    assert set(MODES) == {"auto", "fifo", "off"}
    with pytest.raises(SystemExit) as exc:
        main(["run", "--rt", "always"])
    assert exc.value.code == 2


def test_ecu_send_latency_line_percentiles() -> None:
    from aeb_hil.ecu_emulator.cli import send_latency_line

    ms = 1_000_000
    line = send_latency_line([ms // 10] * 98 + [2 * ms, 3 * ms])
    assert line == (
        "aeb-ecu: tick deadline -> AEB_BrakeRequest sent ms: p50 0.100 p99 2.000 max 3.000, "
        "100 ticks"
    )
    assert send_latency_line([]) == "aeb-ecu: no ticks"
    assert send_latency_line([ms], [ms // 2]).endswith("(of it the wake-up: p50 0.500 p99 0.500)")
