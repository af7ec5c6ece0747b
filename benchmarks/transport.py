"""Latency and throughput of the default multi-process transport, between real processes.

    python benchmarks/transport.py [--pings 2000] [--frames 30000] [--sinks 1] [--json OUT]
                                   [--broker hub|stock]

- latency: this process sends ``HIL_Tick(k)``; an echo process answers ``HIL_TickDone(k)`` as soon
  as it receives it; round trip measured with ``time.perf_counter`` here (one way = half of it);
- throughput: this process sends ``--frames`` pre-encoded frames as fast as ``bus.send`` returns;
  each sink process checks that it got all of them, in order, and reports when the first and the
  last arrived (``time.time``: one clock for all processes on one machine).

``--broker hub`` (default) is the project's broker (``aeb_hil.bus.broker``), ``--broker stock``
plain ``python -m can_remote -i virtual`` for comparison. Both bind 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can

from aeb_hil.bus.broker import ensure_broker
from aeb_hil.bus.config import broker_answers, broker_url, open_bus
from aeb_hil.dbc.codec import Codec

PING = "HIL_Tick"
PONG = "HIL_TickDone"
DEADLINE_S = 120.0


# --- child roles ------------------------------------------------------------------------------
def _echo(url: str) -> int:
    codec = Codec()
    ping_id = codec.frame_id(PING)
    with open_bus({"interface": "remote", "channel": url}) as bus:
        print("READY", flush=True)
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            msg = bus.recv(1.0)
            if msg is None or msg.arbitration_id != ping_id:
                continue
            frame = codec.decode(msg)
            if frame is None or not frame.signals:
                continue
            if frame.signals["RunId"] == 1:  # the last ping
                break
            pong = {"Step": frame.signals["Step"], "NodeId": 2, "RunId": 0}
            bus.send(codec.encode(PONG, pong))
    return 0


def _sink(url: str, count: int) -> int:
    codec = Codec()
    expected = 0
    in_order = True
    first = last = None
    with open_bus({"interface": "remote", "channel": url}) as bus:
        print("READY", flush=True)
        end = time.monotonic() + DEADLINE_S
        while expected < count and time.monotonic() < end:
            msg = bus.recv(1.0)
            if msg is None:
                continue
            now = time.time()
            first = now if first is None else first
            last = now
            step = int.from_bytes(msg.data[:4], "little")  # HIL_Tick Step: bits 0..31, LE
            in_order &= step == expected
            expected += 1
    result = {"received": expected, "in_order": in_order, "first": first, "last": last}
    print(json.dumps(result), flush=True)
    del codec
    return 0


# --- the measurement --------------------------------------------------------------------------
def _spawn(role: str, url: str, *extra: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, __file__, "--role", role, "--url", url, *extra],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != "READY":
        proc.kill()
        raise SystemExit(f"{role} process did not start")
    return proc


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = (len(ordered) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def measure_latency(url: str, pings: int) -> dict[str, float]:
    codec = Codec()
    pong_id = codec.frame_id(PONG)
    echo = _spawn("echo", url)
    rtts = []
    with open_bus({"interface": "remote", "channel": url}) as bus:
        for k in range(pings):
            t0 = time.perf_counter()
            bus.send(codec.encode(PING, {"Step": k, "RunId": 0}))
            while True:
                msg = bus.recv(5.0)
                if msg is None:
                    raise SystemExit(f"no answer to ping {k}")
                if msg.arbitration_id == pong_id:
                    frame = codec.decode(msg)
                    if frame is not None and frame.signals.get("Step") == k:
                        break
            rtts.append(time.perf_counter() - t0)
        bus.send(codec.encode(PING, {"Step": pings, "RunId": 1}))
    echo.wait(30)
    rtts_ms = [r * 1000 for r in rtts[10:]]  # the first few warm up caches and the broker
    return {
        "pings": len(rtts_ms),
        "rtt_median_ms": statistics.median(rtts_ms),
        "rtt_p99_ms": _percentile(rtts_ms, 0.99),
        "one_way_median_ms": statistics.median(rtts_ms) / 2,
        "one_way_p99_ms": _percentile(rtts_ms, 0.99) / 2,
    }


def measure_throughput(url: str, frames: int, sinks: int) -> dict[str, Any]:
    codec = Codec()
    msgs = [codec.encode(PING, {"Step": k, "RunId": 0}) for k in range(frames)]
    procs = [_spawn("sink", url, "--count", str(frames)) for _ in range(sinks)]
    with open_bus({"interface": "remote", "channel": url}) as bus:
        t0 = time.time()
        for msg in msgs:
            bus.send(msg)
        t_sent = time.time()
    results = []
    for proc in procs:
        out, _ = proc.communicate(timeout=DEADLINE_S + 10)
        results.append(json.loads(out.strip().splitlines()[-1]))
    received = min(r["received"] for r in results)
    last = max(r["last"] or t0 for r in results)
    return {
        "frames": frames,
        "sinks": sinks,
        "received_min": received,
        "lost": frames - received,
        "in_order": all(r["in_order"] for r in results),
        "send_rate_fps": frames / (t_sent - t0),
        "delivered_fps": received / (last - t0) if last > t0 else float("nan"),
    }


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _stock_broker() -> tuple[str, subprocess.Popen[bytes]]:
    port = _free_port()
    argv = [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "0"]
    proc = subprocess.Popen(
        [*argv, "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    end = time.monotonic() + 15
    while not broker_answers(port):
        if time.monotonic() > end:
            proc.kill()
            raise SystemExit("stock broker did not start")
        time.sleep(0.05)
    return broker_url(port), proc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=("echo", "sink"), help=argparse.SUPPRESS)
    parser.add_argument("--url", help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--pings", type=int, default=2000)
    parser.add_argument("--frames", type=int, default=30000)
    parser.add_argument("--sinks", type=int, default=1)
    parser.add_argument("--broker", choices=("hub", "stock"), default="hub")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.role == "echo":
        return _echo(args.url)
    if args.role == "sink":
        return _sink(args.url, args.count)

    can.set_logging_level("error")
    if args.broker == "hub":
        url, handle = ensure_broker(0)
        stop = handle.stop
    else:
        url, proc = _stock_broker()

        def stop() -> None:
            proc.terminate()
            proc.wait(10)

    try:
        latency = measure_latency(url, args.pings)
        throughput = measure_throughput(url, args.frames, args.sinks)
    finally:
        stop()
    result = {"broker": args.broker, "url": url, **latency, **throughput}
    width = max(len(k) for k in result)
    for key, value in result.items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {shown}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
