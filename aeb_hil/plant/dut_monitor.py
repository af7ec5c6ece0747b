"""What the plant notices about the device under test and about the bench itself (pure).

:class:`DutMonitor` watches the DUT's frames (the ``AEB_*`` messages of ``vehicle.dbc``) as the
plant receives them and the freshness of ``AEB_BrakeRequest`` at every step. A fault is any of
(docs/dut-contract.md, "Faults and verdicts"):

- ``silent-at-start``: no valid ``AEB_BrakeRequest`` within the start window;
- ``timeout``: a valid ``AEB_BrakeRequest`` was followed by none for more than the command
  timeout (3 periods, 30 ms);
- ``hung``: such a silence lasted :data:`HUNG_AFTER_NS` or longer (the runner reports
  ``exited`` instead when the DUT's process ended);
- ``e2e``: a DUT frame failed its CRC or its alive counter (repeated: a frozen counter;
  wrong sequence: a jump of more than 3);
- ``range``: a DUT frame with a signal outside its DBC range, or the wrong length.

Each kind is reported once, at its first occurrence, with a count of occurrences.

:class:`BenchMonitor` collects what makes a run INVALID: a frame received on an ID only the
plant sends (another sender of the bench's frames), a second sender of the DUT's brake request
(more frames than ticks), a lockstep answer for another run.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from aeb_hil.bus.clock import NS_PER_MS, ns_to_s
from aeb_hil.dbc.codec import E2EStatus

HUNG_AFTER_NS = 200 * NS_PER_MS  # a silence this long is a hang, not a lost frame or two
_E2E_FAULTS = {
    E2EStatus.BAD_CRC: "bad CRC",
    E2EStatus.REPEATED: "repeated alive counter (frozen?)",
    E2EStatus.WRONG_SEQUENCE: "alive counter jumped by more than 3",
}
_RANGE_FAULTS = {
    E2EStatus.BAD_VALUE: "a signal outside its DBC range",
    E2EStatus.BAD_LENGTH: "wrong DLC",
}


@dataclass
class Fault:
    """One kind of DUT fault: when it first happened, how often, what it was."""

    kind: str
    t_s: float
    detail: str
    count: int = 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "t_s": round(self.t_s, 6),
            "kind": self.kind,
            "count": self.count,
            "detail": self.detail,
        }


@dataclass
class DutMonitor:
    """Faults of the DUT, from its frames and the freshness of its brake request."""

    command_timeout_ns: int
    start_window_ns: int  # the first AEB_BrakeRequest must come within this
    faults: dict[str, Fault] = field(default_factory=dict)
    reasons: Counter[str] = field(default_factory=Counter)
    first_command_ns: int | None = None
    _stale_since_ns: int | None = None

    def add_fault(self, kind: str, now_ns: int, detail: str) -> None:
        """Record a fault of ``kind`` at ``now_ns`` (the first one; later ones are counted)."""
        self._add(kind, now_ns, detail)

    def _add(self, kind: str, now_ns: int, detail: str) -> None:
        fault = self.faults.get(kind)
        if fault is None:
            self.faults[kind] = Fault(kind, ns_to_s(now_ns), detail)
        else:
            fault.count += 1

    def on_frame(self, name: str, status: E2EStatus, now_ns: int) -> None:
        """A DUT frame was received with this E2E status."""
        if status in _E2E_FAULTS:
            self.reasons[status.value] += 1
            self._add("e2e", now_ns, f"{name}: {_E2E_FAULTS[status]}")
        elif status in _RANGE_FAULTS:
            self.reasons[status.value] += 1
            self._add("range", now_ns, f"{name}: {_RANGE_FAULTS[status]}")

    def on_command(self, now_ns: int) -> None:
        """A valid AEB_BrakeRequest was received."""
        if self.first_command_ns is None:
            self.first_command_ns = now_ns

    def check(self, now_ns: int, fresh: bool) -> None:
        """Per plant step: is the brake request fresh?"""
        if self.first_command_ns is None:
            if now_ns > self.start_window_ns and "silent-at-start" not in self.faults:
                self._add(
                    "silent-at-start",
                    now_ns,
                    f"no valid AEB_BrakeRequest within {ns_to_s(self.start_window_ns):g} s "
                    "of the start",
                )
            return
        if fresh:
            self._stale_since_ns = None
            return
        if self._stale_since_ns is None:
            self._stale_since_ns = now_ns
            self._add(
                "timeout",
                now_ns,
                f"no valid AEB_BrakeRequest for more than {self.command_timeout_ns // NS_PER_MS} "
                "ms; the brakes fell back to the driver",
            )
        elif now_ns - self._stale_since_ns >= HUNG_AFTER_NS:
            if "hung" not in self.faults:
                self._add(
                    "hung",
                    self._stale_since_ns,
                    f"silent for {HUNG_AFTER_NS // NS_PER_MS} ms or more",
                )

    def as_list(self) -> list[dict[str, Any]]:
        return [f.as_dict() for f in sorted(self.faults.values(), key=lambda f: f.t_s)]


@dataclass
class BenchMonitor:
    """Reasons why the bench itself could not run the scenario as specified."""

    reasons: dict[str, str] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)

    def add(self, key: str, text: str) -> None:
        self.counts[key] += 1
        self.reasons.setdefault(key, text)

    def as_list(self) -> list[str]:
        return [
            f"{text} ({self.counts[key]} times)" if self.counts[key] > 1 else text
            for key, text in self.reasons.items()
        ]
