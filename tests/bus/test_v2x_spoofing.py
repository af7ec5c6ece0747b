"""A phantom vehicle on a collision course, sent over V2X, must not make the ECU brake unless
its frames carry a valid authenticator."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator

import can
import pytest

from aeb_hil.dbc.codec import Codec
from aeb_hil.dbc.enums import AebState
from aeb_hil.dbc.secoc import AuthTarget, SecOcSender
from aeb_hil.ecu_emulator.node import EcuNode, make_params

KEY = bytes.fromhex("00112233445566778899aabbccddeeff")
EGO_MPS = 50 / 3.6
PHANTOM_MPS = 50 / 3.6
MEET_S = 4.0  # ego front and phantom reach the crossing at t = 4 s


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"v2x-{uuid.uuid4().hex}"
    with (
        can.Bus(interface="virtual", channel=channel) as node_bus,
        can.Bus(interface="virtual", channel=channel) as feed_bus,
    ):
        yield node_bus, feed_bus


def _ego_frames(codec: Codec, t: float) -> list[can.Message]:
    x_centre = -EGO_MPS * (MEET_S - t) - 2.2 - 0.9
    frames = [
        codec.encode(
            "ESC_VehicleSpeed", {"SpeedValid": 1, "StandStill": 0, "VehicleSpeed": EGO_MPS}
        ),
        codec.encode("ACU_IMU", {"LongAccel": 0.0, "LatAccel": 0.0, "YawRate": 0.0}),
    ]
    if round(t * 1000) % 50 == 0:  # radars see nothing: the phantom does not exist
        empty = {
            "ObjValid": 0,
            "ObjId": 0,
            "DistLong": 0,
            "DistLat": 0,
            "VrelLong": 0,
            "VrelLat": 0,
        }
        frames += [
            codec.encode(f"{p}_Obj{s}", empty)
            for p in ("RadarF", "RadarL", "RadarR")
            for s in range(4)
        ]
    if round(t * 1000) % 100 == 0:
        frames += [
            codec.encode("GNSS_Position", {"FixType": 4, "PosX": x_centre, "PosY": 0.0}),
            codec.encode("GNSS_Motion", {"Heading": 0.0, "Speed": EGO_MPS, "Accuracy": 0.14}),
        ]
    return frames


def _phantom(codec: Codec, t: float) -> tuple[can.Message, ...]:
    y = -PHANTOM_MPS * (MEET_S - t)
    pos = codec.encode("V2X_RemotePos", {"VehicleId": 9, "PosX": 0.0, "PosY": y})
    motion = codec.encode(
        "V2X_RemoteMotion",
        {"VehicleId": 9, "Speed": PHANTOM_MPS, "Heading": math.pi / 2, "MsgAge": 10},
    )
    fmap = codec.encode(
        "V2X_FrictionMap",
        {"EntryValid": 1, "SegmentId": 0, "MuPotential": 0.85, "Confidence": 0.9, "Age": 100},
    )
    return pos, motion, fmap


def drive(buses, attack: str) -> tuple[EcuNode, int, int]:
    """3.5 s of approach; returns the node, ticks braking, auth frames the attacker sent."""
    node_bus, feed_bus = buses
    node = EcuNode(node_bus, Codec(), make_params("type-a"), v2x_key=KEY)
    codec = Codec()
    gateway = SecOcSender(KEY if attack == "authentic" else bytes(16))
    captured: list[tuple[can.Message, ...]] = []
    braking = sent_auth = 0
    for k in range(0, 3500, 10):
        t = k / 1000
        frames = _ego_frames(codec, t)
        if k % 100 == 0:
            pos, motion, fmap = _phantom(codec, t)
            if attack == "replay":
                # the attacker replays the frames the real gateway sent 0.5 s earlier
                real = SecOcSender(KEY)
                real.freshness = k // 100
                auth_v = codec.encode(
                    "V2X_RemoteAuth",
                    real.authenticate(AuthTarget.REMOTE_VEHICLE, pos.data + motion.data),
                )
                auth_m = codec.encode(
                    "V2X_MapAuth",
                    real.authenticate(AuthTarget.FRICTION_MAP, bytes(fmap.data)),
                )
                captured.append((pos, motion, auth_v, fmap, auth_m))
                frames += list(captured[0]) if len(captured) > 5 else list(captured[-1])
                sent_auth += 2
            elif attack != "no-auth":
                auth_v = gateway.authenticate(AuthTarget.REMOTE_VEHICLE, pos.data + motion.data)
                auth_m = gateway.authenticate(AuthTarget.FRICTION_MAP, bytes(fmap.data))
                frames += [
                    pos,
                    motion,
                    codec.encode("V2X_RemoteAuth", auth_v),
                    fmap,
                    codec.encode("V2X_MapAuth", auth_m),
                ]
                sent_auth += 2
            else:
                frames += [pos, motion, fmap]
        for msg in frames:
            feed_bus.send(msg)
        while (msg := node_bus.recv(timeout=0)) is not None:
            node.receive(msg, round(t * 1e9))
        node.tick(round(t * 1e9))
        assert node.outputs is not None
        braking += node.outputs.state in (AebState.BRAKING, AebState.HOLD)
    return node, braking, sent_auth


def test_authentic_phantom_brakes_so_the_attack_tests_can_fail(buses) -> None:
    node, braking, _ = drive(buses, "authentic")
    assert braking > 0, "control: an authenticated vehicle on a collision course triggers Type A"
    assert node.secoc.rejected == {}


@pytest.mark.parametrize("attack", ["forged-mac", "no-auth"])
def test_spoofed_v2v_is_rejected_and_never_brakes(buses, attack: str) -> None:
    node, braking, sent_auth = drive(buses, attack)
    assert braking == 0
    assert node.secoc.accepted == 0
    assert sum(node.secoc.rejected.values()) == sent_auth
    assert "V2X_RemotePos" not in node.latest


def test_replayed_v2v_is_rejected(buses) -> None:
    """The genuine gateway sends 16 authentic messages of a harmless vehicle; then an attacker
    replays each captured message set exactly 16 messages later, when its alive counters are
    in sequence again (so E2E accepts the frames): SecOC's freshness must reject every one."""
    node_bus, feed_bus = buses
    node = EcuNode(node_bus, Codec(), make_params("type-a"), v2x_key=KEY)
    codec = Codec()
    gateway = SecOcSender(KEY)
    captured: list[list[can.Message]] = []
    for n in range(48):
        t = n * 0.1
        if n < 16:
            pos = codec.encode("V2X_RemotePos", {"VehicleId": 4, "PosX": 300.0, "PosY": -50.0 - n})
            motion = codec.encode(
                "V2X_RemoteMotion",
                {"VehicleId": 4, "Speed": 10.0, "Heading": 3 * math.pi / 2, "MsgAge": 10},
            )
            auth = gateway.authenticate(AuthTarget.REMOTE_VEHICLE, pos.data + motion.data)
            frames = [pos, motion, codec.encode("V2X_RemoteAuth", auth)]
            captured.append(frames)
        else:
            frames = captured[n % 16]  # same alive counters as message n would carry
        for msg in frames:
            feed_bus.send(msg)
        while (msg := node_bus.recv(timeout=0)) is not None:
            node.receive(msg, round(t * 1e9))
    assert node.codec.rx_rejected["repeated"] == 0  # the replays passed E2E ...
    assert node.secoc.accepted == 16  # ... the genuine messages were accepted ...
    assert node.secoc.rejected == {"replayed": 32}  # ... and every replay was rejected
