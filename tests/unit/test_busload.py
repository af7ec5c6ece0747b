"""Bus load of the DBC: the worst-case frame length formula and the 35 % limit of vehicle.dbc."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aeb_hil.dbc.codec import BITRATE_BPS, HIL_DBC, VEHICLE_DBC, load_database
from aeb_hil.hil_runner.busload import MAX_BUS_LOAD, dbc_load, frame_bits_worst_case
from aeb_hil.hil_runner.cli import main


def _by_fields(dlc: int) -> int:
    """Hand count of a classic 11-bit data frame, field by field (ISO 11898-1)."""
    sof, ident, rtr, ide, r0, dlc_field, crc = 1, 11, 1, 1, 1, 4, 15
    stuffable = sof + ident + rtr + ide + r0 + dlc_field + 8 * dlc + crc
    worst_stuff = (stuffable - 1) // 4  # a stuff bit after every 4 bits once the first 5 are run
    crc_delim, ack, eof, ifs = 1, 2, 7, 3
    return stuffable + worst_stuff + crc_delim + ack + eof + ifs


@pytest.mark.parametrize(
    ("dlc", "extended", "remote", "bits"),
    [
        (8, False, False, 135),  # 34 + 64 = 98 stuffable, 24 stuff bits, 10 tail, 3 IFS
        (7, False, False, 125),
        (6, False, False, 115),
        (1, False, False, 65),
        (0, False, False, 55),  # 34 stuffable, 8 stuff bits
        (8, True, False, 160),  # 29-bit ID: 54 + 64 = 118 stuffable, 29 stuff bits
        (8, False, True, 55),  # a remote frame carries no data field
    ],
)
def test_frame_bits_hand_computed(dlc: int, extended: bool, remote: bool, bits: int) -> None:
    assert frame_bits_worst_case(dlc, extended=extended, remote=remote) == bits


@pytest.mark.parametrize("dlc", range(9))
def test_frame_bits_agree_with_a_field_by_field_count(dlc: int) -> None:
    assert frame_bits_worst_case(dlc) == _by_fields(dlc)


@pytest.mark.parametrize("dlc", [-1, 9, 64])
def test_frame_bits_reject_non_classic_lengths(dlc: int) -> None:
    with pytest.raises(ValueError, match="dlc"):
        frame_bits_worst_case(dlc)


def test_vehicle_dbc_total_stays_below_the_limit() -> None:
    report = dbc_load(VEHICLE_DBC)
    assert MAX_BUS_LOAD == 0.35
    assert 0 < report.total <= MAX_BUS_LOAD
    # the total is the sum over the DBC's cyclic messages, computed here straight from cantools
    db = load_database(VEHICLE_DBC)
    expected = sum(
        frame_bits_worst_case(m.length) / (m.cycle_time / 1000) / BITRATE_BPS
        for m in db.messages
        if m.cycle_time
    )
    assert report.total == pytest.approx(expected)
    assert len(report.cyclic) == sum(1 for m in db.messages if m.cycle_time)


def test_event_messages_are_listed_but_not_counted() -> None:
    report = dbc_load(HIL_DBC)
    events = {m.name for m in report.events}
    assert "HIL_RunControl" in events
    assert all(m.load == 0 for m in report.events)
    assert report.total == pytest.approx(sum(m.load for m in report.cyclic))
    assert not events & {m.name for m in report.cyclic}


def test_cli_prints_both_files_and_writes_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "load.json"
    assert main(["busload", "--bench", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "vehicle.dbc" in text and "hil.dbc" in text
    assert "not counted" in text  # the event message note
    data = json.loads(out.read_text())
    assert [d["dbc"] for d in data] == ["vehicle.dbc", "hil.dbc"]
    assert data[0]["total"] == pytest.approx(dbc_load(VEHICLE_DBC).total)


def test_cli_fails_over_the_limit(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", "--max-load", "0.05"]) == 1
    assert "over the 5 % limit" in capsys.readouterr().out


def test_cli_missing_dbc_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["busload", "--dbc", str(tmp_path / "nope.dbc")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
