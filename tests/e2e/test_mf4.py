"""Issue 15, MF4 measurements: traces as ASAM MDF 4 for asammdf / CANape / CANoe, decoded with
the DBC, with the run's ground truth on the same time base."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest

from aeb_hil.bus.errors import HilError
from aeb_hil.hil_runner import cli
from aeb_hil.hil_runner.mf4 import TRUTH_CHANNELS, convert
from aeb_hil.hil_runner.trace import decode_lines, read_trace, stats_codec

asammdf = pytest.importorskip("asammdf")
RUN = ["run", "--mode", "inprocess", "--system", "type-a"]


@pytest.fixture(scope="module")
def run_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("mf4")
    files = {"log": out / "run.log", "json": out / "run.json", "mf4": out / "run.mf4"}
    assert cli.main([*RUN, "--trace", str(files["log"]), "--json", str(files["json"])]) == 0
    assert cli.main([*RUN, "--trace", str(files["mf4"])]) == 0
    return files


def test_hil_run_records_mf4_that_reads_back_frame_for_frame(run_files: dict[str, Path]) -> None:
    """Two seeded runs of the same scenario, one recorded as .log, one as .mf4: the same frames
    at the same (simulated) times; only the authenticators differ (a fresh V2X key per run)."""
    log = list(read_trace(run_files["log"]))
    mf4 = list(read_trace(run_files["mf4"]))
    assert len(mf4) == len(log) > 1000
    assert [(m.arbitration_id, round(m.timestamp, 6)) for m in mf4] == [
        (m.arbitration_id, round(m.timestamp, 6)) for m in log
    ]
    codec = stats_codec(_dbcs())
    vehicle = cantools.database.load_file(str(_dbcs()[0]))
    auth = {vehicle.get_message_by_name(n).frame_id for n in ("V2X_RemoteAuth", "V2X_MapAuth")}
    plain_mf4 = [m for m in mf4 if m.arbitration_id not in auth]
    plain_log = [m for m in log if m.arbitration_id not in auth]
    assert [bytes(m.data) for m in plain_mf4] == [bytes(m.data) for m in plain_log]
    fresh = stats_codec(_dbcs())  # the E2E check keeps counters: one codec per sequence
    assert list(decode_lines(plain_mf4[:50], codec)) == list(decode_lines(plain_log[:50], fresh))
    with asammdf.MDF(run_files["mf4"]) as mdf:  # simulated time: the file starts at 0 s
        assert mdf.header.start_time.timestamp() == 0.0


def test_convert_decodes_with_units_and_adds_the_truth_on_the_same_time_base(
    run_files: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "decoded.mf4"
    summary = convert(run_files["log"], out, decode=True, truth=run_files["json"], dbcs=_dbcs())
    assert summary["truth_channels"] == len(TRUTH_CHANNELS) and summary["channels"] > 100
    series = json.loads(run_files["json"].read_text())["series"]
    with asammdf.MDF(out) as mdf:
        speed = mdf.get("ESC_VehicleSpeed.VehicleSpeed")
        assert speed.unit == "m/s"
        state = mdf.get("AEB_BrakeRequest.AebState", raw=True)
        assert set(np.unique(state.samples)) <= {0, 1, 2, 3, 4, 5}
        truth = mdf.get("Truth.ego_speed")
        assert truth.unit == "m/s"
        assert np.array_equal(truth.timestamps, np.asarray(series["t_s"]))
        assert np.allclose(truth.samples, series["ego_speed_mps"])
        # the same time base: the ESC's speed frame at a truth time is the truth's speed
        # (to the ESC's measurement error and the 10 ms frame period)
        at = np.clip(np.searchsorted(speed.timestamps, truth.timestamps), 0, speed.samples.size - 1)
        assert float(np.median(np.abs(speed.samples[at] - truth.samples))) < 0.1
        request = mdf.get("AEB_BrakeRequest.DecelRequest")
        assert request.unit == "m/s^2" and float(request.samples.max()) > 5.0
    assert len(list(read_trace(out))) == summary["frames"]  # the frames are in the file too


def test_the_cli_converts_and_refuses_bad_requests(
    run_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "raw.mf4"
    assert cli.main(["trace", "convert", str(run_files["log"]), str(out)]) == 0
    assert "frames" in capsys.readouterr().out
    assert len(list(read_trace(out))) == len(list(read_trace(run_files["log"])))
    for argv, text in (
        (["trace", "convert", str(run_files["log"]), str(tmp_path / "x.txt")], ".mf4 file"),
        (["trace", "convert", str(run_files["log"]), str(out), "--truth", "r.json"], "--decode"),
        (["trace", "convert", str(run_files["log"]), str(run_files["log"])], "also an input"),
    ):
        assert cli.main(argv) == 1
        assert text in capsys.readouterr().err


def test_without_asammdf_an_mf4_path_is_one_clear_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "asammdf", None)  # import asammdf now raises ImportError
    with pytest.raises(HilError, match=r"pip install 'aeb-hil\[mf4\]'"):
        convert(tmp_path / "in.log", tmp_path / "out.mf4")


def _dbcs() -> list[Path]:
    from aeb_hil.dbc.codec import DEFAULT_DBCS

    return [Path(p) for p in DEFAULT_DBCS]


def test_a_lockstep_run_records_mf4_from_its_plant_process(tmp_path: Path) -> None:
    """In lockstep the plant process writes the trace; the runner starts the other nodes
    without python-can's MF4 backend (aeb_hil.bus.lean), so it must start this plant with it."""
    path = tmp_path / "lockstep.mf4"
    args = ["run", "--mode", "lockstep", "--system", "radar", "--ego-kph", "30", "--target-kph"]
    assert cli.main([*args, "30", "--trace", str(path)]) == 0
    frames = list(read_trace(path))
    assert len(frames) > 1000
    assert frames[0].timestamp < 0.1  # on the run's simulated time
