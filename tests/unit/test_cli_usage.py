"""Issue 15.1/15.2: usage errors are one line in the CLI's terms, every option says what it
is and its default, and no output path is found wrong after the work (or overwrites an input)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from aeb_hil.hil_runner import cli, commands


def _main(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:  # argparse exits for usage errors and --help
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "argv",
    [
        ("run", "--system", "foo"),
        ("run", "--ego-kph", "fast"),
        ("sweep",),  # --json is required
        ("report",),
        ("nonsense",),
        ("run", "--no-such-option"),
    ],
)
def test_a_usage_error_is_one_line_that_points_to_help(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...]
) -> None:
    code, out, err = _main(capsys, *argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: hil") and "--help" in lines[0]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (("--ego-kph", "-5"), "error: --ego-kph: -5.0 is out of range (0-200 km/h)"),
        (("--mu", "3"), "error: --mu: 3.0 is outside (0, 1.5]"),
        (("--loss", "2"), "error: --loss: 2.0 is outside [0, 1]"),
        (("--lead-s", "1"), "error: --lead-s: 1.0 is out of range (>= 4.0 s)"),
    ],
)
def test_bad_values_are_named_as_on_the_command_line(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], expected: str
) -> None:
    code, _, err = _main(capsys, "run", "--mode", "inprocess", *argv)
    assert code == 1 and err.strip() == expected


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("command", ["run", "sweep", "report"])
def test_every_option_has_help(command: str) -> None:
    parser = _subparsers()[command]
    missing = [a.dest for a in parser._actions if not a.help]
    assert missing == []


def test_help_shows_defaults_and_units(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _main(capsys, "run", "--help")
    assert code == 0
    assert "ego speed, km/h (default: 60.0)" in " ".join(out.split())
    assert "(default: 0.0)" in out  # zero defaults are shown too (--loss)
    assert "canalystii" not in out.split("options:")[0]  # the interface list left the usage


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a run or sweep starts: the output check must come first."""

    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("work started before the outputs were checked")

    monkeypatch.setattr("aeb_hil.hil_runner.sim.run", forbidden)
    monkeypatch.setattr(commands, "sweep", forbidden)


@pytest.mark.parametrize("option", ["--json", "--plot", "--trace"])
def test_run_outputs_are_checked_before_the_run(
    capsys: pytest.CaptureFixture[str], no_work: None, tmp_path: Path, option: str
) -> None:
    bad = tmp_path / "missing-dir" / ("out.log" if option == "--trace" else "out.json")
    code, _, err = _main(capsys, "run", "--mode", "inprocess", option, str(bad))
    assert code == 1 and "does not exist" in err


def test_sweep_outputs_are_checked_before_the_sweep(
    capsys: pytest.CaptureFixture[str], no_work: None, tmp_path: Path
) -> None:
    code, _, err = _main(capsys, "sweep", "--json", str(tmp_path))  # a directory
    assert code == 1 and "is a directory" in err


def test_report_never_overwrites_its_input(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    result = tmp_path / "a.json"
    result.write_text(json.dumps({"verdict": "PASS"}))
    before = result.read_text()
    code, _, err = _main(capsys, "report", str(result), "-o", str(result))
    assert code == 1 and "is also an input" in err
    assert result.read_text() == before


@pytest.mark.parametrize(
    ("channel", "shown"),
    [
        ("ws://127.0.0.1:36263/z832Crhn3r_secret", "ws://127.0.0.1:36263/<token>"),
        ("vcan0", "vcan0"),
    ],
)
def test_the_result_names_the_bus_without_its_token(channel: str, shown: str) -> None:
    """The verdict line, the JSON and the report showed the broker URL with its token."""
    from aeb_hil.hil_runner.processes import _without_token

    assert _without_token(channel) == shown
