"""The fast codec path gives byte-for-byte what cantools gives, for every message."""

from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.dbc.codec import CHECKSUM_SIGNAL, COUNTER_SIGNAL, DEFAULT_DBCS, Codec, DbcError

CODEC = Codec()
RX = Codec()
MESSAGES = [m for m in CODEC.messages]


def _value(sig: cantools.database.Signal) -> st.SearchStrategy[float]:
    lo, hi = float(sig.minimum), float(sig.maximum)
    if sig.scale == 1 and sig.offset == 0:
        return st.integers(math.ceil(lo), math.floor(hi)).map(float)
    return st.floats(lo, hi, allow_nan=False)


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_encode_matches_cantools(msg: cantools.database.Message, data: st.DataObject) -> None:
    values = {s.name: data.draw(_value(s), label=s.name) for s in msg.signals}
    if CODEC.is_protected(msg.name):
        values.pop(CHECKSUM_SIGNAL)
        values.pop(COUNTER_SIGNAL)
    ours = CODEC.encode(msg.name, values)
    reference = dict(values)
    if CODEC.is_protected(msg.name):
        reference[COUNTER_SIGNAL] = ours.data[1] & 0x0F
        reference[CHECKSUM_SIGNAL] = ours.data[0]
    expected = msg.encode(reference, scaling=True, padding=False, strict=True)
    assert bytes(ours.data) == bytes(expected)
    RX.reset_rx()
    decoded = RX.decode(ours)
    assert decoded is not None and decoded.fresh
    reference_decoded = msg.decode(bytes(ours.data), decode_choices=False)
    assert dict(decoded.signals) == pytest.approx(dict(reference_decoded))


@pytest.mark.parametrize("path", DEFAULT_DBCS, ids=lambda p: p.name)
def test_out_of_range_raises_like_strict_cantools(path) -> None:
    db = cantools.database.load_file(str(path))
    for msg in db.messages:
        for sig in msg.signals:
            if sig.name in (CHECKSUM_SIGNAL, COUNTER_SIGNAL):
                continue
            values = {s.name: float(s.minimum) for s in msg.signals}
            values[sig.name] = float(sig.maximum) + max(1.0, abs(float(sig.scale)))
            with pytest.raises(DbcError, match=sig.name):
                CODEC.encode(msg.name, values)
