"""One receiver per node: decode, E2E status, freshness (SecOC) and staleness, per message.

Modelled on opendbc's ``CANParser`` (latest values per message, receive time in integer
nanoseconds, a validity that node code asks for instead of re-deriving it):

- :meth:`Receiver.receive` decodes a frame with the node's :class:`~aeb_hil.dbc.codec.Codec`
  (CRC, alive counter, DLC, DBC ranges) and stores the latest *fresh* values with their receive
  time. A frame that fails a check is counted by reason and never replaces good data; a failed
  protected frame also marks the time of the last E2E error.
- Authenticated messages (the V2X frames an authenticator covers, :mod:`aeb_hil.dbc.secoc`) are
  held as pending until their authenticator verifies; only then do they become the latest
  values. An authenticator that does not verify is counted by reason.
- :meth:`Receiver.fresh` gives the values of a message only while they are younger than
  ``timeout_periods`` of its ``GenMsgCycleTime`` (event messages: of
  :data:`EVENT_PERIOD_MS`), else None. Integer time: exactly ``timeout`` old is still fresh.

The receive path only decodes and stores (it runs on a python-can Notifier thread in realtime,
where a raising callback would silently kill reception): all decisions are in :meth:`fresh`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import can

from aeb_hil.bus.clock import NS_PER_MS
from aeb_hil.dbc.codec import Codec, E2EStatus, Frame
from aeb_hil.dbc.enums import AuthTarget
from aeb_hil.dbc.secoc import (
    AUTH_FRAME,
    AUTHENTICATED,
    AUTHENTICATED_FRAMES,
    AuthStatus,
    SecOcReceiver,
)

DEFAULT_TIMEOUT_PERIODS = 3.0
EVENT_PERIOD_MS = 100  # the period assumed for an event message's timeout


@dataclass(frozen=True, slots=True)
class Entry:
    """The latest fresh values of one message and when they arrived."""

    signals: Mapping[str, Any]
    rx_ns: int


class Receiver:
    """The receive side of one node (not thread-safe by itself: the node serialises access)."""

    def __init__(
        self,
        codec: Codec,
        *,
        timeout_periods: float = DEFAULT_TIMEOUT_PERIODS,
        secoc: SecOcReceiver | None = None,
    ) -> None:
        self.codec = codec
        self.secoc = secoc
        self._timeout_ns = {
            m.name: round(timeout_periods * (m.cycle_time or EVENT_PERIOD_MS) * NS_PER_MS)
            for m in codec.messages
        }
        self._latest: dict[str, Entry] = {}
        self._pending: dict[str, tuple[bytes, Entry]] = {}
        self.rejected: Counter[str] = Counter()
        self.last_e2e_error_ns: int | None = None
        self.last_security_event_ns: int | None = None
        self.frames = 0

    # --- receive: decode and store only -------------------------------------------------
    def receive(self, msg: can.Message, now_ns: int) -> Frame | None:
        """Decode ``msg`` received at ``now_ns`` and store it if it is fresh.

        Returns the decoded frame (None for unknown IDs and error/remote frames) so that the
        node can note what it needs for its own records; its signals are empty when a check
        failed.
        """
        self.frames += 1
        frame = self.codec.decode(msg)
        if frame is None:
            self.rejected["unknown-or-error"] += 1
            return None
        if not frame.fresh:
            self.rejected[frame.e2e.value] += 1
            if frame.e2e is not E2EStatus.NOT_PROTECTED:
                self.last_e2e_error_ns = now_ns
            return frame
        if frame.counter_gap:
            self.rejected["counter-gap"] += frame.counter_gap
        entry = Entry(frame.signals, now_ns)
        if frame.name in AUTHENTICATED_FRAMES and self.secoc is not None:
            self._pending[frame.name] = (bytes(msg.data), entry)
        elif frame.name in _AUTHENTICATORS and self.secoc is not None:
            self._authenticate(frame.signals, now_ns)
        else:
            self._latest[frame.name] = entry
        return frame

    def _authenticate(self, signals: Mapping[str, Any], now_ns: int) -> None:
        """Promote the pending frames an authenticator covers, if it verifies (the data ID in
        the frame, not the frame's name, says what it covers: it is inside the MAC)."""
        assert self.secoc is not None
        try:
            target = AuthTarget(int(signals["AuthTarget"]))
            names = AUTHENTICATED[target]
        except (ValueError, KeyError):
            self.rejected["secoc-bad-target"] += 1
            self.last_security_event_ns = now_ns
            return
        pending = [self._pending.get(name) for name in names]
        payloads = None
        if all(p is not None for p in pending):
            payloads = b"".join(p[0] for p in pending if p is not None)
        status = self.secoc.verify(target, payloads, int(signals["Freshness"]), int(signals["Mac"]))
        if status is not AuthStatus.OK:
            self.rejected[f"secoc-{status.value}"] += 1
            if status in SECURITY_EVENTS:
                self.last_security_event_ns = now_ns
            return
        for name, item in zip(names, pending, strict=True):
            assert item is not None
            self._latest[name] = item[1]
            del self._pending[name]

    # --- ask ----------------------------------------------------------------------------
    def latest(self, name: str) -> Entry | None:
        """The latest fresh values of ``name`` however old (None if never received)."""
        return self._latest.get(name)

    def fresh(self, name: str, now_ns: int) -> Mapping[str, Any] | None:
        """The values of ``name`` if they are no older than its timeout at ``now_ns``."""
        entry = self._latest.get(name)
        if entry is None or now_ns - entry.rx_ns > self._timeout_ns[name]:
            return None
        return entry.signals

    def is_fresh(self, name: str, now_ns: int) -> bool:
        return self.fresh(name, now_ns) is not None

    def timeout_ns(self, name: str) -> int:
        return self._timeout_ns[name]

    def security_event_within(self, now_ns: int, hold_ns: int) -> bool:
        """An authenticator failed (forged, replayed, out of window) within ``hold_ns``."""
        last = self.last_security_event_ns
        return last is not None and now_ns - last <= hold_ns

    def e2e_error_within(self, now_ns: int, hold_ns: int) -> bool:
        """A protected frame failed its check no longer than ``hold_ns`` ago."""
        last = self.last_e2e_error_ns
        return last is not None and now_ns - last <= hold_ns

    def names(self) -> Iterable[str]:
        """Messages with fresh values received so far."""
        return self._latest.keys()

    def __contains__(self, name: object) -> bool:
        return name in self._latest

    def reset(self) -> None:
        """Forget everything received (a new run): values, pending frames, E2E counters."""
        self._latest.clear()
        self._pending.clear()
        self.codec.reset_rx()
        self.last_e2e_error_ns = None


_AUTHENTICATORS = frozenset(AUTH_FRAME.values())
#: failed authenticators that are security events (a missing key or lost frames are not)
SECURITY_EVENTS = frozenset(
    {AuthStatus.BAD_MAC, AuthStatus.REPLAYED, AuthStatus.TOO_NEW, AuthStatus.MALFORMED}
)
