"""A ``cangen``-like background load on a bus: random IDs, DLCs and payloads at a bus load.

    python benchmarks/loadgen.py -i remote -c ws://127.0.0.1:PORT/ [--load 0.8] [--seed 1]
                                 [--dlc random|8] [--duration S]

Frames go out at the rate that fills ``--load`` of ``--bitrate`` (default 80 % of 500 kbit/s) with
each frame counted at its worst-case stuffed length (``hil_runner.busload.frame_bits_worst_case``,
135 bits for 8 data bytes: 400 kbit/s / 135 bit = 2,963 frames/s of 8-byte frames; with random
DLC 0..8 about 4,100 frames/s). IDs are random 11-bit IDs that no loaded DBC uses (traffic of
other ECUs: it must not be mistaken for ours). Pacing: the frames due are sent every
``TICK_S``; a late generator catches up (sends what is due), so the average rate holds.

Protocol with a parent process: it prints ``READY`` once its bus is open, runs until ``--duration``
has passed or its stdin closes, then prints one JSON line: ``sent`` (frames), ``digest`` (SHA-256
over ``id dlc data`` of every frame in send order: :func:`frames_digest`), ``elapsed_s``,
``rate_fps`` and ``load`` (achieved, worst-case bits / elapsed / bitrate).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import selectors
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import can
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(REPO))

from aeb_hil.bus.config import add_bus_arguments, bus_config_from_args, open_bus  # noqa: E402
from aeb_hil.dbc.codec import BITRATE_BPS, DEFAULT_DBCS, Codec  # noqa: E402
from aeb_hil.hil_runner.busload import MAX_CLASSIC_DLC, frame_bits_worst_case  # noqa: E402

DEFAULT_LOAD = 0.8
TICK_S = 0.001  # the generator wakes up this often and sends what is due
MAX_STD_ID = (1 << 11) - 1  # the 11-bit identifier space (not a message ID)
ID_SPACE = MAX_STD_ID + 1


def free_ids(dbc_paths: Iterable[str | Path] = DEFAULT_DBCS) -> np.ndarray:
    """11-bit IDs that no message of ``dbc_paths`` uses."""
    used = {int(m.frame_id) for m in Codec(dbc_paths).messages if not m.is_extended_frame}
    return np.array([i for i in range(ID_SPACE) if i not in used], dtype=np.int64)


def frame_key(msg: can.Message) -> bytes:
    """What identifies a background frame: ID, DLC and data."""
    return f"{msg.arbitration_id:03X} {msg.dlc} {bytes(msg.data).hex()}\n".encode()


def frames_digest(msgs: Iterable[can.Message]) -> str:
    digest = hashlib.sha256()
    for msg in msgs:
        digest.update(frame_key(msg))
    return digest.hexdigest()


def frame_rate_fps(load: float, bitrate_bps: int = BITRATE_BPS, dlc: int = 8) -> float:
    """Frames per second of ``dlc``-byte frames that make ``load`` of ``bitrate_bps``."""
    return load * bitrate_bps / frame_bits_worst_case(dlc)


class LoadGenerator:
    """Random frames paced to a bus load; :meth:`run` sends until told to stop."""

    def __init__(
        self,
        bus: can.BusABC,
        *,
        load: float = DEFAULT_LOAD,
        bitrate_bps: int = BITRATE_BPS,
        seed: int = 1,
        fixed_dlc: int | None = None,
    ) -> None:
        if not 0.0 < load <= 1.0:
            raise ValueError(f"load: {load!r} outside (0, 1]")
        if fixed_dlc is not None and not 0 <= fixed_dlc <= MAX_CLASSIC_DLC:
            raise ValueError(f"fixed_dlc: {fixed_dlc!r} outside 0..{MAX_CLASSIC_DLC}")
        self.bus = bus
        self.bits_per_s = load * bitrate_bps
        self.bitrate_bps = bitrate_bps
        self.rng = np.random.default_rng(seed)
        self.fixed_dlc = fixed_dlc
        self.ids = free_ids()
        self.sent = 0
        self.bits = 0
        self._digest = hashlib.sha256()

    def _frame(self) -> can.Message:
        dlc = (
            self.fixed_dlc
            if self.fixed_dlc is not None
            else int(self.rng.integers(0, MAX_CLASSIC_DLC + 1))
        )
        ident = int(self.ids[self.rng.integers(0, self.ids.size)])
        data = self.rng.bytes(dlc)
        return can.Message(arbitration_id=ident, is_extended_id=False, dlc=dlc, data=data)

    def run(self, should_stop: Callable[[float], bool], duration_s: float | None = None) -> float:
        """Send until ``should_stop(timeout_s)`` is true or ``duration_s`` passed; elapsed s."""
        start = time.monotonic()
        due = start
        end = None if duration_s is None else start + duration_s
        while True:
            now = time.monotonic()
            if end is not None and now >= end:
                break
            while due <= now:
                msg = self._frame()
                self.bus.send(msg)
                self._digest.update(frame_key(msg))
                self.sent += 1
                bits = frame_bits_worst_case(msg.dlc)
                self.bits += bits
                due += bits / self.bits_per_s
            if should_stop(max(0.0, min(TICK_S, due - time.monotonic()))):
                break
        return time.monotonic() - start

    @property
    def digest(self) -> str:
        return self._digest.hexdigest()


def _stdin_closed() -> Callable[[float], bool]:
    """A ``should_stop(timeout_s)`` that waits on stdin: true once the parent closed it."""
    sel = selectors.DefaultSelector()
    sel.register(sys.stdin.fileno(), selectors.EVENT_READ)
    closed = False

    def should_stop(timeout_s: float) -> bool:
        nonlocal closed
        if closed:
            return True
        if sel.select(timeout_s):
            closed = not os.read(sys.stdin.fileno(), 4096)
        return closed

    return should_stop


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--load", type=float, default=DEFAULT_LOAD, help="fraction of bitrate")
    parser.add_argument(
        "--load-bitrate",
        dest="gen_bitrate",
        type=int,
        default=BITRATE_BPS,
        help="bit/s the load is a fraction of (default %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--dlc", choices=("random", "8"), default="random")
    parser.add_argument("--duration", type=float, default=None, metavar="S")
    add_bus_arguments(parser)
    args = parser.parse_args(argv)
    can.set_logging_level("error")
    with open_bus(bus_config_from_args(args)) as bus:
        gen = LoadGenerator(
            bus,
            load=args.load,
            bitrate_bps=args.gen_bitrate,
            seed=args.seed,
            fixed_dlc=None if args.dlc == "random" else int(args.dlc),
        )
        print("READY", flush=True)
        elapsed = gen.run(_stdin_closed(), args.duration)
    result = {
        "sent": gen.sent,
        "digest": gen.digest,
        "elapsed_s": elapsed,
        "rate_fps": gen.sent / elapsed if elapsed > 0 else 0.0,
        "load": gen.bits / elapsed / args.gen_bitrate if elapsed > 0 else 0.0,
    }
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
