"""A minimal AEB ECU written from docs/dut-contract.md and dbc/vehicle.dbc alone.

It does not import aeb-hil: an outsider's firmware in Python, with python-can for the bus and
cantools for the DBC. The contract's pieces it uses, by section:

- "Bus and lifecycle": the bus from python-can's ``CAN_INTERFACE``/``CAN_CHANNEL`` variables;
  SIGTERM ends it;
- "E2E profile": CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over the 11-bit frame ID
  as two bytes little endian, then payload bytes 1..7; CRC in byte 0; alive counter in the low
  nibble of byte 1, +1 mod 16 per frame; received frames are used only when both check out;
- "What the DUT sends": ``AEB_BrakeRequest`` every 10 ms, ``ActuationMode`` Pedal
  (``BrakePedalCmd``) or Decel (``DecelRequest`` with ``BrakeRequestActive``);
- "Lockstep": answer ``HIL_Tick(Step, RunId)`` with ``HIL_TickDone(Step, NodeId 3, RunId)``
  after the frames of that step are sent; work is due at every Step > 0 that is a multiple of
  10; Step 0 is the handshake;
- "Geometry": radar objects in the ego frame, origin at the front bumper, x forward, y left,
  relative velocity object minus ego.

Logic: brake fully when a radar object will cross the ego's path (y = 0) within
``--ttc`` seconds, roughly where the ego will be then; hold until standstill, then hold.

``--fault`` makes it misbehave once it has braked for 0.2 s (the bench must FAIL it):
``silent`` (stops sending its brake request), ``bad-crc``, ``frozen-counter``,
``out-of-range``, ``hang`` (stops everything but stays alive), ``exit``.

    python examples/python_ecu/minimal_ecu.py --mode realtime --actuation decel
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[2] / "aeb_hil" / "dbc" / "vehicle.dbc"
HIL_DBC = DBC.with_name("hil.dbc")
TICK_MS = 10  # AEB_BrakeRequest's GenMsgCycleTime
STALE_MS = 30  # an input older than three of its periods is not used
RADARS = ("RadarF", "RadarL", "RadarR")
SLOTS = 4
NODE_ID_DUT = 3
FAULT_AFTER_S = 0.2


def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(frame_id: int, payload: bytes) -> int:
    return crc8_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + payload[1:8])


class Ecu:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.db = cantools.database.load_file(str(DBC))
        self.hil = cantools.database.load_file(str(HIL_DBC))
        self.brake_msg = self.db.get_message_by_name("AEB_BrakeRequest")
        self.protected = {
            m.frame_id
            for m in self.db.messages
            if {"Checksum", "AliveCounter"} <= {s.name for s in m.signals}
        }
        self.latest: dict[str, tuple[dict, float]] = {}
        self.last_counter: dict[int, int] = {}
        self.counter = 0
        self.braking_since: float | None = None
        self.hold = False

    # --- receive -----------------------------------------------------------------------
    def receive(self, msg: can.Message, now_s: float) -> None:
        try:
            m = self.db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return
        data = bytes(msg.data)
        if len(data) != m.length:
            return
        if m.frame_id in self.protected:
            if data[0] != e2e_crc(m.frame_id, data):
                return
            counter = data[1] & 0x0F
            last = self.last_counter.get(m.frame_id)
            self.last_counter[m.frame_id] = counter
            if last is not None and not 1 <= (counter - last) % 16 <= 3:
                return
        try:
            values = m.decode(data, decode_choices=False)
        except Exception:
            return
        self.latest[m.name] = (values, now_s)

    def fresh(self, name: str, now_s: float) -> dict | None:
        item = self.latest.get(name)
        if item is None or now_s - item[1] > STALE_MS / 1000.0:
            return None
        return item[0]

    # --- logic -------------------------------------------------------------------------
    def threat(self, now_s: float, ego_mps: float) -> bool:
        for radar in RADARS:
            for slot in range(SLOTS):
                obj = self.fresh(f"{radar}_Obj{slot}", now_s)
                if not obj or not obj["ObjValid"]:
                    continue
                dx, dy = obj["DistLong"], obj["DistLat"]
                vx, vy = obj["VrelLong"], obj["VrelLat"]
                if abs(vy) < 0.5 or dy * vy >= 0.0:
                    continue  # not moving towards the ego's path
                t_cross = -dy / vy
                if t_cross > self.args.ttc:
                    continue
                # where the object will be along the ego's heading, relative to the ego front
                if -3.0 <= dx + vx * t_cross <= 3.0 + 0.2 * ego_mps:
                    return True
        return False

    def brake_frame(self, now_s: float) -> can.Message | None:
        speed = self.fresh("ESC_VehicleSpeed", now_s)
        ego = float(speed["VehicleSpeed"]) if speed and speed["SpeedValid"] else None
        if ego is not None and self.braking_since is None and self.threat(now_s, ego):
            self.braking_since = now_s
        if self.braking_since is not None and ego is not None and ego < 0.1:
            self.hold = True
        active = self.braking_since is not None
        decel_mode = self.args.actuation == "decel"
        decel = (3.0 if self.hold else 10.0) if active else 0.0
        pedal = (0.3 if self.hold else 1.0) if active and not decel_mode else 0.0
        fault = self.args.fault
        faulty = active and now_s - self.braking_since >= FAULT_AFTER_S  # type: ignore[operator]
        if faulty and fault == "silent":
            return None
        if faulty and fault == "exit":
            sys.exit(1)
        if faulty and fault == "hang":
            while True:
                time.sleep(60)
        values = {
            "Checksum": 0,
            "AliveCounter": self.counter,
            "BrakeRequestActive": int(active),
            "ThrottleCut": int(active),
            "WarningRequest": int(active),
            "DecelRequest": decel,
            "BrakePedalCmd": pedal,
            "AebState": 3 if active else 1,
            "AebStage": 3 if active else 0,
            "ActiveSystem": 1 if active else 0,
            "ActuationMode": 1 if decel_mode else 0,
        }
        data = bytearray(self.brake_msg.encode(values, strict=True))
        if faulty and fault == "out-of-range":
            # DecelRequest raw 2000 = 20 m/s^2, above the DBC's maximum of 15
            raw = int.from_bytes(data, "little") & ~(0x7FF << 16) | (2000 << 16)
            data = bytearray(raw.to_bytes(8, "little"))
        data[0] = e2e_crc(self.brake_msg.frame_id, data)
        if faulty and fault == "bad-crc":
            data[0] ^= 0xFF
        if not (faulty and fault == "frozen-counter"):
            self.counter = (self.counter + 1) % 16
        return can.Message(arbitration_id=self.brake_msg.frame_id, data=data, is_extended_id=False)


def run_realtime(ecu: Ecu, bus: can.BusABC, stop: threading.Event) -> None:
    lock = threading.Lock()
    t0 = time.monotonic()

    class Listener(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            with lock:
                ecu.receive(msg, time.monotonic() - t0)

    notifier = can.Notifier(bus, [Listener()], timeout=0.05)
    try:
        n = 0
        while not stop.is_set():
            n += 1
            deadline = t0 + n * TICK_MS / 1000.0
            time.sleep(max(0.0, deadline - time.monotonic()))
            with lock:
                frame = ecu.brake_frame(time.monotonic() - t0)
            if frame is not None:
                bus.send(frame)
    finally:
        notifier.stop()


def run_lockstep(ecu: Ecu, bus: can.BusABC, stop: threading.Event) -> None:
    tick = ecu.hil.get_message_by_name("HIL_Tick")
    done = ecu.hil.get_message_by_name("HIL_TickDone")
    pending: list[can.Message] = []
    last = 0
    while not stop.is_set():
        msg = bus.recv(timeout=0.2)
        if msg is None:
            continue
        if msg.arbitration_id != tick.frame_id or msg.is_extended_id:
            pending.append(msg)
            continue
        values = tick.decode(bytes(msg.data))
        step, run_id = int(values["Step"]), int(values["RunId"])
        if step > last:
            now_s = step / 1000.0
            for frame in pending:
                ecu.receive(frame, now_s)
            pending.clear()
            if step % TICK_MS == 0:
                out = ecu.brake_frame(now_s)
                if out is not None:
                    bus.send(out)
            last = step
        data = done.encode({"Step": step, "NodeId": NODE_ID_DUT, "RunId": run_id})
        bus.send(can.Message(arbitration_id=done.frame_id, data=data, is_extended_id=False))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument("--actuation", choices=("pedal", "decel"), default="pedal")
    parser.add_argument("--ttc", type=float, default=1.6, help="brake below this TTC (s)")
    parser.add_argument(
        "--fault",
        choices=("none", "silent", "bad-crc", "frozen-counter", "out-of-range", "hang", "exit"),
        default="none",
    )
    args = parser.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    ecu = Ecu(args)
    with can.Bus() as bus:  # python-can's configuration: CAN_INTERFACE, CAN_CHANNEL
        if args.mode == "lockstep":
            run_lockstep(ecu, bus, stop)
        else:
            run_realtime(ecu, bus, stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
