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

import functools
import math
import re
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import can
import cantools
import cantools.database

from aeb_hil.dbc.enums import HIL_MESSAGES, VEHICLE_MESSAGES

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


@dataclass(frozen=True, slots=True)
class _SignalLayout:
    name: str
    start: int
    length: int
    mask: int
    signed: bool
    conversion: Any  # the signal's own cantools conversion: same rounding and scaling
    identity: bool  # scale 1, offset 0, integer raw: raw value is the physical value
    minimum: float
    maximum: float
    tolerance: float  # half a raw step


@dataclass(frozen=True, slots=True)
class _Meta:
    name: str
    frame_id: int
    length: int
    protected: bool
    layout: _Layout | None
    message: Any  # cantools Message


class _Layout:
    """A message's signals precompiled from the DBC for fast packing (Intel byte order).

    Encoding and decoding give byte-for-byte what cantools gives (tests/property/test_codec.py)
    with the same strict range checks, at a fraction of the cost per frame.
    """

    __slots__ = ("length", "signals")

    def __init__(self, msg: cantools.database.Message) -> None:
        self.length = int(msg.length)
        self.signals = tuple(
            _SignalLayout(
                s.name,
                int(s.start),
                int(s.length),
                (1 << int(s.length)) - 1,
                bool(s.is_signed),
                s.conversion,
                s.scale == 1 and s.offset == 0 and not s.is_float and not s.choices,
                float(s.minimum) if s.minimum is not None else -math.inf,
                float(s.maximum) if s.maximum is not None else math.inf,
                abs(float(s.scale)) / 2,
            )
            for s in msg.signals
        )

    @staticmethod
    def supports(msg: cantools.database.Message) -> bool:
        return not msg.is_multiplexed() and all(
            s.byte_order == "little_endian" and not s.is_float for s in msg.signals
        )

    def encode(self, name: str, values: Mapping[str, Any]) -> bytearray:
        word = 0
        for sig in self.signals:
            try:
                value = values[sig.name]
            except KeyError:
                raise DbcError(f"cannot encode {name}: signal {sig.name} missing") from None
            if isinstance(value, str):
                raw = sig.conversion.choice_to_number(value)
            else:
                if not sig.minimum <= value <= sig.maximum:
                    raise DbcError(
                        f"cannot encode {name}: {sig.name} = {value!r} outside "
                        f"[{sig.minimum:g}, {sig.maximum:g}]"
                    )
                raw = round(value) if sig.identity else sig.conversion.numeric_scaled_to_raw(value)
            word |= (int(raw) & sig.mask) << sig.start
        return bytearray(word.to_bytes(self.length, "little"))

    def decode(self, data: bytes) -> dict[str, Any] | None:
        """Physical values, or None when a value lies outside the DBC's min/max."""
        word = int.from_bytes(data, "little")
        out: dict[str, Any] = {}
        for sig in self.signals:
            raw = (word >> sig.start) & sig.mask
            if sig.signed and raw >> (sig.length - 1):
                raw -= 1 << sig.length
            value = raw if sig.identity else sig.conversion.raw_to_scaled(raw, False)
            if not sig.minimum - sig.tolerance <= value <= sig.maximum + sig.tolerance:
                return None
            out[sig.name] = value
        return out


def load_database(path: str | Path, strict: bool = True) -> cantools.database.Database:
    """Load one DBC, turning every parse problem into a one-line :class:`DbcError`.

    Parsed databases are cached per file (path, size and modification time): nodes only read
    them, and parsing both DBCs costs more than a whole simulated second of a run.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise DbcError(f"{path}: no such DBC file") from None
    except OSError as exc:
        raise DbcError(f"{path}: cannot read DBC: {exc.strerror}") from None
    return _load_database_cached(str(path.resolve()), st.st_mtime_ns, st.st_size, strict)


@functools.lru_cache(maxsize=32)
def _load_database_cached(
    resolved: str, mtime_ns: int, size: int, strict: bool
) -> cantools.database.Database:
    path = Path(resolved)
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=strict)
    except FileNotFoundError:
        raise DbcError(f"{path}: no such DBC file") from None
    except Exception as exc:  # cantools raises several unrelated types on bad input
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DbcError(f"{path}: cannot load DBC: {text}") from None
    if not isinstance(db, cantools.database.Database):
        raise DbcError(f"{path}: not a CAN database")
    _check_complete(path, db)
    return db


_BO = re.compile(r"^BO_\s+\d+\s+\w+\s*:", re.M)
_SG = re.compile(r"^\s+SG_\s+\w+", re.M)
# Statements that end in ';' (the BO_/SG_ lines do not): a file ending inside one was cut.
_TERMINATED = ("CM_", "BA_", "VAL_", "SIG_VALTYPE_", "SG_MUL_VAL_")


def _check_complete(path: Path, db: cantools.database.Database) -> None:
    """A DBC cut short (or garbled) parses silently as far as it goes: count the message and
    signal definitions in the text and demand that every one was parsed."""
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise DbcError(f"{path}: cannot read DBC: {exc.strerror}") from None
    messages, signals = len(_BO.findall(text)), len(_SG.findall(text))
    parsed_signals = sum(len(m.signals) for m in db.messages)
    if not db.messages:
        raise DbcError(f"{path}: no messages: not a usable DBC")
    last = text.rstrip().rsplit("\n", 1)[-1].strip()
    if text.count('"') % 2 or (last.startswith(_TERMINATED) and not last.endswith(";")):
        raise DbcError(f"{path}: truncated or malformed DBC: it ends inside a statement")
    if len(db.messages) < messages or parsed_signals < signals:
        raise DbcError(
            f"{path}: truncated or malformed DBC: {len(db.messages)} of {messages} messages and "
            f"{parsed_signals} of {signals} signals parsed"
        )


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
        if self.paths == tuple(Path(p) for p in DEFAULT_DBCS):
            missing = sorted((VEHICLE_MESSAGES | HIL_MESSAGES) - set(self._by_name))
            if missing:
                raise DbcError(
                    f"the bench's DBCs lack {', '.join(missing[:5])}"
                    f"{' ...' if len(missing) > 5 else ''}: not the contract (regenerate them)"
                )
        self._protected = frozenset(
            msg.frame_id for msg in self._by_name.values() if _is_protected(msg)
        )
        self._limits: dict[str, Mapping[str, tuple[float, float]]] = {}
        self._meta_by_name = {
            m.name: _Meta(
                m.name,
                int(m.frame_id),
                int(m.length),
                m.frame_id in self._protected,
                _Layout(m) if _Layout.supports(m) else None,
                m,
            )
            for m in self._by_name.values()
        }
        self._meta_by_id = {meta.frame_id: meta for meta in self._meta_by_name.values()}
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
        meta = self._meta_by_name.get(name)
        if meta is None:
            self.message(name)  # raises UnknownMessageError
            raise AssertionError
        values = dict(signals)
        if saturate:
            for sig, (lo, hi) in self.limits(name).items():
                value = values.get(sig)
                if value is not None:
                    values[sig] = lo if value < lo else hi if value > hi else value
        if meta.protected:
            counter = (self._tx_counter.get(meta.frame_id, -1) + 1) % COUNTER_MODULO
            self._tx_counter[meta.frame_id] = counter
            values[COUNTER_SIGNAL] = counter
            values[CHECKSUM_SIGNAL] = 0
        if meta.layout is not None:
            data = meta.layout.encode(name, values)
        else:
            try:
                data = bytearray(
                    meta.message.encode(values, scaling=True, padding=False, strict=True)
                )
            except Exception as exc:
                text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise DbcError(f"cannot encode {name}: {text}") from None
        if meta.protected:
            data[0] = e2e_checksum(meta.frame_id, data)
        return can.Message(
            arbitration_id=meta.frame_id,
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
        meta = None if frame.is_extended_id else self._meta_by_id.get(frame.arbitration_id)
        if meta is None:
            self.rx_rejected["unknown-id"] += 1
            return None
        data = bytes(frame.data)
        if len(data) != meta.length:
            return self._reject(meta, E2EStatus.BAD_LENGTH, frame.timestamp)
        status = E2EStatus.NOT_PROTECTED
        gap = 0
        if meta.protected:
            if data[0] != e2e_checksum(meta.frame_id, data):
                return self._reject(meta, E2EStatus.BAD_CRC, frame.timestamp)
            status, gap = self._check_counter(meta.frame_id, data[1] & 0x0F)
            if not status.fresh:
                return self._reject(meta, status, frame.timestamp)
        layout = None if choices else meta.layout
        values: Mapping[str, Any] | None
        if layout is not None:
            values = layout.decode(data)
        else:
            try:
                values = meta.message.decode(data, decode_choices=choices, scaling=True)
            except Exception:
                values = None
            if values is not None and not _within_limits(meta.message, values):
                values = None
        if values is None:
            return self._reject(meta, E2EStatus.BAD_VALUE, frame.timestamp)
        return Frame(meta.name, meta.frame_id, values, status, frame.timestamp, gap)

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

    def _reject(self, meta: _Meta, status: E2EStatus, ts: float) -> Frame:
        self.rx_rejected[status.value] += 1
        return Frame(meta.name, meta.frame_id, {}, status, ts)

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
