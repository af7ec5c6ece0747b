"""Bus traces: ``hil trace record|decode|stats`` and :class:`TraceRecorder` for in-process use.

Formats by suffix, written and read by python-can: ``.log`` is candump's ``-L`` format
(``(1700000000.000000) can0 0C0#0123...``, readable by ``cantools decode``), ``.asc`` Vector ASCII,
``.blf`` Vector binary logging format. A file that ends before its writer closed it (a ``.log``
whose last line has no newline, an ``.asc`` without ``End TriggerBlock``, a ``.blf`` whose header
size differs from the file size) is reported as truncated rather than read as a shorter trace.

Timestamps are the receiving bus's: kernel receive time on SocketCAN, the broker's fan-out time on
the default transport, send time on python-can's ``virtual`` bus.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from aeb_hil.bus.config import add_bus_arguments, bus_config_from_args, open_bus
from aeb_hil.bus.errors import HilError
from aeb_hil.bus.recorder import (
    LOG_CHANNEL,
    RECV_POLL_S,
    TRACE_SUFFIXES,
    TraceRecorder,
    _suffix,
    trace_writer,
)
from aeb_hil.dbc.codec import (
    BITRATE_BPS,
    COUNTER_MODULO,
    COUNTER_SIGNAL,
    DEFAULT_DBCS,
    Codec,
    E2EStatus,
    Frame,
)
from aeb_hil.hil_runner.busload import MAX_CLASSIC_DLC, frame_bits_worst_case

__all__ = [
    "ASC_END",
    "LOG_CHANNEL",
    "PERIOD_TOLERANCE",
    "RADAR_VALID_SIGNAL",
    "REACTION_ACTIVE_SIGNAL",
    "REACTION_INPUT_PREFIXES",
    "REACTION_OUTPUT",
    "TRACE_SUFFIXES",
    "EcuStats",
    "MessageStats",
    "Reaction",
    "TraceRecorder",
    "TraceStats",
    "cmd_decode",
    "cmd_record",
    "cmd_stats",
    "decode_line",
    "decode_lines",
    "format_stats",
    "read_trace",
    "register",
    "stats_codec",
    "stats_json",
    "trace_stats",
    "trace_writer",
]

ASC_END = b"End TriggerBlock"
SILENT_PERIODS = 3  # a sender quiet for longer than this many cycles has gone silent
PERIOD_TOLERANCE = 0.05  # a period "within tolerance" is within 5 % of the DBC cycle time
# the ECU's reaction: inputs that can trigger it (message-name prefixes) and its output
REACTION_INPUT_PREFIXES = ("Radar", "V2X_Remote")
RADAR_VALID_SIGNAL = "ObjValid"  # a radar object frame with ObjValid=0 reports nothing
REACTION_OUTPUT = "AEB_BrakeRequest"
REACTION_ACTIVE_SIGNAL = "BrakeRequestActive"


# --- reading ---------------------------------------------------------------------------------
def _check_complete(path: Path, suffix: str) -> None:
    size = path.stat().st_size
    with path.open("rb") as f:
        if suffix == ".log":
            if size:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    raise HilError(f"{path}: truncated (the last line is incomplete)")
        elif suffix == ".asc":
            f.seek(max(0, size - 256))
            if ASC_END not in f.read():
                raise HilError(f"{path}: truncated (no '{ASC_END.decode()}' at the end)")
        elif suffix == ".mf4":
            from aeb_hil.bus.mf4 import MF4_MAGIC, require_asammdf

            require_asammdf()
            if f.read(len(MF4_MAGIC)) != MF4_MAGIC:
                raise HilError(f"{path}: not an MDF file (bad header)")
        else:
            from can.io.blf import FILE_HEADER_STRUCT

            header = f.read(FILE_HEADER_STRUCT.size)
            if len(header) < FILE_HEADER_STRUCT.size or header[:4] != b"LOGG":
                raise HilError(f"{path}: not a BLF file (bad header)")
            declared = int(FILE_HEADER_STRUCT.unpack(header)[10])  # file size, set on close
            if declared != size:
                raise HilError(
                    f"{path}: truncated or not closed (header: {declared} bytes, file: {size})"
                )


def read_trace(path: str | Path) -> Iterator[can.Message]:
    """The frames of a trace file, in file order; one-line ``HilError`` for any problem."""
    path = Path(path)
    suffix = _suffix(path)
    if not path.is_file():
        raise HilError(f"{path}: no such trace file")
    _check_complete(path, suffix)
    index = 0
    try:
        reader = can.LogReader(path)
        with reader:
            for index, msg in enumerate(reader, start=1):  # noqa: B007 (index is the position)
                yield msg
    except HilError:
        raise
    except Exception as exc:  # every reader raises its own types on corrupt input
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise HilError(f"{path}: cannot read frame {index + 1}: {text}") from None


# --- decode ----------------------------------------------------------------------------------
def _format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def _raw(msg: can.Message) -> str:
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"{ident} [{msg.dlc}] {msg.data.hex(' ').upper()}".rstrip()


def decode_line(msg: can.Message, codec: Codec, t0: float) -> str:
    """Time since ``t0``, message name, signals (VAL_ labels), E2E mark; raw for unknown IDs."""
    t = f"{msg.timestamp - t0:12.6f}"
    if msg.is_error_frame:
        return f"{t}  error frame  {_raw(msg)}"
    frame = codec.decode(msg, choices=True)
    if frame is None:
        kind = "remote frame" if msg.is_remote_frame else "unknown id"
        return f"{t}  {_raw(msg)}  ({kind})"
    signals: Mapping[str, Any] = frame.signals
    if not signals:  # rejected by the E2E check: show what it would have said
        try:
            decoded = codec.message(frame.name).decode(
                bytes(msg.data), decode_choices=True, scaling=True
            )
            signals = decoded if isinstance(decoded, dict) else {}
        except Exception:
            signals = {}
    text = " ".join(f"{name}={_format_value(value)}" for name, value in signals.items())
    if not signals:
        text = _raw(msg)
    return f"{t}  {frame.name}  {text}{_e2e_mark(frame)}"


def _e2e_mark(frame: Frame) -> str:
    if frame.e2e is E2EStatus.OK_SOME_LOST:
        return f"  [{frame.e2e.value}: {frame.counter_gap} lost]"
    if not frame.e2e.fresh:
        return f"  [{frame.e2e.value}]"
    return ""


def decode_lines(messages: Iterable[can.Message], codec: Codec) -> Iterator[str]:
    t0: float | None = None
    for msg in messages:
        if t0 is None:
            t0 = msg.timestamp
        yield decode_line(msg, codec, t0)


# --- stats -----------------------------------------------------------------------------------
@dataclass(slots=True)
class MessageStats:
    """What a trace shows about one frame ID."""

    name: str
    frame_id: int
    count: int = 0
    cycle_time_s: float | None = None
    mean_period_s: float | None = None
    jitter_p50_s: float | None = None  # |interval - cycle time|, median
    jitter_p99_s: float | None = None
    counter_gaps: int = 0  # frames missing by the alive counter (corrupted ones count as present)
    checksum_errors: int = 0
    other_e2e_errors: int = 0  # repeated, wrong sequence, bad length, out of range
    period_p50_s: float | None = None  # the intervals themselves (not their deviation)
    period_p99_s: float | None = None
    period_max_s: float | None = None
    within_tolerance: float | None = None  # share of intervals within PERIOD_TOLERANCE of cycle
    silences: int = 0  # gaps longer than SILENT_PERIODS cycles, a silence at the end included
    longest_silence_s: float | None = None
    silent_at_end_s: float | None = None  # the sender stopped this long before the trace ended
    timestamps: list[float] = field(default_factory=list, repr=False)


@dataclass(frozen=True, slots=True)
class Reaction:
    """One activation of the ECU seen on the bus: the last radar/V2X frame before the first
    active request, and that request.

    ``direct``: the input came after the previous (inactive) request, i.e. within the ECU cycle
    that activated; otherwise the ECU activated on a later tick without a new radar/V2X frame
    (a warning phase, a track confirmation, TTC falling with time). ``input_*`` are None when
    the trace has no radar/V2X frame before the request.
    """

    request_time_s: float
    input_name: str | None
    input_time_s: float | None
    direct: bool

    @property
    def latency_s(self) -> float | None:
        return None if self.input_time_s is None else self.request_time_s - self.input_time_s


@dataclass(frozen=True, slots=True)
class EcuStats:
    """The ECU's output on the bus: its request period and how fast it reacts.

    - an activation is an ``AEB_BrakeRequest`` with ``BrakeRequestActive = 1`` whose previous
      request (E2E-valid) had it 0; its reaction latency runs from the last radar object frame
      (``ObjValid = 1``) or V2X remote-vehicle frame before it to that request (:class:`Reaction`);
    - the input-to-output latency runs from every such input frame to the next request: the
      part of any reaction that the ECU's scheduling adds (waiting for its tick, computing,
      sending), whatever the logic decides.

    All times are the trace's timestamps (the receiving bus's clock).
    """

    request: str
    requests: int
    period_mean_s: float | None
    period_p99_s: float | None
    within_tolerance: float | None
    reactions: tuple[Reaction, ...]
    latency_p50_s: float | None
    latency_p99_s: float | None
    latency_max_s: float | None
    input_to_output_p50_s: float | None
    input_to_output_p99_s: float | None
    input_to_output_max_s: float | None

    @property
    def activations(self) -> int:
        return len(self.reactions)


@dataclass(frozen=True, slots=True)
class TraceStats:
    messages: tuple[MessageStats, ...]
    frames: int
    duration_s: float
    bits: int  # worst-case bits of all classic frames
    bus_load: float | None  # bits / duration / bitrate; None for less than two frames
    bitrate_bps: int
    fd_frames: int  # CAN FD frames: not in the load
    ecu: EcuStats | None = None  # None: no AEB_BrakeRequest in the trace


def trace_stats(
    messages: Iterable[can.Message],
    codec: Codec,
    bitrate_bps: int = BITRATE_BPS,
    *,
    tolerance: float = PERIOD_TOLERANCE,
) -> TraceStats:
    """Per-message counts, periods, jitter, counter gaps, checksum errors; total bus load; the
    ECU's request period and reaction latency (:class:`EcuStats`) when the trace has requests.

    ``codec`` should be fresh and allow counter jumps up to 15 (``max_counter_delta``), so that
    every frame missing by the 4-bit counter is counted as a gap. ``tolerance``: the relative
    deviation from the DBC cycle time that counts as on time (``within_tolerance``).
    """
    by_id: dict[tuple[int, bool], MessageStats] = {}
    last_counter: dict[int, int] = {}  # frame ID -> alive counter of its last frame
    reactions = _ReactionTracker()
    frames = bits = fd_frames = 0
    first = last = None
    for msg in messages:
        frames += 1
        first = msg.timestamp if first is None else first
        last = msg.timestamp
        if msg.is_fd or msg.dlc > MAX_CLASSIC_DLC:
            fd_frames += 1
        elif not msg.is_error_frame:
            bits += frame_bits_worst_case(
                msg.dlc, extended=msg.is_extended_id, remote=msg.is_remote_frame
            )
        if msg.is_error_frame:
            continue
        key = (msg.arbitration_id, msg.is_extended_id)
        stats = by_id.get(key)
        if stats is None:
            known = None if msg.is_extended_id else codec.message_by_id(msg.arbitration_id)
            name = known.name if known is not None else f"unknown {_raw(msg).split()[0]}"
            cycle = codec.cycle_time_s(known.name) if known is not None else None
            stats = by_id[key] = MessageStats(name, msg.arbitration_id, cycle_time_s=cycle)
        stats.count += 1
        stats.timestamps.append(msg.timestamp)
        frame = codec.decode(msg)
        if frame is None:
            continue
        if frame.e2e is E2EStatus.BAD_CRC:
            stats.checksum_errors += 1
        elif not frame.e2e.fresh:
            stats.other_e2e_errors += 1
        if codec.is_protected(frame.name):
            stats.counter_gaps += _counter_gap(codec, frame, msg, last_counter)
        if frame.signals:  # E2E-valid and in range
            reactions.feed(frame, msg.timestamp)
    for stats in by_id.values():
        _periods(stats, tolerance, last)
    duration = (last - first) if first is not None and last is not None else 0.0
    load = bits / duration / bitrate_bps if duration > 0 else None
    ordered = tuple(sorted(by_id.values(), key=lambda s: (s.frame_id, s.name)))
    request = next((s for s in ordered if s.name == REACTION_OUTPUT), None)
    ecu = None if request is None else reactions.result(request)
    return TraceStats(ordered, frames, duration, bits, load, bitrate_bps, fd_frames, ecu)


def _percentile(values: np.ndarray | list[float], q: float) -> float | None:
    """Linear-interpolation percentile (numpy's default); None for no values."""
    array = np.asarray(values, dtype=float)
    return float(np.percentile(array, q)) if array.size else None


def _periods(stats: MessageStats, tolerance: float, end_s: float | None = None) -> None:
    """Fill in the period figures of ``stats`` from its timestamps; a sender silent for more
    than :data:`SILENT_PERIODS` cycles (between frames or up to ``end_s``) is a silence."""
    intervals = np.diff(np.asarray(stats.timestamps))
    cycle = stats.cycle_time_s
    # trace files stamp in float seconds (candump -L: microseconds): 1 us of slack
    limit = SILENT_PERIODS * cycle + 1e-6 if cycle is not None else None
    if limit is not None and stats.timestamps and end_s is not None:
        tail = end_s - stats.timestamps[-1]
        if tail > limit:
            stats.silent_at_end_s = tail
    if limit is not None:
        gaps = [float(x) for x in intervals if x > limit]
        if stats.silent_at_end_s is not None:
            gaps.append(stats.silent_at_end_s)
        stats.silences = len(gaps)
        stats.longest_silence_s = max(gaps) if gaps else None
    if not intervals.size:
        return
    stats.mean_period_s = float(intervals.mean())
    stats.period_p50_s = _percentile(intervals, 50)
    stats.period_p99_s = _percentile(intervals, 99)
    stats.period_max_s = float(intervals.max())
    if stats.cycle_time_s is not None:
        deviation = np.abs(intervals - stats.cycle_time_s)
        stats.jitter_p50_s = _percentile(deviation, 50)
        stats.jitter_p99_s = _percentile(deviation, 99)
        # 1 ns of slack: a period of exactly 5 % off must not flip on float rounding
        on_time = deviation <= tolerance * stats.cycle_time_s + 1e-9
        stats.within_tolerance = float(np.count_nonzero(on_time)) / intervals.size


class _ReactionTracker:
    """Follows radar/V2X input frames and the ECU's requests through a trace (in file order)."""

    def __init__(self) -> None:
        self.previous_active: bool | None = None  # None: no request seen yet
        self.last_input: tuple[str, float] | None = None
        self.pending: list[float] = []  # times of the inputs since the last request
        self.reactions: list[Reaction] = []
        self.input_to_output: list[float] = []

    def feed(self, frame: Frame, t_s: float) -> None:
        if frame.name == REACTION_OUTPUT:
            active = bool(frame.signals.get(REACTION_ACTIVE_SIGNAL, 0))
            if active and self.previous_active is False:
                name, t_in = self.last_input or (None, None)
                self.reactions.append(Reaction(t_s, name, t_in, bool(self.pending)))
            self.previous_active = active
            self.input_to_output.extend(t_s - t_in for t_in in self.pending)
            self.pending.clear()
        elif _is_reaction_input(frame):
            self.last_input = (frame.name, t_s)
            self.pending.append(t_s)

    def result(self, request: MessageStats) -> EcuStats:
        latencies = [r.latency_s for r in self.reactions if r.latency_s is not None]
        paths = self.input_to_output
        return EcuStats(
            request=request.name,
            requests=request.count,
            period_mean_s=request.mean_period_s,
            period_p99_s=request.period_p99_s,
            within_tolerance=request.within_tolerance,
            reactions=tuple(self.reactions),
            latency_p50_s=_percentile(latencies, 50),
            latency_p99_s=_percentile(latencies, 99),
            latency_max_s=max(latencies) if latencies else None,
            input_to_output_p50_s=_percentile(paths, 50),
            input_to_output_p99_s=_percentile(paths, 99),
            input_to_output_max_s=max(paths) if paths else None,
        )


def _is_reaction_input(frame: Frame) -> bool:
    if not frame.name.startswith(REACTION_INPUT_PREFIXES):
        return False
    valid = frame.signals.get(RADAR_VALID_SIGNAL)
    return valid is None or bool(valid)  # V2X frames have no ObjValid


def _counter_gap(codec: Codec, frame: Frame, msg: can.Message, last: dict[int, int]) -> int:
    """Frames missing before ``msg`` by its alive counter; a corrupted frame counts as present."""
    previous = last.get(frame.frame_id)
    if frame.e2e is E2EStatus.BAD_CRC or frame.e2e is E2EStatus.BAD_LENGTH:
        if previous is not None:  # it took the next slot, whatever its counter byte says
            last[frame.frame_id] = (previous + 1) % COUNTER_MODULO
        return 0
    try:
        raw = codec.message(frame.name).decode(bytes(msg.data), scaling=False, decode_choices=False)
        value = raw[COUNTER_SIGNAL] if isinstance(raw, dict) else None
    except Exception:
        return 0
    if not isinstance(value, int | float):
        return 0
    counter = int(value)
    last[frame.frame_id] = counter
    if previous is None:
        return 0
    delta = (counter - previous) % COUNTER_MODULO
    return delta - 1 if delta else 0  # delta 0: the same frame again, nothing lost


def stats_codec(dbc_paths: Sequence[str | Path]) -> Codec:
    """A codec that counts every counter jump of 2..15 as lost frames (for :func:`trace_stats`)."""
    return Codec(dbc_paths, max_counter_delta=COUNTER_MODULO - 1)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1000:.3f}"


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value * 100:.1f}%"


def format_stats(stats: TraceStats) -> str:
    head = (
        f"{'message':<24} {'count':>7} {'cycle ms':>9} {'period ms':>10} "
        f"{'jit p50 ms':>10} {'jit p99 ms':>10} {'per p99 ms':>10} {'on time':>7} "
        f"{'silent':>6} {'gaps':>5} {'crc err':>7} {'e2e err':>7}"
    )
    lines = [head]
    for m in stats.messages:
        lines.append(
            f"{m.name:<24} {m.count:>7} {_ms(m.cycle_time_s):>9} {_ms(m.mean_period_s):>10} "
            f"{_ms(m.jitter_p50_s):>10} {_ms(m.jitter_p99_s):>10} {_ms(m.period_p99_s):>10} "
            f"{_share(m.within_tolerance):>7} {m.silences:>6} {m.counter_gaps:>5} "
            f"{m.checksum_errors:>7} {m.other_e2e_errors:>7}"
        )
    for m in stats.messages:
        if m.silences and m.longest_silence_s is not None:
            end = (
                f", stopped {m.silent_at_end_s:.3f} s before the trace ended"
                if m.silent_at_end_s is not None
                else ""
            )
            lines.append(
                f"silent: {m.name} quiet for more than {SILENT_PERIODS} cycles {m.silences} "
                f"time(s), longest {m.longest_silence_s:.3f} s{end}"
            )
    load = "-" if stats.bus_load is None else f"{stats.bus_load * 100:.2f} %"
    lines.append(
        f"total: {stats.frames} frames in {stats.duration_s:.3f} s, bus load {load} at "
        f"{stats.bitrate_bps / 1000:g} kbit/s (worst-case bit stuffing); on time = period "
        f"within {PERIOD_TOLERANCE * 100:g} % of the DBC cycle time"
    )
    if stats.fd_frames:
        lines.append(f"  {stats.fd_frames} CAN FD frames not counted in the load")
    ecu = stats.ecu
    if ecu is not None:
        lines.append(
            f"ecu: {ecu.request} period mean {_ms(ecu.period_mean_s)} ms, "
            f"p99 {_ms(ecu.period_p99_s)} ms, on time {_share(ecu.within_tolerance)}"
        )
        if ecu.input_to_output_p50_s is not None:
            lines.append(
                f"ecu: input-to-output (radar/V2X frame -> next {ecu.request}): "
                f"p50 {_ms(ecu.input_to_output_p50_s)} ms, p99 {_ms(ecu.input_to_output_p99_s)} "
                f"ms, max {_ms(ecu.input_to_output_max_s)} ms"
            )
        if ecu.reactions:
            direct = sum(1 for r in ecu.reactions if r.direct)
            lines.append(
                f"ecu: reaction latency (last radar/V2X frame -> first active {ecu.request}) "
                f"over {ecu.activations} activation(s), {direct} within the input's ECU cycle: "
                f"p50 {_ms(ecu.latency_p50_s)} ms, p99 {_ms(ecu.latency_p99_s)} ms, "
                f"max {_ms(ecu.latency_max_s)} ms"
            )
        else:
            lines.append(f"ecu: no activation ({ecu.request} never went from 0 to active)")
    return "\n".join(lines)


def stats_json(stats: TraceStats) -> dict[str, Any]:
    messages = []
    for m in stats.messages:
        row = asdict(m)
        del row["timestamps"]
        messages.append(row)
    total = {k: v for k, v in asdict(stats).items() if k not in ("messages", "ecu")}
    out: dict[str, Any] = {"messages": messages, "total": total}
    if stats.ecu is not None:
        ecu = asdict(stats.ecu)
        ecu["reactions"] = [{**asdict(r), "latency_s": r.latency_s} for r in stats.ecu.reactions]
        ecu["activations"] = stats.ecu.activations
        out["ecu"] = ecu
    return out


# --- command line ----------------------------------------------------------------------------
def _add_dbc_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    parser.add_argument("--dbc", type=Path, nargs="+", default=list(DEFAULT_DBCS), help=help_text)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "trace", help="record, decode, convert and analyse bus traces (.log/.asc/.blf/.mf4)"
    )
    tsub = p.add_subparsers(dest="trace_command", metavar="ACTION", required=True)

    rec = tsub.add_parser(
        "record",
        help="record every frame on the bus",
        description="Record every frame on the bus to PATH (.log candump -L, .asc, .blf, .mf4).",
    )
    rec.add_argument(
        "path",
        type=Path,
        metavar="PATH",
        help="file to write (.log candump -L, .asc, .blf or .mf4)",
    )
    rec.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s")
    rec.add_argument("--count", type=int, default=None, metavar="N", help="stop after N frames")
    add_bus_arguments(rec)
    rec.set_defaults(func=cmd_record)

    dec = tsub.add_parser(
        "decode",
        help="one line per frame with decoded signals",
        description="Decode a trace: time, message, signals (VAL_ labels), E2E problems marked.",
    )
    dec.add_argument(
        "path", type=Path, metavar="PATH", help="trace file (.log, .asc, .blf or .mf4)"
    )
    _add_dbc_argument(
        dec, "DBC files to decode with (default: the package's vehicle.dbc and hil.dbc)"
    )
    dec.set_defaults(func=cmd_decode)

    conv = tsub.add_parser(
        "convert",
        help="a trace as an ASAM MDF 4 measurement (.mf4), decoded, with the run's truth",
        description="Convert a trace (.log/.asc/.blf/.mf4) to ASAM MDF 4 bus logging for "
        "asammdf, CANape or CANoe; --decode adds every DBC signal as a channel in physical "
        "units, --truth the run's ground truth on the same time base.",
    )
    conv.add_argument("path", type=Path, metavar="PATH", help="trace file to convert")
    conv.add_argument("output", type=Path, metavar="OUT", help="the .mf4 file to write")
    conv.add_argument(
        "--decode", action="store_true", help="add the decoded signals (physical values, units)"
    )
    conv.add_argument(
        "--truth",
        type=Path,
        default=None,
        metavar="RUN_JSON",
        help="add the ground truth of this hil run --json result (needs --decode and a trace "
        "on simulated time: lockstep or inprocess)",
    )
    _add_dbc_argument(
        conv, "DBC files to decode with (default: the package's vehicle.dbc and hil.dbc)"
    )
    conv.set_defaults(func=cmd_convert)

    st = tsub.add_parser(
        "stats",
        help="per-message counts, periods, jitter, E2E errors, bus load, ECU reaction",
        description="Per message: count, mean period, jitter against the DBC cycle time, "
        "p99 period, share of periods within 5 % of the cycle time, counter gaps and checksum "
        "errors; total bus load with worst-case bit stuffing; when the trace has them, the "
        "AEB_BrakeRequest period, the ECU's reaction latency (the radar/V2X frame after which "
        "BrakeRequestActive goes 1 -> that request frame) and its input-to-output latency.",
    )
    st.add_argument("path", type=Path, metavar="PATH", help="trace file (.log, .asc, .blf or .mf4)")
    _add_dbc_argument(
        st, "DBC files with the cycle times (default: the package's vehicle.dbc and hil.dbc)"
    )
    st.add_argument("--bitrate", type=int, default=BITRATE_BPS, help="bit/s (default %(default)s)")
    st.add_argument("--json", type=Path, default=None, metavar="OUT", help="write stats as JSON")
    st.set_defaults(func=cmd_stats)


def cmd_convert(args: argparse.Namespace) -> int:
    from aeb_hil.hil_runner.commands import check_outputs
    from aeb_hil.hil_runner.mf4 import convert

    inputs = (args.path, *((args.truth,) if args.truth else ()))
    check_outputs(args.output, inputs=inputs)
    summary = convert(args.path, args.output, dbcs=args.dbc, truth=args.truth, decode=args.decode)
    extra = f", {summary['channels']} decoded channels" if args.decode else ""
    if summary["truth_channels"]:
        extra += f", {summary['truth_channels']} truth channels"
    print(f"mf4: {args.output} ({summary['frames']} frames, {summary['duration_s']:g} s{extra})")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    if args.count is not None and args.count < 1:
        raise ValueError(f"--count must be at least 1, got {args.count}")
    if args.duration is not None and args.duration <= 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    _suffix(args.path)  # before opening the bus
    config = bus_config_from_args(args)
    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()  # a flag, not an exception: never interrupts a write half-way

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_bus(config) as bus:
            recorder = TraceRecorder(bus, args.path)
            try:
                where = f"{config.get('interface')} {config.get('channel')}"
                print(f"recording {args.path} from {where}; Ctrl-C stops", file=sys.stderr)
                sys.stderr.flush()
                end = None if args.duration is None else time.monotonic() + args.duration
                while not stop.is_set():
                    if args.count is not None and recorder.count >= args.count:
                        break
                    if end is not None and time.monotonic() >= end:
                        break
                    recorder.poll(RECV_POLL_S)
                # what had already arrived when told to stop (never more than --count)
                left = None if args.count is None else args.count - recorder.count
                recorder.drain(limit=left)
            finally:
                recorder.close(drain=False)
            count = recorder.count
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"recorded {count} frames to {args.path}", file=sys.stderr, flush=True)
    return 0


def cmd_decode(args: argparse.Namespace) -> int:
    codec = Codec(args.dbc)
    out = sys.stdout
    for line in decode_lines(read_trace(args.path), codec):
        out.write(line + "\n")
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    if args.bitrate <= 0:
        raise ValueError(f"--bitrate must be positive, got {args.bitrate}")
    stats = trace_stats(read_trace(args.path), stats_codec(args.dbc), args.bitrate)
    print(format_stats(stats))
    if args.json is not None:
        args.json.write_text(json.dumps(stats_json(stats), indent=1))
    return 0
