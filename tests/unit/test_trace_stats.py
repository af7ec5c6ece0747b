"""``trace_stats`` realtime figures on synthetic traces built with the codec: period percentiles,
share of periods within 5 % of the DBC cycle time, the ECU's request period, reaction latency and
input-to-output latency; and how ``hil trace stats`` shows them."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from aeb_hil.dbc.codec import DEFAULT_DBCS, Codec
from aeb_hil.hil_runner.cli import main
from aeb_hil.hil_runner.trace import (
    PERIOD_TOLERANCE,
    EcuStats,
    MessageStats,
    TraceStats,
    format_stats,
    stats_codec,
    stats_json,
    trace_stats,
    trace_writer,
)

T0_S = 100.0  # small: float64 resolves 1e-12 s here


def _speed(codec: Codec, t_s: float) -> can.Message:
    signals = {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": 13.9}
    return codec.encode("ESC_VehicleSpeed", signals, timestamp=t_s)


def _request(codec: Codec, t_s: float, active: bool) -> can.Message:
    signals = {
        "BrakeRequestActive": int(active),
        "ThrottleCut": int(active),
        "WarningRequest": int(active),
        "DecelRequest": 5.0 if active else 0.0,
        "BrakePedalCmd": 0.4 if active else 0.0,
        "AebState": "Braking" if active else "Standby",
        "AebStage": "LevelA" if active else "None",
        "ActiveSystem": "Radar" if active else "None",
        "ActuationMode": "Pedal",
    }
    return codec.encode("AEB_BrakeRequest", signals, timestamp=t_s)


def _radar(codec: Codec, t_s: float, valid: bool = True, name: str = "RadarF_Obj0") -> can.Message:
    signals = {
        "ObjValid": int(valid),
        "ObjId": 1 if valid else 0,
        "DistLong": 20.0 if valid else 0.0,
        "DistLat": 0.0,
        "VrelLong": -10.0 if valid else 0.0,
        "VrelLat": 0.0,
    }
    return codec.encode(name, signals, timestamp=t_s)


def _v2x(codec: Codec, t_s: float) -> can.Message:
    return codec.encode(
        "V2X_RemotePos", {"VehicleId": 1, "PosX": 0.0, "PosY": -20.0}, timestamp=t_s
    )


def _stats(msgs: list[can.Message]) -> TraceStats:
    return trace_stats(sorted(msgs, key=lambda m: m.timestamp), stats_codec(DEFAULT_DBCS))


def _ecu(msgs: list[can.Message]) -> EcuStats:
    ecu = _stats(msgs).ecu
    assert ecu is not None
    return ecu


def _by_name(stats: TraceStats, name: str) -> MessageStats:
    (row,) = [m for m in stats.messages if m.name == name]
    return row


def _times(intervals_ms: list[float]) -> list[float]:
    times = [T0_S]
    for dt in intervals_ms:
        times.append(times[-1] + dt / 1000.0)
    return times


# --- periods ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("interval_ms", "on_time"),
    [
        (10.0, True),
        (10.5, True),  # exactly 5 % late: on time
        (10.51, False),
        (9.5, True),  # exactly 5 % early
        (9.49, False),
        (20.0, False),  # a lost frame doubles the period
    ],
)
def test_one_period_on_time_at_the_5_percent_boundary(
    codec: Codec, interval_ms: float, on_time: bool
) -> None:
    assert PERIOD_TOLERANCE == 0.05
    speed = _by_name(_stats([_speed(codec, t) for t in _times([interval_ms])]), "ESC_VehicleSpeed")
    assert speed.within_tolerance == (1.0 if on_time else 0.0)


def test_period_percentiles_and_share_by_hand(codec: Codec) -> None:
    intervals_ms = [10.0, 10.4, 9.6, 11.0, 10.0, 8.0, 10.2, 10.0, 10.0, 30.0]
    speed = _by_name(_stats([_speed(codec, t) for t in _times(intervals_ms)]), "ESC_VehicleSpeed")
    # on time: all but 11.0, 8.0, 30.0 -> 7 of 10
    assert speed.within_tolerance == pytest.approx(0.7)
    ordered = sorted(intervals_ms)  # 8, 9.6, 10, 10, 10, 10, 10.2, 10.4, 11, 30
    assert speed.period_p50_s == pytest.approx(0.010, abs=1e-9)
    # p99 by linear interpolation between the two largest: 11 + 0.91 * (30 - 11)
    assert speed.period_p99_s == pytest.approx((ordered[8] + 0.91 * (30.0 - 11.0)) / 1000, abs=1e-9)
    assert speed.period_max_s == pytest.approx(0.030, abs=1e-9)
    assert speed.mean_period_s == pytest.approx(sum(intervals_ms) / 10 / 1000)


def test_a_message_without_a_cycle_time_has_periods_but_no_share(codec: Codec) -> None:
    msgs = [codec.encode("HIL_Tick", {"Step": k, "RunId": 0}, timestamp=T0_S + k) for k in (0, 1)]
    tick = _by_name(_stats(msgs), "HIL_Tick")
    if tick.cycle_time_s is None:
        assert tick.within_tolerance is None
    assert tick.period_max_s == pytest.approx(1.0)


def test_a_single_frame_has_no_period(codec: Codec) -> None:
    speed = _by_name(_stats([_speed(codec, T0_S)]), "ESC_VehicleSpeed")
    assert speed.period_p99_s is None and speed.within_tolerance is None


# --- the ECU: request period and reaction ------------------------------------------------------
def test_no_request_in_the_trace_means_no_ecu_figures(codec: Codec) -> None:
    assert _stats([_speed(codec, T0_S), _speed(codec, T0_S + 0.01)]).ecu is None


def _requests(
    codec: Codec, n: int, active_from: int | None, t0_s: float = T0_S
) -> list[can.Message]:
    return [
        _request(codec, t0_s + k * 0.010, active_from is not None and k >= active_from)
        for k in range(n)
    ]


def test_request_period_p99_and_share(codec: Codec) -> None:
    times = _times([10.0] * 98 + [13.0])  # 99 intervals, one 3 ms late
    msgs = [_request(codec, t, False) for t in times]
    ecu = _stats(msgs).ecu
    assert ecu is not None
    assert ecu.requests == 100
    assert ecu.within_tolerance == pytest.approx(98 / 99)
    # p99 of 99 intervals: index 0.99 * 98 = 97.02 -> 10 + 0.02 * 3 ms
    assert ecu.period_p99_s == pytest.approx(0.01006, abs=1e-9)
    assert ecu.reactions == ()
    assert ecu.latency_p99_s is None


def test_direct_reaction_latency(codec: Codec) -> None:
    # requests at 0, 10, ..., 90 ms; active from 50 ms; the radar frame came at 47.3 ms
    msgs = [*_requests(codec, 10, active_from=5), _radar(codec, T0_S + 0.0473)]
    ecu = _stats(msgs).ecu
    assert ecu is not None
    (reaction,) = ecu.reactions
    assert reaction.input_name == "RadarF_Obj0"
    assert reaction.direct
    assert reaction.request_time_s == pytest.approx(T0_S + 0.050)
    assert reaction.latency_s == pytest.approx(0.0027, abs=1e-9)
    assert ecu.latency_p50_s == ecu.latency_p99_s == ecu.latency_max_s == reaction.latency_s


def test_the_last_input_before_the_request_is_the_trigger(codec: Codec) -> None:
    msgs = [
        *_requests(codec, 10, active_from=5),
        _radar(codec, T0_S + 0.0412),
        _v2x(codec, T0_S + 0.0455),
        _radar(codec, T0_S + 0.0481, name="RadarL_Obj0"),
        _speed(codec, T0_S + 0.0490),  # not a reaction input
    ]
    (reaction,) = _ecu(msgs).reactions
    assert reaction.input_name == "RadarL_Obj0"
    assert reaction.latency_s == pytest.approx(0.0019, abs=1e-9)


def test_an_invalid_radar_object_is_no_input(codec: Codec) -> None:
    msgs = [
        *_requests(codec, 10, active_from=5),
        _radar(codec, T0_S + 0.0433),
        _radar(codec, T0_S + 0.0480, valid=False),
    ]
    (reaction,) = _ecu(msgs).reactions
    assert reaction.latency_s == pytest.approx(0.0067, abs=1e-9)


def test_activation_on_a_later_tick_is_not_direct(codec: Codec) -> None:
    # the radar frame at 25 ms; the ECU warned first and braked at 50 ms (no new radar frame)
    msgs = [*_requests(codec, 10, active_from=5), _v2x(codec, T0_S + 0.025)]
    (reaction,) = _ecu(msgs).reactions
    assert not reaction.direct
    assert reaction.input_name == "V2X_RemotePos"
    assert reaction.latency_s == pytest.approx(0.025, abs=1e-9)


def test_no_input_at_all_gives_an_activation_without_latency(codec: Codec) -> None:
    ecu = _stats(_requests(codec, 10, active_from=5)).ecu
    assert ecu is not None
    (reaction,) = ecu.reactions
    assert reaction.input_name is None and reaction.latency_s is None
    assert ecu.latency_p99_s is None


def test_a_trace_that_starts_braking_has_no_activation(codec: Codec) -> None:
    msgs = [*_requests(codec, 5, active_from=0), _radar(codec, T0_S + 0.001)]
    assert _ecu(msgs).reactions == ()


def test_every_activation_counts_and_percentiles_interpolate(codec: Codec) -> None:
    # active 50-90 ms, off 100-140 ms, active again from 150 ms: two activations
    flags = [False] * 5 + [True] * 5 + [False] * 5 + [True] * 5
    msgs = [_request(codec, T0_S + k * 0.010, a) for k, a in enumerate(flags)]
    msgs += [_radar(codec, T0_S + 0.049), _radar(codec, T0_S + 0.145)]
    ecu = _stats(msgs).ecu
    assert ecu is not None
    assert [round(r.latency_s or 0.0, 6) for r in ecu.reactions] == [0.001, 0.005]
    assert ecu.latency_p50_s == pytest.approx(0.003, abs=1e-9)
    assert ecu.latency_p99_s == pytest.approx(0.001 + 0.99 * 0.004, abs=1e-9)
    assert ecu.latency_max_s == pytest.approx(0.005, abs=1e-9)


def test_a_corrupted_active_request_does_not_activate(codec: Codec) -> None:
    msgs = _requests(codec, 10, active_from=5)
    msgs[5].data[0] ^= 0xFF  # bad checksum: the plant would not use it either
    msgs.append(_radar(codec, T0_S + 0.0455))
    ecu = _stats(msgs).ecu
    assert ecu is not None
    (reaction,) = ecu.reactions
    assert reaction.request_time_s == pytest.approx(T0_S + 0.060)  # the next valid one
    assert reaction.latency_s == pytest.approx(0.0145, abs=1e-9)
    assert reaction.direct  # the corrupted frame is not a request: the last valid was at 40 ms


def test_input_to_output_latency_of_every_input(codec: Codec) -> None:
    msgs = [*_requests(codec, 4, active_from=None)]
    msgs += [_radar(codec, T0_S + 0.001), _v2x(codec, T0_S + 0.004), _radar(codec, T0_S + 0.018)]
    msgs.append(_radar(codec, T0_S + 0.035))  # after the last request: never answered
    ecu = _stats(msgs).ecu
    assert ecu is not None
    # 1 -> 10 ms: 9 ms; 4 -> 10: 6 ms; 18 -> 20: 2 ms
    assert ecu.input_to_output_max_s == pytest.approx(0.009, abs=1e-9)
    assert ecu.input_to_output_p50_s == pytest.approx(0.006, abs=1e-9)
    assert ecu.input_to_output_p99_s == pytest.approx(0.006 + 0.98 * 0.003, abs=1e-9)


# --- the command line ----------------------------------------------------------------------------
def test_cli_shows_and_writes_the_realtime_figures(
    codec: Codec, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    msgs = [*_requests(codec, 10, active_from=5), _radar(codec, T0_S + 0.0473)]
    msgs += [_speed(codec, T0_S + 0.002 + k * 0.010) for k in range(10)]
    path = tmp_path / "rt.log"
    writer = trace_writer(path)
    for msg in sorted(msgs, key=lambda m: m.timestamp):
        writer.on_message_received(msg)
    writer.stop()
    out = tmp_path / "rt.json"
    assert main(["trace", "stats", str(path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in text.splitlines()}
    assert rows["AEB_BrakeRequest"][1] == "10"
    assert rows["AEB_BrakeRequest"][7] == "100.0%"  # on time
    assert "reaction latency" in text and "p99 2.700 ms" in text
    data = json.loads(out.read_text())
    assert data["ecu"]["activations"] == 1
    assert data["ecu"]["reactions"][0]["latency_s"] == pytest.approx(0.0027, abs=1e-6)
    assert data["ecu"]["period_p99_s"] == pytest.approx(0.010, abs=1e-6)
    speed = next(m for m in data["messages"] if m["name"] == "ESC_VehicleSpeed")
    assert speed["within_tolerance"] == pytest.approx(1.0)
    assert stats_json(_stats(msgs))["ecu"]["requests"] == 10


@pytest.mark.parametrize(
    ("pause_s", "stop_at_s", "silences", "at_end"),
    [
        (None, None, 0, False),
        ((0.50, 0.53), None, 0, False),  # 30 ms of quiet: three periods, not more
        ((0.50, 0.54), None, 1, False),
        (None, 1.0, 1, True),  # the sender stopped 1 s before the trace ended
    ],
)
def test_a_silent_sender_is_flagged_not_on_time(
    pause_s: tuple[float, float] | None, stop_at_s: float | None, silences: int, at_end: bool
) -> None:
    codec = Codec()
    msgs = [_speed(codec, T0_S + k * 0.01) for k in range(200)]
    ecu = Codec()
    for k in range(200):
        t = k * 0.01
        if pause_s is not None and pause_s[0] < t < pause_s[1] - 1e-9:
            continue
        if stop_at_s is not None and t >= stop_at_s:
            continue
        msgs.append(_request(ecu, T0_S + t, active=False))
    stats = _stats(msgs)
    request = next(m for m in stats.messages if m.name == "AEB_BrakeRequest")
    assert request.silences == silences
    assert (request.silent_at_end_s is not None) == at_end
    text = format_stats(stats)
    assert ("silent: AEB_BrakeRequest" in text) == bool(silences)
