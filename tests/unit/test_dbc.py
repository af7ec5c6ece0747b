"""The bus contract: both DBCs load strictly (cantools) and in canmatrix, E2E works, enums agree."""

from __future__ import annotations

import enum
from pathlib import Path

import can
import canmatrix.formats
import cantools
import pytest

from aeb_hil.dbc import enums, generate
from aeb_hil.dbc.codec import (
    DEFAULT_DBCS,
    HIL_DBC,
    VEHICLE_DBC,
    Codec,
    DbcError,
    E2EStatus,
    UnknownMessageError,
    crc8_sae_j1850,
    load_database,
)


@pytest.fixture
def codec() -> Codec:
    return Codec()


@pytest.mark.parametrize("path", DEFAULT_DBCS, ids=lambda p: p.name)
def test_loads_strict_in_cantools(path: Path) -> None:
    db = cantools.database.load_file(str(path), strict=True)
    assert db.messages
    for msg in db.messages:
        assert not msg.is_extended_frame
        assert msg.frame_id < 2048
        assert msg.comment, f"{msg.name} has no comment"
        assert msg.senders, f"{msg.name} has no sender"
        for sig in msg.signals:
            assert sig.minimum is not None and sig.maximum is not None, sig.name


@pytest.mark.parametrize("path", DEFAULT_DBCS, ids=lambda p: p.name)
def test_loads_in_canmatrix(path: Path) -> None:
    dbs = canmatrix.formats.loadp(str(path))
    matrix = next(iter(dbs.values()))
    names = {frame.name for frame in matrix.frames}
    assert names == {m.name for m in load_database(path).messages}
    assert matrix.ecus


def test_vehicle_dbc_has_required_content() -> None:
    db = load_database(VEHICLE_DBC)
    names = {m.name for m in db.messages}
    for sensor in ("RadarF", "RadarL", "RadarR"):
        slots = [n for n in names if n.startswith(f"{sensor}_Obj")]
        assert len(slots) >= 2, "several objects per sensor per cycle"
    for wheel in ("FL", "FR", "RL", "RR"):
        assert f"CyberTyre_{wheel}" in names
    required = {
        "AEB_BrakeRequest",
        "AEB_Status",
        "ESC_VehicleSpeed",
        "ESC_WheelSpeeds",
        "ACU_IMU",
        "ESC_BrakePressure",
        "VCU_Pedals",
        "GNSS_Position",
        "GNSS_Motion",
        "V2X_RemotePos",
        "V2X_RemoteMotion",
        "V2X_FrictionMap",
    }
    assert required <= names
    for msg in db.messages:
        assert msg.cycle_time, f"{msg.name} lacks GenMsgCycleTime"
    assert db.buses == [] or all(b.baudrate in (None, 500000) for b in db.buses)


def test_hil_frames_are_not_on_the_vehicle_bus() -> None:
    vehicle = {m.name for m in load_database(VEHICLE_DBC).messages}
    hil = {m.name for m in load_database(HIL_DBC).messages}
    assert {"HIL_Tick", "HIL_TickDone", "HIL_RunControl"} <= hil
    assert not vehicle & hil
    assert not any(n.startswith("HIL_") for n in vehicle)


def test_committed_dbcs_match_generator() -> None:
    for name, text in generate.build().items():
        assert (VEHICLE_DBC.parent / name).read_text(encoding="ascii") == text, name


ENUM_SIGNALS = [
    (enums.AebState, "AEB_BrakeRequest", "AebState"),
    (enums.AebStage, "AEB_BrakeRequest", "AebStage"),
    (enums.ActiveSystem, "AEB_BrakeRequest", "ActiveSystem"),
    (enums.ActiveSystem, "AEB_Status", "ConfiguredSystem"),
    (enums.AebTrigger, "AEB_Status", "AebTrigger"),
    (enums.TyreStatus, "CyberTyre_FL", "Status"),
]


def _camel(name: str) -> str:
    special = {"TTC_V2X": "TtcV2X"}
    return special.get(name, "".join(part.capitalize() for part in name.split("_")))


@pytest.mark.parametrize(("enum_cls", "message", "signal"), ENUM_SIGNALS)
def test_python_enums_match_val_tables(
    enum_cls: type[enum.IntEnum], message: str, signal: str, codec: Codec
) -> None:
    choices = codec.message(message).get_signal_by_name(signal).choices
    assert choices is not None
    dbc = {int(v): str(label) for v, label in choices.items()}
    assert dbc == {int(m): _camel(m.name) for m in enum_cls}


def test_fault_flag_bits_documented_in_dbc(codec: Codec) -> None:
    comment = codec.message("AEB_Status").get_signal_by_name("FaultFlags").comment or ""
    for bit, flag in enumerate(enums.FaultFlag):
        assert flag.value == 1 << bit
        assert f"{bit} {flag.name.lower()}" in comment.lower().replace("bit ", "")


def test_crc8_sae_j1850_check_value() -> None:
    # AUTOSAR SWS CRC library: CRC8 (SAE J1850) of "123456789" is 0x4B
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(bytes([0, 0, 0, 0])) == 0x59


BRAKE = {
    "BrakeRequestActive": 1,
    "ThrottleCut": 1,
    "WarningRequest": 1,
    "DecelRequest": 6.5,
    "BrakePedalCmd": 0.42,
    "AebState": 3,
    "AebStage": 2,
    "ActiveSystem": 1,
    "ActuationMode": 0,
}


def test_e2e_round_trip_counter_and_repeat() -> None:
    tx, rx = Codec(), Codec()
    statuses = []
    for _ in range(20):
        frame = rx.decode(tx.encode("AEB_BrakeRequest", BRAKE))
        assert frame is not None
        statuses.append(frame.e2e)
        assert frame.signals["DecelRequest"] == pytest.approx(6.5)
    assert statuses[0] is E2EStatus.INITIAL
    assert set(statuses[1:]) == {E2EStatus.OK}
    msg = tx.encode("AEB_BrakeRequest", BRAKE)
    assert rx.decode(msg).e2e is E2EStatus.OK  # type: ignore[union-attr]
    replay = rx.decode(msg)
    assert replay is not None and replay.e2e is E2EStatus.REPEATED and not replay.fresh
    assert replay.signals == {}
    assert rx.rx_rejected["repeated"] == 1


def test_e2e_counter_gaps_and_wrong_sequence() -> None:
    tx, rx = Codec(), Codec()
    frames = [tx.encode("AEB_BrakeRequest", BRAKE) for _ in range(10)]
    assert rx.decode(frames[0]).e2e is E2EStatus.INITIAL  # type: ignore[union-attr]
    lost = rx.decode(frames[3])  # two lost
    assert lost is not None and lost.e2e is E2EStatus.OK_SOME_LOST and lost.counter_gap == 2
    jump = rx.decode(frames[9])  # six lost: beyond max delta
    assert jump is not None and jump.e2e is E2EStatus.WRONG_SEQUENCE and not jump.fresh


@pytest.mark.parametrize("byte", range(8))
def test_any_single_bit_flip_is_caught(byte: int) -> None:
    tx, rx = Codec(), Codec()
    msg = tx.encode("ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": 13.2})
    msg.data[byte] ^= 0x04
    frame = rx.decode(msg)
    assert frame is not None and frame.e2e is E2EStatus.BAD_CRC and not frame.fresh


def test_frame_under_another_id_fails_crc() -> None:
    tx, rx = Codec(), Codec()
    msg = tx.encode(
        "RadarF_Obj0",
        {"ObjValid": 1, "ObjId": 3, "DistLong": 20, "DistLat": -5, "VrelLong": -10, "VrelLat": 5},
    )
    moved = can.Message(
        arbitration_id=rx.frame_id("RadarF_Obj1"), data=msg.data, is_extended_id=False
    )
    assert rx.decode(moved).e2e is E2EStatus.BAD_CRC  # type: ignore[union-attr]


def test_wrong_dlc_and_unknown_id_are_counted() -> None:
    rx = Codec()
    short = can.Message(
        arbitration_id=rx.frame_id("AEB_BrakeRequest"), data=b"\x00\x01", is_extended_id=False
    )
    assert rx.decode(short).e2e is E2EStatus.BAD_LENGTH  # type: ignore[union-attr]
    assert rx.decode(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False)) is None
    assert rx.rx_rejected["bad-length"] == 1 and rx.rx_rejected["unknown-id"] == 1


def test_unprotected_message_has_no_e2e() -> None:
    tx, rx = Codec(), Codec()
    frame = rx.decode(
        tx.encode("VCU_Pedals", {"AccelPedal": 0.3, "BrakePedal": 0, "BrakeSwitch": 0})
    )
    assert frame is not None and frame.e2e is E2EStatus.NOT_PROTECTED and frame.fresh


def test_bad_input_errors_name_what_is_wrong(tmp_path: Path) -> None:
    codec = Codec()
    with pytest.raises(UnknownMessageError, match="NoSuchMessage"):
        codec.message("NoSuchMessage")
    with pytest.raises(DbcError, match="DecelRequest"):
        codec.encode("AEB_BrakeRequest", {**BRAKE, "DecelRequest": 99.0})
    broken = tmp_path / "broken.dbc"
    broken.write_text("this is not a dbc\n")
    with pytest.raises(DbcError, match=r"broken\.dbc"):
        load_database(broken)
    with pytest.raises(DbcError, match="no such DBC"):
        load_database(tmp_path / "missing.dbc")


def test_cycle_times_come_from_the_dbc(codec: Codec) -> None:
    assert codec.cycle_time_s("AEB_BrakeRequest") == pytest.approx(0.010)
    assert codec.cycle_time_s("HIL_RunControl") is None
