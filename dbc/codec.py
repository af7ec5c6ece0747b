"""The one codec of the bus contract: DBC lookup by name, strict encoding, E2E protection.

Every node (plant, ECU, runner, trace tools) goes through :class:`Codec`: messages are looked up by
name, periods come from ``GenMsgCycleTime``, signals are encoded with ``strict=True``, and frames
whose message carries the ``E2EProtected`` attribute get an alive counter and a CRC-8 SAE J1850
checksum (AUTOSAR E2E profile 1/2 style) on transmit, checked on receive.

Checksum: ``Crc_CalculateCRC8`` of AUTOSAR (polynomial 0x1D, initial value 0xFF, final XOR 0xFF)
over the data ID (the 11-bit frame ID as two bytes, little endian) followed by payload bytes
1..7. The data ID makes a frame that turns up under another ID fail its check.
Counter: 4 bits, +1 modulo 16 per transmission of that message. On receive (per frame ID):
delta 1 is ``OK``, 2..``max_counter_delta`` is ``OK_SOME_LOST``, 0 is ``REPEATED`` (not fresh),
anything else ``WRONG_SEQUENCE`` (not fresh; the next frame in sequence is fresh again).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import can
import cantools
import cantools.database

DBC_DIR = Path(__file__).resolve().parent
VEHICLE_DBC = DBC_DIR / "vehicle.dbc"
HIL_DBC = DBC_DIR / "hil.dbc"
DEFAULT_DBCS = (VEHICLE_DBC, HIL_DBC)

CHECKSUM_SIGNAL = "Checksum"
COUNTER_SIGNAL = "AliveCounter"
COUNTER_MODULO = 16
BITRATE_BPS = 500_000


class DbcError(Exception):
    """A DBC file that cannot be loaded, or a message/signal/value it does not allow."""


class UnknownMessageError(DbcError, KeyError):
    """A message name that no loaded DBC defines."""

    def __str__(self) -> str:  # KeyError would add quotes around the text
        return str(self.args[0])


class E2EStatus(Enum):
    """Receive-side end-to-end status of one frame."""

    OK = "ok"
    INITIAL = "initial"  # first frame of this ID since reset: accepted
    OK_SOME_LOST = "ok-some-lost"  # counter jumped by 2..max_delta: accepted, gap counted
    REPEATED = "repeated"  # same counter again: not fresh
    WRONG_SEQUENCE = "wrong-sequence"  # counter jump too large: not fresh
    BAD_CRC = "bad-crc"
    BAD_LENGTH = "bad-length"  # DLC differs from the DBC
    BAD_VALUE = "bad-value"  # decodes outside the DBC's min/max
    NOT_PROTECTED = "none"  # message has no E2E protection

    @property
    def fresh(self) -> bool:
        """Whether the frame's values may be used as new data."""
        return self in _FRESH


_FRESH = frozenset(
    {E2EStatus.OK, E2EStatus.INITIAL, E2EStatus.OK_SOME_LOST, E2EStatus.NOT_PROTECTED}
)


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: Iterable[int], initial: int = 0xFF, final_xor: int = 0xFF) -> int:
    """CRC-8 SAE J1850 (AUTOSAR ``Crc_CalculateCRC8``); ``b"123456789"`` gives 0x4B."""
    crc = initial
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ final_xor


def e2e_checksum(frame_id: int, payload: bytes | bytearray) -> int:
    """Checksum of an E2E frame: CRC over the data ID (frame ID, LE) and bytes 1..7."""
    crc = _CRC8_TABLE[0xFF ^ (frame_id & 0xFF)]
    crc = _CRC8_TABLE[crc ^ ((frame_id >> 8) & 0xFF)]
    for byte in payload[1:]:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ 0xFF


@dataclass(frozen=True, slots=True)
class Frame:
    """A received frame, decoded: message name, physical signal values and E2E status."""

    name: str
    frame_id: int
    signals: Mapping[str, Any]
    e2e: E2EStatus
    timestamp: float
    counter_gap: int = 0  # frames lost before this one, by the alive counter

    @property
    def fresh(self) -> bool:
        return self.e2e.fresh


def load_database(path: str | Path, strict: bool = True) -> cantools.database.Database:
    """Load one DBC, turning every parse problem into a one-line :class:`DbcError`."""
    path = Path(path)
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=strict)
    except FileNotFoundError:
        raise DbcError(f"{path}: no such DBC file") from None
    except Exception as exc:  # cantools raises several unrelated types on bad input
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DbcError(f"{path}: cannot load DBC: {text}") from None
    if not isinstance(db, cantools.database.Database):
        raise DbcError(f"{path}: not a CAN database")
    return db


class Codec:
    """Encode/decode frames of one or more DBCs by message name, with E2E counters and checksums.

    One instance per node: it holds the transmit counter of every message the node sends and the
    receive state (last counter) of every protected frame ID it receives.
    """

    def __init__(
        self,
        dbc_paths: Iterable[str | Path] = DEFAULT_DBCS,
        *,
        strict: bool = True,
        max_counter_delta: int = 3,
    ) -> None:
        self.paths = tuple(Path(p) for p in dbc_paths)
        self.max_counter_delta = max_counter_delta
        self._by_name: dict[str, cantools.database.Message] = {}
        self._by_id: dict[int, cantools.database.Message] = {}
        self._origin: dict[str, Path] = {}
        for path in self.paths:
            for msg in load_database(path, strict=strict).messages:
                if msg.name in self._by_name or msg.frame_id in self._by_id:
                    raise DbcError(f"{path}: message {msg.name} (id {msg.frame_id}) defined twice")
                self._by_name[msg.name] = msg
                self._by_id[msg.frame_id] = msg
                self._origin[msg.name] = path
        self._protected = frozenset(
            msg.frame_id for msg in self._by_name.values() if _is_protected(msg)
        )
        self._limits: dict[str, Mapping[str, tuple[float, float]]] = {}
        self._tx_counter: dict[int, int] = {}
        self._rx_counter: dict[int, int] = {}
        self.rx_rejected: Counter[str] = Counter()  # reason -> count
        self.rx_counter_gaps = 0

    # --- lookup ---------------------------------------------------------------------------
    @property
    def messages(self) -> tuple[cantools.database.Message, ...]:
        return tuple(self._by_name.values())

    def message(self, name: str) -> cantools.database.Message:
        try:
            return self._by_name[name]
        except KeyError:
            files = ", ".join(p.name for p in self.paths)
            raise UnknownMessageError(f"unknown message '{name}' (not in {files})") from None

    def message_by_id(self, frame_id: int) -> cantools.database.Message | None:
        return self._by_id.get(frame_id)

    def frame_id(self, name: str) -> int:
        return int(self.message(name).frame_id)

    def cycle_time_s(self, name: str) -> float | None:
        """The message's ``GenMsgCycleTime`` in seconds (None for event messages)."""
        cycle_ms = self.message(name).cycle_time
        return cycle_ms / 1000.0 if cycle_ms else None

    def is_protected(self, name: str) -> bool:
        return self.message(name).frame_id in self._protected

    def dbc_of(self, name: str) -> Path:
        self.message(name)
        return self._origin[name]

    # --- transmit -------------------------------------------------------------------------
    def limits(self, name: str) -> Mapping[str, tuple[float, float]]:
        """``{signal: (minimum, maximum)}`` of a message, from the DBC."""
        cached = self._limits.get(name)
        if cached is None:
            cached = {
                s.name: (float(s.minimum), float(s.maximum))
                for s in self.message(name).signals
                if s.minimum is not None and s.maximum is not None
            }
            self._limits[name] = cached
        return cached

    def encode(
        self,
        name: str,
        signals: Mapping[str, Any],
        *,
        timestamp: float = 0.0,
        saturate: bool = False,
    ) -> can.Message:
        """Encode ``signals`` (physical values) as a frame; E2E fields are filled in here.

        ``saturate`` clips values to the DBC's min/max first, as a sensor saturates at the
        end of its output range; without it a value out of range raises :class:`DbcError`.
        """
        msg = self.message(name)
        values = dict(signals)
        if saturate:
            for sig, (lo, hi) in self.limits(name).items():
                value = values.get(sig)
                if value is not None:
                    values[sig] = lo if value < lo else hi if value > hi else value
        protected = msg.frame_id in self._protected
        if protected:
            counter = self._tx_counter.get(msg.frame_id, -1) + 1
            counter %= COUNTER_MODULO
            self._tx_counter[msg.frame_id] = counter
            values[COUNTER_SIGNAL] = counter
            values[CHECKSUM_SIGNAL] = 0
        try:
            data = bytearray(msg.encode(values, scaling=True, padding=False, strict=True))
        except Exception as exc:
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DbcError(f"cannot encode {name}: {text}") from None
        if protected:
            data[0] = e2e_checksum(msg.frame_id, data)
        return can.Message(
            arbitration_id=msg.frame_id,
            is_extended_id=False,
            data=data,
            timestamp=timestamp,
        )

    # --- receive --------------------------------------------------------------------------
    def decode(self, frame: can.Message, *, choices: bool = False) -> Frame | None:
        """Decode a received frame and check its E2E protection.

        Returns None for frames of IDs that no DBC knows (counted as ``unknown-id``), and for
        error/remote frames. A frame that fails a check is returned with its status and no
        signals, and counted in :attr:`rx_rejected` under the status value.
        """
        if frame.is_error_frame or frame.is_remote_frame:
            self.rx_rejected["error-frame" if frame.is_error_frame else "remote-frame"] += 1
            return None
        msg = self._by_id.get(frame.arbitration_id) if not frame.is_extended_id else None
        if msg is None:
            self.rx_rejected["unknown-id"] += 1
            return None
        data = bytes(frame.data)
        if len(data) != msg.length:
            return self._reject(msg, E2EStatus.BAD_LENGTH, frame.timestamp)
        status = E2EStatus.NOT_PROTECTED
        gap = 0
        if msg.frame_id in self._protected:
            if data[0] != e2e_checksum(msg.frame_id, data):
                return self._reject(msg, E2EStatus.BAD_CRC, frame.timestamp)
            status, gap = self._check_counter(msg.frame_id, data[1] & 0x0F)
            if not status.fresh:
                return self._reject(msg, status, frame.timestamp)
        try:
            values = msg.decode(data, decode_choices=choices, scaling=True)
        except Exception:
            return self._reject(msg, E2EStatus.BAD_VALUE, frame.timestamp)
        if not _within_limits(msg, values):
            return self._reject(msg, E2EStatus.BAD_VALUE, frame.timestamp)
        return Frame(msg.name, msg.frame_id, values, status, frame.timestamp, gap)

    def _check_counter(self, frame_id: int, counter: int) -> tuple[E2EStatus, int]:
        last = self._rx_counter.get(frame_id)
        self._rx_counter[frame_id] = counter
        if last is None:
            return E2EStatus.INITIAL, 0
        delta = (counter - last) % COUNTER_MODULO
        if delta == 1:
            return E2EStatus.OK, 0
        if delta == 0:
            self._rx_counter[frame_id] = last
            return E2EStatus.REPEATED, 0
        if delta <= self.max_counter_delta:
            self.rx_counter_gaps += delta - 1
            return E2EStatus.OK_SOME_LOST, delta - 1
        return E2EStatus.WRONG_SEQUENCE, 0

    def _reject(self, msg: cantools.database.Message, status: E2EStatus, ts: float) -> Frame:
        self.rx_rejected[status.value] += 1
        return Frame(msg.name, msg.frame_id, {}, status, ts)

    def reset_rx(self) -> None:
        """Forget receive counters (the next frame of each ID is INITIAL again)."""
        self._rx_counter.clear()


def _is_protected(msg: cantools.database.Message) -> bool:
    names = {s.name for s in msg.signals}
    attr = None
    if msg.dbc is not None and "E2EProtected" in msg.dbc.attributes:
        attr = msg.dbc.attributes["E2EProtected"].value
    protected = attr in (1, "Yes")
    if protected and not {CHECKSUM_SIGNAL, COUNTER_SIGNAL} <= names:
        raise DbcError(f"{msg.name}: E2EProtected but lacks {CHECKSUM_SIGNAL}/{COUNTER_SIGNAL}")
    return protected


def _within_limits(msg: cantools.database.Message, values: Mapping[str, Any]) -> bool:
    for sig in msg.signals:
        value = values.get(sig.name)
        if not isinstance(value, int | float):
            continue
        # half a step of tolerance: a raw value that rounds onto the limit is in range
        tol = abs(sig.scale) / 2
        if sig.minimum is not None and value < sig.minimum - tol:
            return False
        if sig.maximum is not None and value > sig.maximum + tol:
            return False
    return True
