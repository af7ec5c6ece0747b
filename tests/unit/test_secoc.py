"""SecOC-style V2X authentication: MAC, freshness, replay, keys from configuration."""

from __future__ import annotations

from pathlib import Path

import pytest

from aeb_hil.dbc.secoc import (
    FRESHNESS_BITS,
    KEY_ENV,
    AuthStatus,
    AuthTarget,
    SecOcReceiver,
    SecOcSender,
    load_key,
    mac32,
)

KEY = bytes(range(16))
PAYLOAD = bytes(range(16, 32))


def test_authentic_messages_are_accepted_in_order() -> None:
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    for _ in range(5):
        auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
        status = rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"])
        assert status is AuthStatus.OK
    assert rx.accepted == 5 and not rx.rejected


@pytest.mark.parametrize("flip", range(16))
def test_any_payload_change_breaks_the_mac(flip: int) -> None:
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    forged = bytearray(PAYLOAD)
    forged[flip] ^= 0x01
    status = rx.verify(AuthTarget.REMOTE_VEHICLE, bytes(forged), auth["Freshness"], auth["Mac"])
    assert status is AuthStatus.BAD_MAC


def test_a_wrong_key_or_target_is_rejected() -> None:
    auth = SecOcSender(bytes(16)).authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    rx = SecOcReceiver(KEY)
    assert rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"]) is (
        AuthStatus.BAD_MAC
    )
    good = SecOcSender(KEY).authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    assert rx.verify(AuthTarget.FRICTION_MAP, PAYLOAD, good["Freshness"], good["Mac"]) is (
        AuthStatus.BAD_MAC
    )


def test_replays_are_rejected() -> None:
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    old = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    assert rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, old["Freshness"], old["Mac"]).value == "ok"
    new = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    assert rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, new["Freshness"], new["Mac"]).value == "ok"
    for replay in (new, old):
        status = rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, replay["Freshness"], replay["Mac"])
        assert status is AuthStatus.REPLAYED
    assert rx.rejected["replayed"] == 2


def test_freshness_survives_the_wrap_of_its_truncated_field() -> None:
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    tx.freshness = rx.last[AuthTarget.REMOTE_VEHICLE] = (1 << FRESHNESS_BITS) - 2
    for _ in range(4):
        auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
        assert auth["Freshness"] < 1 << FRESHNESS_BITS
        status = rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"])
        assert status is AuthStatus.OK
    assert rx.last[AuthTarget.REMOTE_VEHICLE] == (1 << FRESHNESS_BITS) + 2


def test_freshness_far_ahead_is_rejected() -> None:
    rx = SecOcReceiver(KEY, window=100)
    fv = 5000
    mac = mac32(KEY, AuthTarget.REMOTE_VEHICLE, PAYLOAD, fv)
    assert rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, fv, mac) is AuthStatus.TOO_NEW


def test_without_a_key_nothing_verifies() -> None:
    auth = SecOcSender(KEY).authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    rx = SecOcReceiver(None)
    status = rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"])
    assert status is AuthStatus.NO_KEY


def test_keys_come_from_the_environment_or_a_file(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    assert load_key() is None
    monkeypatch.setenv(KEY_ENV, KEY.hex())
    assert load_key() == KEY
    path = tmp_path / "v2x.key"
    path.write_text("ab" * 16 + "\n")
    assert load_key(path) == bytes([0xAB] * 16)
    monkeypatch.setenv(KEY_ENV, "not-hex")
    with pytest.raises(ValueError, match="not hex"):
        load_key()
    monkeypatch.setenv(KEY_ENV, "00" * 8)
    with pytest.raises(ValueError, match="16 bytes"):
        load_key()
