"""Message authentication of the V2X gateway frames, in the spirit of AUTOSAR SecOC.

The 5G gateway follows the frames of one V2X message with its authenticator frame
(``V2X_RemotePos`` + ``V2X_RemoteMotion`` with ``V2X_RemoteAuth``, ``V2X_FrictionMap`` with
``V2X_MapAuth``), carrying:

- ``Freshness``: the low 24 bits of a 64-bit freshness counter of the gateway (+1 per
  authenticated message);
- ``Mac``: HMAC-SHA256 truncated to 32 bits over
  ``data ID (AuthTarget, 1 byte) || payloads of the authenticated frames || full freshness (8 B)``.

The receiver rebuilds the full freshness from its last accepted value (the smallest value
> last whose low 24 bits match), checks it lies within ``window`` of the last one, and checks the
MAC over exactly the payloads it holds. A bad MAC, a freshness that is not newer (replay) or too
far ahead is rejected and counted. Keys come from configuration: the environment variable
``AEB_HIL_V2X_KEY`` (hex) or a key file; the runner makes a random key for each run and gives it
to the gateway (plant) and the ECU. A node without a key cannot verify anything, so it never
uses V2X data.
"""

from __future__ import annotations

import hashlib
import hmac
import os
from collections import Counter
from enum import Enum
from pathlib import Path

from aeb_hil.dbc.enums import AuthTarget

KEY_ENV = "AEB_HIL_V2X_KEY"
FRESHNESS_BITS = 24
MAC_BITS = 32
#: AuthTarget -> its authenticator message
AUTH_FRAME = {AuthTarget.REMOTE_VEHICLE: "V2X_RemoteAuth", AuthTarget.FRICTION_MAP: "V2X_MapAuth"}
#: AuthTarget -> the frames it covers, in the order their payloads enter the MAC
AUTHENTICATED: dict[AuthTarget, tuple[str, ...]] = {
    AuthTarget.REMOTE_VEHICLE: ("V2X_RemotePos", "V2X_RemoteMotion"),
    AuthTarget.FRICTION_MAP: ("V2X_FrictionMap",),
}
AUTHENTICATED_FRAMES = frozenset(name for names in AUTHENTICATED.values() for name in names)
_FV_MASK = (1 << FRESHNESS_BITS) - 1

__all__ = [
    "AUTHENTICATED",
    "AUTHENTICATED_FRAMES",
    "AUTH_FRAME",
    "KEY_ENV",
    "AuthStatus",
    "AuthTarget",
    "SecOcReceiver",
    "SecOcSender",
    "load_key",
    "mac32",
]


class AuthStatus(Enum):
    OK = "ok"
    BAD_MAC = "bad-mac"
    REPLAYED = "replayed"  # freshness not newer than the last accepted one
    TOO_NEW = "freshness-out-of-window"
    NO_KEY = "no-key"
    NOTHING_TO_AUTHENTICATE = "no-payload"  # an authenticator without the frames it covers


def load_key(key_file: str | Path | None = None) -> bytes | None:
    """The V2X key from ``key_file`` (hex text) or ``$AEB_HIL_V2X_KEY`` (hex); None if neither."""
    text: str | None = None
    if key_file is not None:
        try:
            text = Path(key_file).read_text().strip()
        except OSError as exc:
            raise ValueError(f"{key_file}: cannot read V2X key: {exc.strerror}") from None
    else:
        text = os.environ.get(KEY_ENV)
    if not text:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        source = key_file or f"${KEY_ENV}"
        raise ValueError(f"{source}: V2X key is not hex") from None
    if len(key) < 16:
        raise ValueError("V2X key: at least 16 bytes (128 bits) are required")
    return key


def mac32(key: bytes, target: AuthTarget, payloads: bytes, freshness: int) -> int:
    """Truncated HMAC-SHA256 (the most significant 32 bits, as SecOC truncates)."""
    data = bytes([int(target)]) + payloads + freshness.to_bytes(8, "big")
    digest = hmac.new(key, data, hashlib.sha256).digest()
    return int.from_bytes(digest[: MAC_BITS // 8], "big")


class SecOcSender:
    """The gateway side: one freshness counter for all authenticated messages."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.freshness = 0

    def authenticate(self, target: AuthTarget, payloads: bytes) -> dict[str, int]:
        """Signals of the authenticator frame for ``payloads`` (concatenated frame data)."""
        self.freshness += 1
        return {
            "AuthTarget": int(target),
            "Freshness": self.freshness & _FV_MASK,
            "Mac": mac32(self.key, target, payloads, self.freshness),
        }


class SecOcReceiver:
    """The ECU side: last accepted freshness per target, counts of rejections by reason."""

    def __init__(self, key: bytes | None, window: int = 1 << 16) -> None:
        self.key = key
        self.window = window
        self.last: dict[AuthTarget, int] = {}
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def verify(
        self, target: AuthTarget, payloads: bytes | None, freshness_low: int, mac: int
    ) -> AuthStatus:
        status = self._verify(target, payloads, freshness_low, mac)
        if status is AuthStatus.OK:
            self.accepted += 1
        else:
            self.rejected[status.value] += 1
        return status

    def _verify(
        self, target: AuthTarget, payloads: bytes | None, freshness_low: int, mac: int
    ) -> AuthStatus:
        if self.key is None:
            return AuthStatus.NO_KEY
        if payloads is None:
            return AuthStatus.NOTHING_TO_AUTHENTICATE
        last = self.last.get(target, 0)
        candidate = (last & ~_FV_MASK) | (freshness_low & _FV_MASK)
        if candidate <= last:
            candidate += 1 << FRESHNESS_BITS
        expected = mac32(self.key, target, payloads, candidate)
        if not hmac.compare_digest(expected.to_bytes(4, "big"), int(mac).to_bytes(4, "big")):
            # a MAC that matches an older freshness is a replay of an authentic message
            if last and mac32(self.key, target, payloads, candidate - (1 << FRESHNESS_BITS)) == mac:
                return AuthStatus.REPLAYED
            return AuthStatus.BAD_MAC
        if candidate - last > self.window:
            return AuthStatus.TOO_NEW
        self.last[target] = candidate
        return AuthStatus.OK
