"""ASAM MDF 4 bus logging (``.mf4``, as asammdf, CANape and CANoe open it), via python-can.

python-can's :class:`can.MF4Writer` writes the ASAM bus-logging groups (``CAN_DataFrame`` ...)
that ``asammdf``'s ``extract_bus_logging`` decodes with a DBC. It stores times relative to the
file's start time, which it sets to the wall clock when the file is opened. Our lockstep and
in-process traces are stamped with simulated time (0 s at the scenario start), which would then
be stored as about -1.8e9 s. :class:`Mf4Writer` therefore takes the time base from the first
frame: a simulated-time trace (first stamp below ``SIMULATED_TIME_LIMIT_S``) starts at 0 =
1970-01-01T00:00:00Z, so its stored times are the simulated times themselves, and a wall-clock
trace starts at its first frame. (It sets two attributes of python-can's writer,
``_mdf.header.start_time`` and ``_start_time``, before the first frame is written; a test
checks the round trip.)

asammdf is an optional dependency (``pip install 'aeb-hil[mf4]'``); without it an ``.mf4`` path
is a one-line error.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from aeb_hil.bus.errors import HilError

SIMULATED_TIME_LIMIT_S = 1.0e8  # stamps below this are simulated time, not POSIX time (1973)
MF4_MAGIC = b"MDF     "


def require_asammdf() -> None:
    """A one-line error when asammdf (python-can's MF4 support) is not installed."""
    try:
        import asammdf  # noqa: F401
    except ImportError:
        raise HilError(
            ".mf4 needs asammdf: pip install 'aeb-hil[mf4]' (or pip install asammdf)"
        ) from None


def time_origin_s(first_timestamp: float) -> float:
    """The file's start time for a trace whose first frame is stamped ``first_timestamp``."""
    return 0.0 if first_timestamp < SIMULATED_TIME_LIMIT_S else first_timestamp


class Mf4Writer(can.MF4Writer):  # type: ignore[misc]
    """python-can's MF4 writer with the time base of the module docstring."""

    def __init__(self, file: str | Path, **kwargs: Any) -> None:
        require_asammdf()
        super().__init__(file, **kwargs)
        self._based = False

    def on_message_received(self, msg: can.Message) -> None:
        if not self._based:
            origin = time_origin_s(msg.timestamp or 0.0)
            self._mdf.header.start_time = datetime.fromtimestamp(origin, tz=UTC)
            self.last_timestamp = self._start_time = origin
            self._based = True
        super().on_message_received(msg)
