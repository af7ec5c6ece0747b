"""Recording the bus to trace files (``.log`` is ``candump -L``; ``.asc``, ``.blf``, ``.mf4``).

:class:`TraceRecorder` writes every frame a bus receives (or every frame it is handed, as a plain
``can.Listener``) with python-can's own writers. Reading, decoding and statistics of traces are
the runner's (:mod:`aeb_hil.hil_runner.trace`); the plant uses the recorder to write lockstep
traces on simulated time.
"""

from __future__ import annotations

import re
import socket
import threading
import time
from pathlib import Path

import can

from aeb_hil.bus.errors import HilError

TRACE_SUFFIXES = (".log", ".asc", ".blf", ".mf4")
LOG_CHANNEL = "can0"  # channel name written to .log lines of frames that carry none (remote bus)
RECV_POLL_S = 0.1  # longest blocking receive of the recording loop (signals are seen this fast)
DRAIN_QUIET_S = 0.2  # threaded drain: the bus counts as quiet after this long without a frame
DRAIN_TIMEOUT_S = 5.0


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in TRACE_SUFFIXES:
        shown = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise HilError(f"{path}: unknown trace format {shown} (use {', '.join(TRACE_SUFFIXES)})")
    return suffix


def needs_mf4_backend(path: str | Path) -> bool:
    """Whether writing a trace to ``path`` takes python-can's MF4 backend (asammdf)."""
    return Path(path).suffix.lower() == ".mf4"


def trace_writer(path: str | Path) -> can.Listener:
    """python-can's writer for the suffix of ``path`` (``HilError`` for any other suffix)."""
    path = Path(path)
    suffix = _suffix(path)
    try:
        if suffix == ".log":
            return can.CanutilsLogWriter(path, channel=LOG_CHANNEL)
        if suffix == ".asc":
            return can.ASCWriter(path)
        if suffix == ".mf4":
            from aeb_hil.bus.mf4 import Mf4Writer  # asammdf is optional (a one-line error)

            return Mf4Writer(path)
        return can.BLFWriter(path)
    except OSError as exc:
        raise HilError(f"{path}: cannot write: {exc.strerror or exc}") from None


_IFNAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,14}$")  # Linux interface names (IFNAMSIZ)


def _writable_channel(channel: object) -> bool:
    """Keep interface names (vcan0, can1) and small channel numbers; a virtual bus's uuid
    channel or a ws:// URL would give candump/BLF files a meaningless or invalid channel."""
    if channel is None:
        return True
    if isinstance(channel, int):
        return 0 <= channel <= 65535
    if isinstance(channel, str) and _IFNAME.match(channel):
        from can.util import channel2int

        number = channel2int(channel)
        return number is None or number <= 65535
    return False


RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024  # as `candump -r 8388608`: a slow reader loses nothing


def _large_receive_buffer(bus: can.BusABC | None) -> None:
    """Give a SocketCAN recorder the receive buffer ``candump -r`` would (the kernel drops
    frames a reader has not taken when its socket buffer is full; the default holds ~200)."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RECEIVE_BUFFER_BYTES)
            return
        except OSError:  # SO_RCVBUFFORCE needs CAP_NET_ADMIN; SO_RCVBUF is capped by rmem_max
            continue


class TraceRecorder(can.Listener):
    """Write every frame that ``bus`` receives to ``path``; ``count`` frames so far.

    ``bus`` should be a bus of the recorder's own (another ``virtual`` bus on the run's channel,
    or ``open_bus(config)``): it reads everything that bus receives.

    - ``threaded=False``: nothing runs in the background; call :meth:`poll` or :meth:`drain`
      (e.g. once per step, or at the end: the bus queues what arrives meanwhile).
    - ``threaded=True``: a ``can.Notifier`` thread writes as frames arrive; :meth:`drain` waits
      until the bus has been quiet for ``DRAIN_QUIET_S``.

    ``bus=None`` makes a plain listener for a notifier of your own. Leaving the context drains
    and closes the file (a writer error in the notifier thread is raised there).
    """

    def __init__(self, bus: can.BusABC | None, path: str | Path, *, threaded: bool = False) -> None:
        self.path = Path(path)
        self.bus = bus
        self.count = 0
        self._writer = trace_writer(self.path)
        self._last_frame_s = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False
        self._closing = False
        self._notifier: can.Notifier | None = None
        _large_receive_buffer(bus)
        if threaded:
            if bus is None:
                raise ValueError("threaded=True needs a bus")
            self._notifier = can.Notifier(bus, [self], timeout=RECV_POLL_S)

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if self._closed:
                return
            if not _writable_channel(msg.channel):
                msg = can.Message(
                    timestamp=msg.timestamp,
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame,
                    is_error_frame=msg.is_error_frame,
                    dlc=msg.dlc,
                    data=msg.data,
                    is_rx=msg.is_rx,
                )
            self._writer.on_message_received(msg)
            self.count += 1
            self._last_frame_s = time.monotonic()

    def poll(self, timeout_s: float = 0.0) -> bool:
        """Receive and record one frame (waiting up to ``timeout_s``); False if none came."""
        if self.bus is None or self._notifier is not None:
            raise RuntimeError("poll() is for a recorder with a bus and threaded=False")
        msg = self.bus.recv(timeout=timeout_s)
        if msg is None:
            return False
        self.on_message_received(msg)
        return True

    def drain(self, limit: int | None = None) -> int:
        """Record what has arrived; returns the number of frames recorded by this call.

        Without a thread: everything the bus has queued (up to ``limit`` frames). With one: wait
        until no frame has come for ``DRAIN_QUIET_S`` (at most ``DRAIN_TIMEOUT_S``).
        """
        before = self.count
        if self._notifier is not None:
            deadline = time.monotonic() + DRAIN_TIMEOUT_S
            while time.monotonic() < deadline:
                self._raise_notifier_error()
                if time.monotonic() - self._last_frame_s >= DRAIN_QUIET_S:
                    break
                time.sleep(DRAIN_QUIET_S / 4)
        elif self.bus is not None:
            while limit is None or self.count - before < limit:
                if not self.poll(0.0):
                    break
        return self.count - before

    def _raise_notifier_error(self) -> None:
        if self._notifier is not None and self._notifier.exception is not None:
            raise HilError(f"{self.path}: recording failed: {self._notifier.exception}")

    def close(self, *, drain: bool = True) -> None:
        """Stop recording and close the file; first record what has arrived (``drain``)."""
        if self._closing:
            return
        self._closing = True
        try:
            if self._notifier is not None:
                if drain:
                    self.drain()
                self._notifier.stop()  # calls our stop(): a no-op while closing
                self._raise_notifier_error()
            elif self.bus is not None and drain:
                self.drain()
        finally:
            with self._lock:
                self._closed = True
                self._writer.stop()

    def stop(self) -> None:
        """``can.Listener`` API (a notifier of your own calls it on ``notifier.stop()``)."""
        self.close(drain=False)

    def __enter__(self) -> TraceRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
