"""``hil trace convert``: a trace as an ASAM MDF 4 measurement, decoded, with the run's truth.

The output opens in asammdf, CANape and CANoe like a measurement of a real vehicle:

* the bus frames as ASAM bus logging (``CAN_DataFrame`` groups, python-can's MF4 writer), the
  file's time base as :mod:`aeb_hil.bus.mf4` sets it (simulated seconds for lockstep and
  in-process traces);
* with ``--decode``, next to the frames: every signal of every message the DBC files describe,
  in physical units with the DBC's unit (asammdf's ``extract_bus_logging``: channel
  ``VehicleSpeed``, also as ``ESC_VehicleSpeed.VehicleSpeed`` and
  ``CAN0.ESC_VehicleSpeed.VehicleSpeed``; signals with a VAL_ table carry it as a
  value-to-text conversion, ``get(name, raw=True)`` gives the numbers);
* with ``--truth run.json`` (a ``hil run --json`` result): the plant's ground truth as channels
  ``Truth.<name>`` with units (ego speed, distance to the conflict point, requested and actual
  deceleration, brake pedal command) on the same time base, which needs a trace on simulated
  time (lockstep or in-process: the truth's time is simulated).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from aeb_hil.bus.errors import HilError
from aeb_hil.bus.mf4 import Mf4Writer, require_asammdf, time_origin_s

#: run JSON series -> (MDF channel, unit, comment)
TRUTH_CHANNELS: dict[str, tuple[str, str, str]] = {
    "ego_speed_mps": ("Truth.ego_speed", "m/s", "ego speed over ground (plant)"),
    "ego_front_to_conflict_m": (
        "Truth.ego_front_to_conflict",
        "m",
        "ego front to the conflict point along the ego path (negative: past it)",
    ),
    "decel_request_mps2": ("Truth.decel_request", "m/s^2", "DecelRequest the plant applied"),
    "ego_decel_mps2": ("Truth.ego_decel", "m/s^2", "actual ego deceleration (plant)"),
    "brake_pedal_cmd": ("Truth.brake_pedal_cmd", "", "BrakePedalCmd the plant applied, 0..1"),
}


def _truth_signals(path: Path) -> list[Any]:
    import numpy as np
    from asammdf import Signal

    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise HilError(f"{path}: not a result JSON ({exc})") from None
    series = record.get("series") if isinstance(record, dict) else None
    if not isinstance(series, dict) or "t_s" not in series:
        raise HilError(f"{path}: no time series (write it with hil run --json)")
    t = np.asarray(series["t_s"], dtype=float)
    signals = []
    for key, (name, unit, comment) in TRUTH_CHANNELS.items():
        if key not in series:
            continue
        values = np.asarray(series[key], dtype=float)
        if values.shape != t.shape:
            raise HilError(f"{path}: series {key!r} and t_s differ in length")
        signals.append(Signal(values, t, name=name, unit=unit, comment=comment))
    return signals


def convert(
    source: Path,
    output: Path,
    *,
    dbcs: Sequence[Path] = (),
    truth: Path | None = None,
    decode: bool = False,
) -> dict[str, Any]:
    """Write ``source`` (any trace format) to ``output`` (.mf4); returns a small summary."""
    from aeb_hil.hil_runner.trace import read_trace

    require_asammdf()
    from asammdf import MDF

    if output.suffix.lower() != ".mf4":
        raise HilError(f"{output}: the output of hil trace convert is an .mf4 file")
    if truth is not None and not decode:
        raise HilError("--truth needs --decode (the truth goes next to the decoded signals)")
    messages = list(read_trace(source))
    if not messages:
        raise HilError(f"{source}: no frames")
    origin = time_origin_s(messages[0].timestamp or 0.0)
    if truth is not None and origin != 0.0:
        raise HilError(
            f"{source}: stamped with wall-clock time; --truth needs a trace on simulated time "
            "(hil run --mode lockstep or inprocess)"
        )
    truth_signals = _truth_signals(truth) if truth is not None else []
    raw_target = output
    with tempfile.TemporaryDirectory() as tmp:
        if decode:
            raw_target = Path(tmp) / "raw.mf4"
        writer = Mf4Writer(raw_target)
        try:
            for msg in messages:
                writer.on_message_received(msg)
        finally:
            writer.stop()
        channels = 0
        if decode:
            with MDF(raw_target) as raw:
                database: dict[Any, Any] = {"CAN": [(str(dbc), 0) for dbc in dbcs]}
                # physical values, not VAL_ labels: a measurement channel is a number
                decoded = raw.extract_bus_logging(database)
                start_time = raw.header.start_time
            if not decoded.groups:
                raise HilError(f"{source}: no frame of it is in the DBC files")
            if truth_signals:
                decoded.append(truth_signals, comment="aeb-hil ground truth (plant)")
            channels = sum(len(g.channels) - 1 for g in decoded.groups)  # minus the time channel
            # the raw frames stay in the file next to their decoded signals
            both = MDF.stack([MDF(raw_target), decoded], version="4.10")
            both.header.start_time = start_time
            both.save(output, overwrite=True)
            both.close()
            decoded.close()
    end = messages[-1].timestamp or 0.0
    return {
        "frames": len(messages),
        "duration_s": round(max(end - (messages[0].timestamp or 0.0), 0.0), 6),
        "channels": channels,
        "truth_channels": len(truth_signals),
        "time_origin_s": origin,
    }
