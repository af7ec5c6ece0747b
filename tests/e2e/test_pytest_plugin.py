"""The pytest plugin a user's CI loads through the pytest11 entry point."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

README_EXAMPLE = """
def test_blind_intersection(run_scenario):
    result = run_scenario(system="radar", field="open", ego_kph=30, target_kph=30)
    assert result["verdict"] == "PASS", result["verdict_reason"]
    assert result["brake_start_distance_m"] > 5
"""


def test_readme_example_passes_with_the_builtin_ecu(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user=README_EXAMPLE)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)


SHARED = """
def test_again(run_scenario):
    result = run_scenario(system="radar", field="open", ego_kph=30, target_kph=30)
    assert result["verdict"] == "PASS", result["verdict_reason"]


def test_zz_nodes(hil_lockstep_session, pytestconfig):
    session = hil_lockstep_session.session
    if pytestconfig.getoption("--hil-process-per-run"):
        assert session is None
    else:
        assert session.runs == 2 and session.processes_started == 2
"""


@pytest.mark.parametrize("per_run", [False, True])
def test_lockstep_runs_share_the_sessions_nodes(pytester: pytest.Pytester, per_run: bool) -> None:
    """Issue 14: a user's lockstep tests with our ECU start one plant and one ECU per session
    (unless --hil-process-per-run), and the runs pass as they did."""
    pytester.makepyfile(test_user=README_EXAMPLE + SHARED)
    extra = ["--hil-process-per-run"] if per_run else []
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", *extra)
    result.assert_outcomes(passed=3)


def test_readme_example_with_a_dut_command(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user=README_EXAMPLE)
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "--hil-dut-cmd", "aeb-ecu --mode lockstep --system radar"
    )
    result.assert_outcomes(passed=1)


def test_a_failing_ecu_fails_the_users_test(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_user="""
def test_brakes(run_scenario):
    result = run_scenario(system="none", field="open", ego_kph=30, target_kph=30)
    assert not result["collision"], result["impact_speed_kph"]
"""
    )
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--hil-mode", "inprocess")
    result.assert_outcomes(failed=1)


def test_a_broken_dut_fails_the_users_test(pytester: pytest.Pytester) -> None:
    """The contract ECU with a fault (a frozen alive counter once braking): never a pass."""
    ecu = Path(__file__).resolve().parents[2] / "examples" / "python_ecu" / "minimal_ecu.py"
    pytester.makepyfile(test_user=README_EXAMPLE)
    result = pytester.runpytest_subprocess(
        "-p",
        "no:cacheprovider",
        "--hil-dut-cmd",
        f"{sys.executable} {ecu} --mode lockstep --fault frozen-counter",
    )
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*DUT fault e2e*"])


def test_the_plugin_is_registered_by_entry_point(pytestconfig: pytest.Config) -> None:
    assert pytestconfig.pluginmanager.has_plugin("aeb_hil")
    assert pytestconfig.getoption("--hil-mode") == "lockstep"
