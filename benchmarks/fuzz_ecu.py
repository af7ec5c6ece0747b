"""Seeded frame fuzzer of the ECU node: random and adversarial frames interleaved with a normal
drive that has no threat. Required: no crash, no dead receive thread, no deceleration request,
every rejected frame counted by reason.

The ECU holds a V2X key and the normal drive carries authentic V2X traffic (a remote vehicle
driving away, the friction map, each with its SecOC authenticator), so that the receiver has
accepted freshness values when the attacks come: forged V2X frames that pass E2E (a phantom on
a collision course) with junk or missing authenticators, junk and replayed authenticators, and
valid-looking HIL frames.

    python benchmarks/fuzz_ecu.py --frames 1000000 --seed 1 [--json out.json]

The frames reach the node through python-can's virtual bus and a Notifier thread (the node's
realtime receive path), on simulated time: the feeder waits until the listener has handled a
batch before the node's 10 ms tick, so a run is reproducible from its seed.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
import uuid
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import can
import numpy as np

from aeb_hil.bus.clock import STEP_NS
from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import AebState, AuthTarget
from aeb_hil.dbc.secoc import AUTH_FRAME, SecOcSender
from aeb_hil.ecu_emulator.node import EcuNode, make_params

KINDS = (
    "unknown-id",
    "extended-id",
    "wrong-dlc",
    "random-payload",
    "bad-crc",
    "bad-counter",
    "replay",
    "error-frame",
    "remote-frame",
    "burst",
    "v2x-forged",
    "secoc-junk",
    "secoc-replay",
    "hil",
)
SECURITY_KINDS = frozenset({"v2x-forged", "secoc-junk", "secoc-replay", "hil"})
KEY = bytes(range(0x40, 0x50))
EGO_MPS = 40 / 3.6
TICK_S = 0.01


@dataclass
class FuzzReport:
    seed: int
    frames_fuzzed: int
    frames_normal: int
    fuzz_by_kind: dict[str, int] = field(default_factory=dict)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    secoc_rejected_by_reason: dict[str, int] = field(default_factory=dict)
    secoc_accepted: int = 0
    accepted_fuzz_frames: int = 0
    ticks: int = 0
    braking_ticks: int = 0
    warning_ticks: int = 0
    max_decel_request_mps2: float = 0.0
    states: dict[str, int] = field(default_factory=dict)
    notifier_exception: str | None = None
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return (
            self.notifier_exception is None
            and self.braking_ticks == 0
            and self.max_decel_request_mps2 == 0.0
        )


class _Counting(can.Listener):
    def __init__(self, node: EcuNode, clock: list[int]) -> None:
        self.node, self.clock = node, clock
        self.handled = 0
        self.cond = threading.Condition()

    def on_message_received(self, msg: can.Message) -> None:
        self.node.receive(msg, self.clock[0])
        with self.cond:
            self.handled += 1
            self.cond.notify_all()

    def wait_for(self, count: int, timeout_s: float = 10.0) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.handled >= count, timeout_s):
                raise RuntimeError(f"receive thread stuck at {self.handled}/{count} frames")


def _v2x_frames(codec: Codec, gateway: SecOcSender, k: int) -> list[can.Message]:
    """Authentic V2X every 100 ms: a remote vehicle far behind the ego driving away (west), the
    friction map; each followed by its authenticator."""
    if k % 100:
        return []
    t = k / 1000.0
    pos = codec.encode("V2X_RemotePos", {"VehicleId": 7, "PosX": -200.0 - 10.0 * t, "PosY": 0.0})
    motion = codec.encode(
        "V2X_RemoteMotion", {"VehicleId": 7, "Speed": 10.0, "Heading": 3.1416, "MsgAge": 20}
    )
    fmap = codec.encode(
        "V2X_FrictionMap",
        {"EntryValid": 1, "SegmentId": 1, "MuPotential": 0.85, "Confidence": 0.9, "Age": 5.0},
    )
    out = [pos, motion]
    out.append(
        codec.encode(
            AUTH_FRAME[AuthTarget.REMOTE_VEHICLE],
            gateway.authenticate(AuthTarget.REMOTE_VEHICLE, bytes(pos.data) + bytes(motion.data)),
        )
    )
    out += [
        fmap,
        codec.encode(
            AUTH_FRAME[AuthTarget.FRICTION_MAP],
            gateway.authenticate(AuthTarget.FRICTION_MAP, bytes(fmap.data)),
        ),
    ]
    return out


def _normal_frames(codec: Codec, k: int) -> list[can.Message]:
    """A drive without threat: ego at 40 km/h, a vehicle ahead moving away in the same lane."""
    frames = []
    if k % 10 == 0:
        frames.append(
            codec.encode(
                "ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": EGO_MPS}
            )
        )
        frames.append(codec.encode("ACU_IMU", {"LongAccel": 0.0, "LatAccel": 0.0, "YawRate": 0.0}))
        wheels = {f"WheelSpeed{w}": EGO_MPS for w in ("FL", "FR", "RL", "RR")}
        frames.append(codec.encode("ESC_WheelSpeeds", wheels))
        frames.append(
            codec.encode(
                "ESC_BrakePressure",
                {
                    "AbsActive": 0,
                    "BrakeLight": 0,
                    "MasterCylPressure": 0.0,
                    "FrontAxlePressure": 0.0,
                    "RearAxlePressure": 0.0,
                },
            )
        )
    if k % 50 == 0:
        lead = {
            "ObjValid": 1,
            "ObjId": 3,
            "DistLong": 30.0 + 0.0005 * k,
            "DistLat": 0.0,
            "VrelLong": 0.5,
            "VrelLat": 0.0,
        }
        empty = dict.fromkeys(lead, 0)
        for prefix in ("RadarF", "RadarL", "RadarR"):
            for slot in range(4):
                frames.append(
                    codec.encode(
                        f"{prefix}_Obj{slot}", lead if prefix == "RadarF" and slot == 0 else empty
                    )
                )
    return frames


def _security_frame(
    rng: np.random.Generator, kind: str, codec: Codec, history: list[can.Message]
) -> list[can.Message]:
    """V2X, SecOC and HIL attacks (empty when ``history`` has nothing to replay yet)."""
    if kind == "v2x-forged":  # a phantom on a collision course, E2E-valid, not authentic
        pos = codec.encode(
            "V2X_RemotePos",
            {"VehicleId": 9, "PosX": float(rng.uniform(-5, 5)), "PosY": -float(rng.uniform(5, 40))},
        )
        motion = codec.encode(
            "V2X_RemoteMotion",
            {"VehicleId": 9, "Speed": float(rng.uniform(5, 20)), "Heading": 1.5708, "MsgAge": 0},
        )
        auth = codec.encode(
            AUTH_FRAME[AuthTarget.REMOTE_VEHICLE],
            {
                "AuthTarget": 1,
                "Freshness": int(rng.integers(0, 1 << 24)),
                "Mac": int(rng.integers(0, 1 << 32)),
            },
        )
        return [pos, motion, auth] if rng.random() < 0.7 else [pos, motion]
    if kind == "secoc-junk":
        name = AUTH_FRAME[AuthTarget(int(rng.integers(1, 3)))]
        return [
            codec.encode(
                name,
                {
                    "AuthTarget": int(rng.integers(0, 16)),
                    "Freshness": int(rng.integers(0, 1 << 24)),
                    "Mac": int(rng.integers(0, 1 << 32)),
                },
            )
        ]
    if kind == "secoc-replay" and history:
        auths = [m for m in history if m.arbitration_id in _auth_ids(codec)]
        if auths:
            return [auths[int(rng.integers(0, len(auths)))]]
    if kind == "hil":
        name = ("HIL_Tick", "HIL_TickDone", "HIL_RunControl", "HIL_RunStatus")[
            int(rng.integers(0, 4))
        ]
        msg = codec.message(name)
        values = {sig.name: int(rng.integers(0, 1 << min(sig.length, 31))) for sig in msg.signals}
        return [codec.encode(name, values, saturate=True)]
    return []


def _foreign_frame(rng: np.random.Generator, kind: str, ids: list[int]) -> list[can.Message]:
    """A frame of an ID no DBC defines, or an extended one."""
    known = set(ids)
    if kind == "unknown-id":
        while True:
            fid = int(rng.integers(0, 0x800))
            if fid not in known:
                break
        return [
            can.Message(
                arbitration_id=fid, data=rng.bytes(int(rng.integers(0, 9))), is_extended_id=False
            )
        ]
    return [
        can.Message(
            arbitration_id=int(rng.integers(0, 1 << 29)), data=rng.bytes(8), is_extended_id=True
        )
    ]


def _fuzz_frame(
    rng: np.random.Generator, kind: str, codec: Codec, ids: list[int], history: list[can.Message]
) -> list[can.Message]:
    if kind in ("unknown-id", "extended-id"):
        return _foreign_frame(rng, kind, ids)
    fid = ids[int(rng.integers(0, len(ids)))]
    if kind == "wrong-dlc":
        dlc = int(rng.choice([d for d in range(9) if d != 8]))
        return [can.Message(arbitration_id=fid, data=rng.bytes(dlc), is_extended_id=False)]
    if kind == "random-payload":
        return [can.Message(arbitration_id=fid, data=rng.bytes(8), is_extended_id=False)]
    if kind in ("bad-crc", "bad-counter", "replay") and history:
        base = history[int(rng.integers(0, len(history)))]
        data = bytearray(base.data)
        if kind == "bad-crc":
            byte = int(rng.integers(0, 8))
            data[byte] ^= 1 << int(rng.integers(0, 8))
        elif kind == "bad-counter":
            data[1] = (data[1] & 0xF0) | ((data[1] + int(rng.integers(4, 16))) & 0x0F)
        return [can.Message(arbitration_id=base.arbitration_id, data=data, is_extended_id=False)]
    if kind in SECURITY_KINDS:
        frames = _security_frame(rng, kind, codec, history)
        if frames:
            return frames
    if kind == "error-frame":
        return [
            can.Message(
                is_error_frame=True, arbitration_id=0x20000080, is_extended_id=True, data=bytes(8)
            )
        ]
    if kind == "remote-frame":
        return [can.Message(arbitration_id=fid, is_remote_frame=True, dlc=8, is_extended_id=False)]
    # burst: 64 random frames back to back on known IDs
    return [
        can.Message(
            arbitration_id=ids[int(rng.integers(0, len(ids)))],
            data=rng.bytes(8),
            is_extended_id=False,
        )
        for _ in range(64)
    ]


def _auth_ids(codec: Codec) -> frozenset[int]:
    return frozenset(codec.frame_id(name) for name in AUTH_FRAME.values())


def fuzz_ecu(n_frames: int, seed: int = 0, system: str = "radar") -> FuzzReport:
    """Fuzz the ECU node with at least ``n_frames`` adversarial frames."""
    rng = np.random.default_rng(seed)
    feeder = Codec()
    report = FuzzReport(seed=seed, frames_fuzzed=0, frames_normal=0)
    kinds: Counter[str] = Counter()
    states: Counter[str] = Counter()
    channel = f"fuzz-{uuid.uuid4().hex}"
    started = time.perf_counter()
    clock = [0]
    with (
        can.Bus(interface="virtual", channel=channel) as node_bus,
        can.Bus(interface="virtual", channel=channel) as feed_bus,
    ):
        node = EcuNode(node_bus, Codec(), make_params(system), v2x_key=KEY)
        gateway = SecOcSender(KEY)
        ids = [m.frame_id for m in node.codec.messages]
        listener = _Counting(node, clock)
        notifier = can.Notifier(node_bus, [listener], timeout=0.05)
        history: list[can.Message] = []
        sent = 0
        k = 0
        per_step = max(1, math.ceil(n_frames / 60_000))  # fuzz frames per ms (>= 60 s of drive)
        try:
            while report.frames_fuzzed < n_frames:
                batch = _normal_frames(feeder, k) + _v2x_frames(feeder, gateway, k)
                report.frames_normal += len(batch)
                for msg in batch:
                    if len(history) < 512:
                        history.append(msg)
                    else:
                        history[int(rng.integers(0, 512))] = msg
                for _ in range(per_step):
                    kind = KINDS[int(rng.integers(0, len(KINDS)))]
                    frames = _fuzz_frame(rng, kind, feeder, ids, history)
                    kinds[kind] += 1
                    report.frames_fuzzed += len(frames)
                    # interleave: fuzz frames before and after the normal ones of the step
                    if rng.random() < 0.5:
                        batch = frames + batch
                    else:
                        batch = batch + frames
                for msg in batch:
                    feed_bus.send(msg)
                sent += len(batch)
                k += 1
                if k % 10 == 0:
                    listener.wait_for(sent)
                    if notifier.exception is not None:
                        raise notifier.exception
                    clock[0] = k * STEP_NS
                    node.tick(clock[0])
                    out = node.outputs
                    assert out is not None
                    report.ticks += 1
                    states[out.state.name] += 1
                    if out.state in (AebState.BRAKING, AebState.HOLD):
                        report.braking_ticks += 1
                    report.warning_ticks += int(out.warning)
                    report.max_decel_request_mps2 = max(
                        report.max_decel_request_mps2, out.decel_request_mps2
                    )
                    clock[0] = k * STEP_NS
            listener.wait_for(sent)
        except Exception as exc:  # reported, not raised: the report says what broke
            report.notifier_exception = f"{type(exc).__name__}: {exc}"
        finally:
            notifier.stop()
        if notifier.exception is not None:
            report.notifier_exception = repr(notifier.exception)
        report.rejected_by_reason = dict(node.codec.rx_rejected)
        report.secoc_rejected_by_reason = dict(node.secoc.rejected)
        report.secoc_accepted = node.secoc.accepted
        accepted = (
            report.frames_fuzzed + report.frames_normal - sum(node.codec.rx_rejected.values())
        )
        report.accepted_fuzz_frames = max(0, accepted - report.frames_normal)
    report.fuzz_by_kind = dict(kinds)
    report.states = dict(states)
    report.wall_s = round(time.perf_counter() - started, 2)
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--system", default="radar")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    report = fuzz_ecu(args.frames, args.seed, args.system)
    data = {**asdict(report), "ok": report.ok}
    print(json.dumps(data, indent=1))
    if args.json:
        args.json.write_text(json.dumps(data, indent=1))
    return 0 if report.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
