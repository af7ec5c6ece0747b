"""The CI-sized run of the frame fuzzer (10^5 adversarial frames; benchmarks/fuzz_ecu.py runs
10^6): no crash, no dead receive thread, no deceleration request without a real threat, and
every rejected frame counted by reason."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz_ecu.py"
_SPEC = importlib.util.spec_from_file_location("fuzz_ecu", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
fuzz = importlib.util.module_from_spec(_SPEC)
sys.modules["fuzz_ecu"] = fuzz  # dataclasses look their module up there
_SPEC.loader.exec_module(fuzz)


@pytest.mark.parametrize("system", ["radar", "type-a"])
def test_100k_fuzzed_frames_no_crash_no_phantom_braking(system: str) -> None:
    report = fuzz.fuzz_ecu(100_000, seed=7, system=system)
    assert report.notifier_exception is None
    assert report.frames_fuzzed >= 100_000
    assert report.braking_ticks == 0 and report.max_decel_request_mps2 == 0.0
    assert report.ticks > 500
    rejected = report.rejected_by_reason
    for reason in ("bad-crc", "unknown-id", "bad-length", "error-frame", "remote-frame"):
        assert rejected.get(reason, 0) > 0, reason
    assert rejected.get("wrong-sequence", 0) + rejected.get("repeated", 0) > 0
    # issue 13: with a key and authentic V2X traffic accepted, forged, junk and replayed
    # authenticators are rejected by reason, and none kills the receive thread
    assert report.secoc_accepted > 0
    assert report.secoc_rejected_by_reason.get("bad-mac", 0) > 0
    assert report.fuzz_by_kind.get("v2x-forged", 0) > 0 and report.fuzz_by_kind.get("hil", 0) > 0
