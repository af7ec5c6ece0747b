"""``hil busload``: the bus load a DBC implies at 500 kbit/s, with worst-case bit stuffing.

Frame length of classic CAN (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems 35(3), 2007,
eq. (3)): a data frame of ``s`` bytes has ``g + 8 s`` bits that bit stuffing applies to (SOF,
arbitration, control, data and CRC fields; ``g = 34`` for 11-bit identifiers, ``54`` for 29-bit),
then 10 bits without stuffing (CRC delimiter, ACK slot and delimiter, 7-bit EOF), then 3 bits of
interframe space. Stuffing inserts one bit after five equal bits; since a stuff bit can itself
start the next run of five, the worst case is ``floor((g + 8 s - 1) / 4)`` stuff bits. So

    C(s) = g + 8 s + 13 + floor((g + 8 s - 1) / 4)   bits,   e.g. 135 bits for 8 bytes, 11-bit ID

(44 + 8 s frame bits without stuffing, 34 + 8 s of them stuffable, + 3 bits interframe space).
A remote frame has no data field (``s = 0``). The load of a cyclic message is ``C / T / bitrate``
with ``T`` its ``GenMsgCycleTime``; event messages (``GenMsgSendType`` Event, or no cycle time)
have no period and are listed apart, not counted.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cantools.database

from aeb_hil.dbc.codec import BITRATE_BPS, HIL_DBC, VEHICLE_DBC, load_database

#: the bus load a real vehicle bus should stay below (headroom for event frames, retransmissions
#: after errors and later additions; the usual design rule keeps a CAN bus under 30-40 %)
MAX_BUS_LOAD = 0.35

STUFFABLE_HEADER_BITS_STD = 34  # g of Davis et al. 2007, 11-bit identifier
STUFFABLE_HEADER_BITS_EXT = 54  # g of Davis et al. 2007, 29-bit identifier
UNSTUFFED_TAIL_BITS = 10  # CRC delimiter 1 + ACK 2 + EOF 7
INTERFRAME_BITS = 3
MAX_CLASSIC_DLC = 8


def frame_bits_worst_case(dlc: int, *, extended: bool = False, remote: bool = False) -> int:
    """Bits a classic CAN frame occupies on the bus, worst-case stuffing and interframe space."""
    if not 0 <= dlc <= MAX_CLASSIC_DLC:
        raise ValueError(f"dlc must be 0..{MAX_CLASSIC_DLC} for classic CAN, got {dlc}")
    g = STUFFABLE_HEADER_BITS_EXT if extended else STUFFABLE_HEADER_BITS_STD
    stuffable = g + (0 if remote else 8 * dlc)
    stuff_bits = (stuffable - 1) // 4  # Davis et al. 2007, eq. (3)
    return stuffable + stuff_bits + UNSTUFFED_TAIL_BITS + INTERFRAME_BITS


@dataclass(frozen=True, slots=True)
class MessageLoad:
    """The load of one message of a DBC."""

    name: str
    dbc: str
    length_bytes: int
    bits: int  # per frame, worst case
    cycle_time_s: float | None  # None: event message
    load: float  # fraction of the bitrate; 0 for event messages


@dataclass(frozen=True, slots=True)
class LoadReport:
    """Per-message loads of some DBC files and their total (cyclic messages only)."""

    dbc: str
    bitrate_bps: int
    messages: tuple[MessageLoad, ...]

    @property
    def cyclic(self) -> tuple[MessageLoad, ...]:
        return tuple(m for m in self.messages if m.cycle_time_s is not None)

    @property
    def events(self) -> tuple[MessageLoad, ...]:
        return tuple(m for m in self.messages if m.cycle_time_s is None)

    @property
    def total(self) -> float:
        return sum(m.load for m in self.cyclic)

    @property
    def frames_per_s(self) -> float:
        return sum(1.0 / m.cycle_time_s for m in self.cyclic if m.cycle_time_s)


def _is_event(msg: cantools.database.Message) -> bool:
    send_type = None
    if msg.dbc is not None and "GenMsgSendType" in msg.dbc.attributes:
        send_type = msg.dbc.attributes["GenMsgSendType"].value
    return send_type in ("Event", 1) or not msg.cycle_time


def message_loads(
    messages: Iterable[cantools.database.Message], dbc_name: str, bitrate_bps: int = BITRATE_BPS
) -> tuple[MessageLoad, ...]:
    out = []
    for msg in messages:
        bits = frame_bits_worst_case(msg.length, extended=bool(msg.is_extended_frame))
        cycle_s = None if _is_event(msg) or not msg.cycle_time else msg.cycle_time / 1000.0
        load = bits / cycle_s / bitrate_bps if cycle_s else 0.0
        out.append(MessageLoad(msg.name, dbc_name, msg.length, bits, cycle_s, load))
    return tuple(out)


def dbc_load(path: str | Path, bitrate_bps: int = BITRATE_BPS) -> LoadReport:
    """The load that the DBC at ``path`` implies."""
    path = Path(path)
    db = load_database(path)
    return LoadReport(path.name, bitrate_bps, message_loads(db.messages, path.name, bitrate_bps))


def format_report(report: LoadReport) -> str:
    lines = [f"{report.dbc} at {report.bitrate_bps / 1000:g} kbit/s (worst-case bit stuffing)"]
    lines.append(f"  {'message':<22} {'bytes':>5} {'bits':>5} {'cycle ms':>9} {'load %':>7}")
    for m in sorted(report.cyclic, key=lambda m: -m.load):
        assert m.cycle_time_s is not None
        cycle_ms = m.cycle_time_s * 1000
        lines.append(
            f"  {m.name:<22} {m.length_bytes:>5} {m.bits:>5} {cycle_ms:>9g} {m.load * 100:>7.2f}"
        )
    lines.append(
        f"  {'total':<22} {'':>5} {'':>5} {report.frames_per_s:>7.0f}/s {report.total * 100:>7.2f}"
    )
    if report.events:
        names = ", ".join(m.name for m in report.events)
        lines.append(f"  event messages, not counted (no period): {names}")
    return "\n".join(lines)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "busload",
        help="bus load implied by the DBC (worst-case bit stuffing)",
        description=(
            "Per message and total: the load the DBC's cycle times imply, classic CAN with "
            "worst-case bit stuffing. hil.dbc frames exist only on a bench and are listed apart."
        ),
    )
    p.add_argument(
        "--dbc",
        type=Path,
        nargs="+",
        default=[VEHICLE_DBC],
        help="DBC files, each reported on its own (default aeb_hil/dbc/vehicle.dbc)",
    )
    p.add_argument("--bench", action="store_true", help="also report aeb_hil/dbc/hil.dbc")
    p.add_argument("--bitrate", type=int, default=BITRATE_BPS, help="bit/s (default %(default)s)")
    p.add_argument("--json", type=Path, default=None, help="write the loads as JSON here")
    p.add_argument(
        "--max-load",
        type=float,
        default=MAX_BUS_LOAD,
        help="exit 1 if a file's total exceeds this fraction (default %(default)s)",
    )
    p.set_defaults(func=cmd_busload)


def cmd_busload(args: argparse.Namespace) -> int:
    if args.bitrate <= 0:
        raise ValueError(f"--bitrate must be positive, got {args.bitrate}")
    paths: Sequence[Path] = list(args.dbc)
    if args.bench and HIL_DBC not in paths:
        paths = [*paths, HIL_DBC]
    reports = [dbc_load(path, args.bitrate) for path in paths]
    print("\n\n".join(format_report(r) for r in reports))
    if args.json is not None:
        data = [{**asdict(r), "total": r.total, "frames_per_s": r.frames_per_s} for r in reports]
        args.json.write_text(json.dumps(data, indent=1))
    over = [r for r in reports if r.total > args.max_load and r.dbc != HIL_DBC.name]
    if over:
        names = ", ".join(f"{r.dbc} {r.total * 100:.1f} %" for r in over)
        print(f"over the {args.max_load * 100:g} % limit: {names}")
        return 1
    return 0
