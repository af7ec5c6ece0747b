"""A zero-copy in-process CAN bus for the runner's ``inprocess`` mode.

python-can's ``virtual`` interface deep-copies every frame for every receiver, which was a
third of the cost of an inprocess run. Here every node's bus shares one channel; ``send``
appends the very same (treated as immutable) :class:`can.Message` to every other node's queue:
broadcast, no echo to the sender, no loss, in order, like vcan. Frames still go through the
real DBC codec on both ends; only the copying is gone. Single-threaded use (the runner's
loop) needs no locks; ``recv`` with a timeout only returns what is already queued.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import can


class InProcessChannel:
    """The shared medium: the queues of the buses attached to it."""

    def __init__(self) -> None:
        self.queues: list[deque[can.Message]] = []


class InProcessBus(can.BusABC):
    """One node's view of an :class:`InProcessChannel`."""

    def __init__(self, channel: InProcessChannel, **kwargs: Any) -> None:
        self._medium = channel
        self._queue: deque[can.Message] = deque()
        channel.queues.append(self._queue)
        self.channel_info = "aeb-hil in-process bus"
        super().__init__(channel=None, **kwargs)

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
        if self._queue in self._medium.queues:
            self._medium.queues.remove(self._queue)
        super().shutdown()
