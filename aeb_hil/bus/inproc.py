"""A zero-copy in-process CAN bus for the ``inprocess`` mode, a python-can interface of its own.

python-can's ``virtual`` interface deep-copies every frame for every receiver, which was a
third of the cost of an inprocess run. Here every bus on a channel shares one medium; ``send``
appends the very same (treated as immutable) :class:`can.Message` to every other bus's queue:
broadcast, no echo to the sender, no loss, in order, like vcan. Frames still go through the
real DBC codec on both ends; only the copying is gone. Single-threaded use (the inprocess loop)
needs no locks; ``recv`` with a timeout only returns what is already queued.

Registered with python-can through the ``can.interface`` entry point as
:data:`INTERFACE` (``can.Bus(interface="aeb-hil-inprocess", channel="name")``): buses opened
with the same channel name in one process share a medium.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import can

INTERFACE = "aeb-hil-inprocess"

_CHANNELS: dict[str, InProcessChannel] = {}


class InProcessChannel:
    """The shared medium: the queues of the buses attached to it."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.queues: list[deque[can.Message]] = []


class InProcessBus(can.BusABC):
    """One node's view of an :class:`InProcessChannel` (given, or found by name)."""

    def __init__(self, channel: InProcessChannel | str | None = None, **kwargs: Any) -> None:
        if isinstance(channel, InProcessChannel):
            medium = channel
        else:
            name = str(channel or "default")
            medium = _CHANNELS.setdefault(name, InProcessChannel(name))
        self._medium = medium
        self._queue: deque[can.Message] = deque()
        medium.queues.append(self._queue)
        self.channel_info = f"aeb-hil in-process bus {medium.name or id(medium):}"
        kwargs.pop("receive_own_messages", None)
        super().__init__(channel=medium.name, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        own = self._queue
        for queue in self._medium.queues:
            if queue is not own:
                queue.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def shutdown(self) -> None:
        medium = self._medium
        if self._queue in medium.queues:
            medium.queues.remove(self._queue)
        if not medium.queues and _CHANNELS.get(medium.name) is medium:
            del _CHANNELS[medium.name]
        super().shutdown()
