"""Message authentication of the V2X gateway frames, in the spirit of AUTOSAR SecOC.

The 5G gateway follows the frames of one V2X message with its authenticator frame
(``V2X_RemotePos`` + ``V2X_RemoteMotion`` with ``V2X_RemoteAuth``, ``V2X_FrictionMap`` with
``V2X_MapAuth``), carrying:

- ``Freshness``: the low 24 bits of a 64-bit freshness value of the gateway (+1 per
  authenticated message);
- ``Mac``: HMAC-SHA256 truncated to 32 bits over
  ``data ID (AuthTarget, 1 byte) || payloads of the authenticated frames || full freshness (8 B)``.

The receiver rebuilds the full freshness from its last accepted value (the smallest value
> last whose low 24 bits match), checks it lies within ``window`` of the last one, and checks the
MAC over exactly the payloads it holds. A bad MAC, a freshness that is not newer (replay) or too
far ahead is rejected and counted; :meth:`SecOcReceiver.verify` never raises, whatever it is
given.

**Freshness across restarts** (a freshness value manager, :class:`FreshnessStore`): with a key
that is configuration (the same key run after run, as in a vehicle), a message recorded in one
run must not verify in the next. The store keeps, per key (by a hash of it, never the key), the
last freshness the receiver accepted and the block of values the sender has reserved, in a
0600 file under ``$XDG_STATE_HOME/aeb-hil/secoc`` (``~/.local/state``), updated atomically
under a lock. A sender reserves :data:`FRESHNESS_BLOCK` values at a time and never reuses a
reserved one, even after a crash; the receiver's window (:data:`DEFAULT_WINDOW`) spans a few
blocks, so a new run's first message is accepted. The receiver, too, writes ahead: before it
accepts a value past what the store holds it stores that value + :data:`RX_RESERVE`, so the
store is written once per ``RX_RESERVE`` values instead of once per message (a write is a lock,
a read and an atomic rename: ~0.5-0.8 ms here, in the ECU's receive path), and what it holds is
never below a value that was accepted, crash or not. The price: a receiver restarted while its
sender keeps going refuses the sender's next values up to the stored bound (at most
``RX_RESERVE``: ~1.6 s of the bench's V2X) as not newer. A random key for each run needs no
store.

**Keys are configuration, by file reference:** ``$AEB_HIL_V2X_KEY_FILE`` or ``--v2x-key-file``
names a hex key file that only its owner may read (mode 0600, checked); ``$AEB_HIL_V2X_KEY``
(the hex key itself) is still read for a key the user provisions in their own environment, but
the bench never puts a key into the environment of the processes it starts.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import hmac
import json
import os
import stat
import tempfile
from collections import Counter
from collections.abc import Iterator
from enum import Enum
from pathlib import Path
from typing import Any

from aeb_hil.dbc.enums import AuthTarget

KEY_ENV = "AEB_HIL_V2X_KEY"  # the hex key itself (a user's own provisioning)
KEY_FILE_ENV = "AEB_HIL_V2X_KEY_FILE"  # a path to a 0600 hex key file (what the bench hands on)
STATE_ENV = "XDG_STATE_HOME"
STORE_ENV = "AEB_HIL_SECOC_STATE"  # where the freshness store lives (the runner: a run's own dir)
FRESHNESS_BITS = 24
MAC_BITS = 32
FRESHNESS_BLOCK = 1 << 20  # values a sender reserves at a time
#: how far past an accepted freshness a receiver's store is written ahead: one write per this
#: many values (not one per message); after a restart at most this many of a sender's values
#: that were never accepted are refused
RX_RESERVE = 32
DEFAULT_WINDOW = 1 << 22  # how far ahead of the last accepted value a freshness may lie
MIN_KEY_BYTES = 16
#: AuthTarget -> its authenticator message
AUTH_FRAME = {AuthTarget.REMOTE_VEHICLE: "V2X_RemoteAuth", AuthTarget.FRICTION_MAP: "V2X_MapAuth"}
#: AuthTarget -> the frames it covers, in the order their payloads enter the MAC
AUTHENTICATED: dict[AuthTarget, tuple[str, ...]] = {
    AuthTarget.REMOTE_VEHICLE: ("V2X_RemotePos", "V2X_RemoteMotion"),
    AuthTarget.FRICTION_MAP: ("V2X_FrictionMap",),
}
AUTHENTICATED_FRAMES = frozenset(name for names in AUTHENTICATED.values() for name in names)
_FV_MASK = (1 << FRESHNESS_BITS) - 1
_FV_MAX = (1 << 64) - 1
_MAC_MAX = (1 << MAC_BITS) - 1

__all__ = [
    "AUTHENTICATED",
    "AUTHENTICATED_FRAMES",
    "AUTH_FRAME",
    "KEY_ENV",
    "KEY_FILE_ENV",
    "STORE_ENV",
    "AuthStatus",
    "AuthTarget",
    "FreshnessStore",
    "SecOcReceiver",
    "SecOcSender",
    "key_id",
    "load_key",
    "mac32",
    "write_key_file",
]


class AuthStatus(Enum):
    OK = "ok"
    BAD_MAC = "bad-mac"
    REPLAYED = "replayed"  # freshness not newer than the last accepted one
    TOO_NEW = "freshness-out-of-window"
    NO_KEY = "no-key"
    NOTHING_TO_AUTHENTICATE = "no-payload"  # an authenticator without the frames it covers
    MALFORMED = "malformed"  # a target, freshness or MAC no authenticator can carry


# --- keys ----------------------------------------------------------------------------------
def _parse_key(text: str, source: str) -> bytes:
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError(f"{source}: V2X key is not hex") from None
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"{source}: V2X key: at least {MIN_KEY_BYTES} bytes (128 bits) required")
    return key


def load_key(key_file: str | Path | None = None) -> bytes | None:
    """The V2X key: ``key_file``, else ``$AEB_HIL_V2X_KEY_FILE``, else ``$AEB_HIL_V2X_KEY``
    (hex); None if none is configured. A key file that others may read is refused."""
    path = key_file if key_file is not None else os.environ.get(KEY_FILE_ENV) or None
    if path is not None:
        path = Path(path)
        try:
            mode = path.stat().st_mode
            text = path.read_text()
        except OSError as exc:
            raise ValueError(f"{path}: cannot read V2X key: {exc.strerror}") from None
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ValueError(f"{path}: V2X key file is readable by others (chmod 600 it)")
        return _parse_key(text, str(path)) if text.strip() else None
    value = os.environ.get(KEY_ENV)
    return _parse_key(value, f"${KEY_ENV}") if value else None


def write_key_file(key: bytes, directory: Path) -> Path:
    """Write ``key`` (hex) to a new 0600 file in ``directory``; returns its path."""
    fd, name = tempfile.mkstemp(prefix="v2x-key-", dir=directory)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, key.hex().encode("ascii"))
    finally:
        os.close(fd)
    return Path(name)


def key_id(key: bytes) -> str:
    """A name for a key that does not reveal it (the store's file name)."""
    return hashlib.sha256(b"aeb-hil secoc key id\0" + key).hexdigest()[:24]


def _store_dir() -> Path:
    explicit = os.environ.get(STORE_ENV)
    if explicit:
        return Path(explicit)
    return Path(os.environ.get(STATE_ENV) or Path.home() / ".local" / "state") / "aeb-hil" / "secoc"


def mac32(key: bytes, target: AuthTarget, payloads: bytes, freshness: int) -> int:
    """Truncated HMAC-SHA256 (the most significant 32 bits, as SecOC truncates)."""
    data = bytes([int(target)]) + payloads + freshness.to_bytes(8, "big")
    digest = hmac.new(key, data, hashlib.sha256).digest()
    return int.from_bytes(digest[: MAC_BITS // 8], "big")


# --- the freshness value manager ------------------------------------------------------------
class FreshnessStore:
    """Freshness state of one key that survives restarts (a 0600 JSON file, locked)."""

    def __init__(self, key: bytes, directory: Path | None = None) -> None:
        base = directory or _store_dir()
        base.mkdir(parents=True, exist_ok=True, mode=0o700)
        self.path = base / f"{key_id(key)}.json"

    @contextlib.contextmanager
    def _locked(self) -> Iterator[dict[str, Any]]:
        lock = self.path.with_suffix(".lock")
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                data = json.loads(self.path.read_text())
                if not isinstance(data, dict):
                    data = {}
            except (OSError, ValueError):
                data = {}
            yield data
            tmp = self.path.with_suffix(".tmp")
            fd_tmp = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd_tmp, "w") as out:
                json.dump(data, out)
            os.replace(tmp, self.path)
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def reserve(self) -> int:
        """The first value of a new block of :data:`FRESHNESS_BLOCK` values for a sender."""
        with self._locked() as data:
            start = max(int(data.get("tx_next", 1)), 1)
            data["tx_next"] = start + FRESHNESS_BLOCK
        return start

    def accepted(self) -> dict[int, int]:
        with self._locked() as data:
            return {int(k): int(v) for k, v in dict(data.get("rx", {})).items()}

    def accept(self, target: int, freshness: int) -> None:
        """A receiver accepted ``freshness`` for ``target`` (monotonic: the larger one stays)."""
        with self._locked() as data:
            rx = dict(data.get("rx", {}))
            rx[str(target)] = max(int(rx.get(str(target), 0)), freshness)
            data["rx"] = rx


class SecOcSender:
    """The gateway side: one freshness counter for all authenticated messages."""

    def __init__(self, key: bytes, store: FreshnessStore | None = None) -> None:
        self.key = key
        self.store = store
        self.freshness = store.reserve() - 1 if store is not None else 0
        self._block_end = self.freshness + 1 + FRESHNESS_BLOCK if store is not None else _FV_MAX

    def authenticate(self, target: AuthTarget, payloads: bytes) -> dict[str, int]:
        """Signals of the authenticator frame for ``payloads`` (concatenated frame data)."""
        self.freshness += 1
        if self.store is not None and self.freshness >= self._block_end:
            self.freshness = self.store.reserve()
            self._block_end = self.freshness + FRESHNESS_BLOCK
        return {
            "AuthTarget": int(target),
            "Freshness": self.freshness & _FV_MASK,
            "Mac": mac32(self.key, target, payloads, self.freshness),
        }


class SecOcReceiver:
    """The ECU side: last accepted freshness per target, counts of rejections by reason."""

    def __init__(
        self,
        key: bytes | None,
        window: int = DEFAULT_WINDOW,
        store: FreshnessStore | None = None,
    ) -> None:
        self.key = key
        self.window = window
        self.store = store
        self.last: dict[int, int] = store.accepted() if store is not None else {}
        #: per target, what the store holds: at least every value accepted (written ahead)
        self._stored: dict[int, int] = dict(self.last)
        self.store_writes = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def verify(
        self, target: AuthTarget | int, payloads: bytes | None, freshness_low: int, mac: int
    ) -> AuthStatus:
        """Check one authenticator; never raises (a failure is a status, counted)."""
        try:
            status = self._verify(target, payloads, freshness_low, mac)
        except Exception:  # defence in depth: no input may kill the receive path
            status = AuthStatus.MALFORMED
        if status is AuthStatus.OK:
            self.accepted += 1
        else:
            self.rejected[status.value] += 1
        return status

    def _verify(
        self, target: AuthTarget | int, payloads: bytes | None, freshness_low: int, mac: int
    ) -> AuthStatus:
        if self.key is None:
            return AuthStatus.NO_KEY
        if payloads is None:
            return AuthStatus.NOTHING_TO_AUTHENTICATE
        valid_target = isinstance(target, int) and target in AUTHENTICATED
        if not valid_target or not 0 <= freshness_low <= _FV_MASK or not 0 <= mac <= _MAC_MAX:
            return AuthStatus.MALFORMED
        target = AuthTarget(target)
        last = self.last.get(int(target), 0)
        candidate = (last & ~_FV_MASK) | freshness_low
        if candidate <= last:
            candidate += 1 << FRESHNESS_BITS
        if candidate > _FV_MAX:
            return AuthStatus.MALFORMED
        expected = mac32(self.key, target, payloads, candidate)
        if not hmac.compare_digest(expected.to_bytes(4, "big"), mac.to_bytes(4, "big")):
            # a MAC that matches an older freshness (same low bits, one wrap back) is a replay
            older = candidate - (1 << FRESHNESS_BITS)
            if 0 < older <= last and mac32(self.key, target, payloads, older) == mac:
                return AuthStatus.REPLAYED
            return AuthStatus.BAD_MAC
        if candidate - last > self.window:
            return AuthStatus.TOO_NEW
        if self.store is not None and candidate > self._stored.get(int(target), 0):
            ahead = min(candidate + RX_RESERVE, _FV_MAX)
            self.store.accept(int(target), ahead)  # stored before the value counts as accepted
            self._stored[int(target)] = ahead
            self.store_writes += 1
        self.last[int(target)] = candidate
        return AuthStatus.OK
