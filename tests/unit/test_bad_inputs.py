"""Issue 13.6: bad files and absurd numbers get one ``error:`` line and a non-zero exit, never a
silent wrong answer or a traceback; a killed runner's leftovers are cleaned up."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from aeb_hil.dbc.codec import VEHICLE_DBC, Codec, DbcError, load_database
from aeb_hil.hil_runner.cli import main
from aeb_hil.hil_runner.processes import OWNER_FILE, RUN_DIR_PREFIX, remove_stale_run_dirs
from aeb_hil.hil_runner.scenario import Scenario


@pytest.mark.parametrize("keep", [0.05, 0.3, 0.6, 0.95])
def test_a_dbc_cut_short_is_refused(tmp_path: Path, keep: float) -> None:
    text = VEHICLE_DBC.read_text()
    cut = tmp_path / "cut.dbc"
    cut.write_text(text[: int(len(text) * keep)])
    with pytest.raises(DbcError, match=r"truncated or malformed|no messages|cannot load"):
        load_database(cut)


def test_hil_busload_of_a_truncated_dbc_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut.dbc"
    cut.write_text(VEHICLE_DBC.read_text()[:3000])
    assert main(["busload", "--dbc", str(cut)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "truncated" in err


def test_the_benchs_codec_refuses_dbcs_that_are_not_the_contract(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import aeb_hil.dbc.codec as codec_module

    partial = tmp_path / "vehicle.dbc"
    text = VEHICLE_DBC.read_text()
    partial.write_text(text[: text.index("BO_ 192 ")] + "\n")  # only the AEB_* messages
    Codec([partial])  # as a user's own DBC it is a DBC
    # as the bench's contract DBC it is refused
    monkeypatch.setattr(codec_module, "DEFAULT_DBCS", (partial,))
    with pytest.raises(DbcError, match="lack"):
        Codec((partial,))


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({"collision": "no"}, "collision is 'no'"),
        ({"aeb_activated": 1}, "aeb_activated is 1"),
        ({"impact_speed_kph": "fast"}, "impact_speed_kph is not a number"),
    ],
)
def test_hil_report_refuses_a_result_of_the_wrong_types(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], record: dict, message: str
) -> None:
    base = {
        "system": "radar",
        "field": "open",
        "mu": 0.85,
        "ego_kph": 30,
        "target_kph": 30,
        "collision": False,
        "impact_speed_kph": 0.0,
        "min_gap_m": 3.0,
        "aeb_activated": True,
    }
    path = tmp_path / "run.json"
    path.write_text(json.dumps({**base, **record}))
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err, err


def test_hil_report_refuses_deeply_nested_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 1
    assert "nested too deeply" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "0"])
def test_absurd_start_timeouts_are_usage_errors(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--start-timeout", value])
    assert exc.value.code == 2
    assert "--start-timeout" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [-1, 1 << 63, 10**23])
def test_absurd_seeds_are_refused(seed: int) -> None:
    with pytest.raises(ValueError, match="seed"):
        Scenario(seed=seed)


def test_a_killed_runners_run_directories_are_removed_by_the_next_run(tmp_path: Path) -> None:
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f"{RUN_DIR_PREFIX}stale"
    stale.mkdir()
    (stale / OWNER_FILE).write_text(f"{dead.pid}\n")
    (stale / "truth.npz").write_bytes(b"x")
    alive = tmp_path / f"{RUN_DIR_PREFIX}alive"
    alive.mkdir()
    (alive / OWNER_FILE).write_text(f"{os.getpid()}\n")
    assert remove_stale_run_dirs(tmp_path) == [stale]
    assert not stale.exists() and alive.exists()
