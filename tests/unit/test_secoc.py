"""SecOC-style V2X authentication: MAC, freshness, replay, keys from configuration."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.dbc.secoc import (
    FRESHNESS_BITS,
    KEY_ENV,
    KEY_FILE_ENV,
    RX_RESERVE,
    AuthStatus,
    AuthTarget,
    FreshnessStore,
    SecOcReceiver,
    SecOcSender,
    load_key,
    mac32,
    write_key_file,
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
    path.chmod(0o644)
    with pytest.raises(ValueError, match="readable by others"):  # issue 13: 0600 key files only
        load_key(path)
    path.chmod(0o600)
    assert load_key(path) == bytes([0xAB] * 16)
    monkeypatch.setenv(KEY_FILE_ENV, str(path))  # the file wins over the variable
    assert load_key() == bytes([0xAB] * 16)
    monkeypatch.delenv(KEY_FILE_ENV)
    monkeypatch.setenv(KEY_ENV, "not-hex")
    with pytest.raises(ValueError, match="not hex"):
        load_key()
    monkeypatch.setenv(KEY_ENV, "00" * 8)
    with pytest.raises(ValueError, match="16 bytes"):
        load_key()


def test_a_forward_freshness_with_a_bad_mac_after_a_good_message_is_rejected_not_raised() -> None:
    """Issue 13.1: after one authentic message, an authenticator whose freshness lies ahead and
    whose MAC is junk made the replay check compute a negative freshness (OverflowError): one
    forged frame killed the ECU."""
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    auth = tx.authenticate(AuthTarget.FRICTION_MAP, PAYLOAD)
    assert rx.verify(AuthTarget.FRICTION_MAP, PAYLOAD, auth["Freshness"], auth["Mac"]).value == "ok"
    status = rx.verify(AuthTarget.FRICTION_MAP, PAYLOAD, 100, 0xDEADBEEF)
    assert status is AuthStatus.BAD_MAC
    assert rx.rejected == {"bad-mac": 1}


@given(
    target=st.integers(min_value=-5, max_value=300),
    payloads=st.one_of(st.none(), st.binary(max_size=24)),
    freshness=st.integers(min_value=-(1 << 40), max_value=1 << 40),
    mac=st.integers(min_value=-(1 << 40), max_value=1 << 40),
    accept_first=st.booleans(),
)
@settings(max_examples=500, deadline=None)
def test_verify_never_raises(
    target: int, payloads: bytes | None, freshness: int, mac: int, accept_first: bool
) -> None:
    tx, rx = SecOcSender(KEY), SecOcReceiver(KEY)
    if accept_first:
        auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
        rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"])
    status = rx.verify(target, payloads, freshness, mac)  # type: ignore[arg-type]
    assert isinstance(status, AuthStatus)
    assert status is not AuthStatus.OK or (payloads is not None and 0 <= mac < 1 << 32)


def test_a_key_file_written_for_the_nodes_is_private(tmp_path: Path) -> None:
    path = write_key_file(KEY, tmp_path)
    assert path.stat().st_mode & 0o777 == 0o600
    assert load_key(path) == KEY
    assert KEY.hex() not in path.name


def test_freshness_survives_a_restart_and_a_replay_of_the_last_run_is_rejected(
    tmp_path: Path,
) -> None:
    """Issue 13.2: with a key that is configuration, messages recorded in run A and replayed
    into run B (new sender, new receiver, same key) are rejected 100 %."""
    recorded = []
    tx, rx = (
        SecOcSender(KEY, FreshnessStore(KEY, tmp_path)),
        SecOcReceiver(KEY, store=FreshnessStore(KEY, tmp_path)),
    )
    for n in range(30):  # run A
        payload = PAYLOAD + bytes([n])
        auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, payload)
        recorded.append((payload, auth))
        assert (
            rx.verify(AuthTarget.REMOTE_VEHICLE, payload, auth["Freshness"], auth["Mac"]).value
            == "ok"
        )
    tx, rx = (
        SecOcSender(KEY, FreshnessStore(KEY, tmp_path)),
        SecOcReceiver(KEY, store=FreshnessStore(KEY, tmp_path)),
    )
    for payload, auth in recorded:  # run B, replayed
        status = rx.verify(AuthTarget.REMOTE_VEHICLE, payload, auth["Freshness"], auth["Mac"])
        assert status is not AuthStatus.OK
    assert rx.accepted == 0 and sum(rx.rejected.values()) == 30
    auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)  # run B's own traffic verifies
    assert (
        rx.verify(AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"]).value == "ok"
    )


def test_without_a_store_the_counter_restarts_and_a_replay_would_pass(tmp_path: Path) -> None:
    """The attack the store defeats (the control of the test above)."""
    tx = SecOcSender(KEY)
    auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)
    fresh_receiver = SecOcReceiver(KEY)
    assert (
        fresh_receiver.verify(
            AuthTarget.REMOTE_VEHICLE, PAYLOAD, auth["Freshness"], auth["Mac"]
        ).value
        == "ok"
    )


def test_the_store_file_is_private_and_names_no_key(tmp_path: Path) -> None:
    store = FreshnessStore(KEY, tmp_path)
    start = store.reserve()
    assert store.reserve() == start + (1 << 20)
    assert store.path.stat().st_mode & 0o777 == 0o600
    assert KEY.hex() not in store.path.read_text() and KEY.hex() not in store.path.name


def _verify(rx: SecOcReceiver, auth: dict[str, int], payload: bytes = PAYLOAD) -> AuthStatus:
    return rx.verify(AuthTarget.REMOTE_VEHICLE, payload, auth["Freshness"], auth["Mac"])


def test_the_receiver_writes_its_store_once_per_reserve_not_per_message(tmp_path: Path) -> None:
    """Issue 14: one store write (lock, read, rename: ~0.5-0.8 ms) per accepted message sat in
    the ECU's receive path; written ahead by RX_RESERVE values it is one per RX_RESERVE."""
    tx = SecOcSender(KEY, FreshnessStore(KEY, tmp_path))
    rx = SecOcReceiver(KEY, store=FreshnessStore(KEY, tmp_path))
    messages = 10 * RX_RESERVE
    for _ in range(messages):
        assert _verify(rx, tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)) is AuthStatus.OK
    assert rx.accepted == messages
    assert rx.store_writes == messages // RX_RESERVE
    # what the store holds is never below what was accepted
    stored = FreshnessStore(KEY, tmp_path).accepted()[int(AuthTarget.REMOTE_VEHICLE)]
    assert rx.last[int(AuthTarget.REMOTE_VEHICLE)] <= stored <= tx.freshness + RX_RESERVE


@given(crash_after=st.integers(min_value=1, max_value=3 * RX_RESERVE))
@settings(max_examples=25, deadline=None)
def test_after_a_crash_nothing_accepted_before_it_verifies_again(
    crash_after: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """Written ahead, the store still bounds every accepted value at any moment: a receiver
    killed after any message and started again refuses every one of them (replays)."""
    directory = tmp_path_factory.mktemp("store")
    tx = SecOcSender(KEY, FreshnessStore(KEY, directory))
    rx = SecOcReceiver(KEY, store=FreshnessStore(KEY, directory))
    seen = []
    for n in range(crash_after):
        payload = PAYLOAD + bytes([n % 256])
        auth = tx.authenticate(AuthTarget.REMOTE_VEHICLE, payload)
        assert _verify(rx, auth, payload) is AuthStatus.OK
        seen.append((payload, auth))
    restarted = SecOcReceiver(KEY, store=FreshnessStore(KEY, directory))  # no close: a crash
    for payload, auth in seen:
        assert _verify(restarted, auth, payload) is not AuthStatus.OK
    assert restarted.accepted == 0


def test_a_restarted_receiver_refuses_at_most_the_reserve_of_a_sender_that_kept_going(
    tmp_path: Path,
) -> None:
    """The price of writing ahead: the ECU restarts, the gateway does not; its next values up
    to the stored bound are refused as not newer (at most RX_RESERVE), then all verify."""
    tx = SecOcSender(KEY, FreshnessStore(KEY, tmp_path))
    rx = SecOcReceiver(KEY, store=FreshnessStore(KEY, tmp_path))
    for _ in range(5):
        assert _verify(rx, tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD)) is AuthStatus.OK
    restarted = SecOcReceiver(KEY, store=FreshnessStore(KEY, tmp_path))
    statuses = [
        _verify(restarted, tx.authenticate(AuthTarget.REMOTE_VEHICLE, PAYLOAD))
        for _ in range(RX_RESERVE + 10)
    ]
    refused = statuses.index(AuthStatus.OK)
    assert 0 < refused <= RX_RESERVE
    assert set(statuses[:refused]) == {AuthStatus.REPLAYED}
    assert set(statuses[refused:]) == {AuthStatus.OK}
