"""Tests on a real SocketCAN vcan0. Outside a machine with vcan0 they skip with the reason;
inside ``hil vm`` (AEB_HIL_IN_VM=1) or with AEB_HIL_REQUIRE_VCAN=1 a missing vcan0 fails them,
so a CI run that skipped them cannot pass."""

from __future__ import annotations

import os

import pytest

from aeb_hil.bus.config import vcan_available


@pytest.fixture(autouse=True)
def require_vcan() -> None:
    if vcan_available():
        return
    if os.environ.get("AEB_HIL_IN_VM") == "1" or os.environ.get("AEB_HIL_REQUIRE_VCAN") == "1":
        pytest.fail("vcan0 is required here but does not exist")
    pytest.skip("needs a real vcan0: run inside `hil vm -- pytest tests/vcan` (docs/ci-vcan.md)")
