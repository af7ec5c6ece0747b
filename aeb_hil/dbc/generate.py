"""Write ``aeb_hil/dbc/vehicle.dbc`` and ``aeb_hil/dbc/hil.dbc`` from the message tables below.

The DBC files are the bus contract and are committed; this script only keeps their many similar
messages (12 radar object slots, 4 Cyber Tyre wheels) consistent. Edit the tables, run
``python -m aeb_hil.dbc.generate``, commit both. ``tests/unit/test_dbc.py`` checks the
committed files are what this script writes.

Layout conventions (AUTOSAR E2E profile 1/2 style, Intel byte order):
- every E2E-protected message has ``Checksum`` at bits 0..7 (byte 0) and ``AliveCounter`` at
  bits 8..11 (low nibble of byte 1); the checksum is CRC-8 SAE J1850 over the data ID (the frame
  ID, two bytes little endian) followed by payload bytes 1..7 (see ``aeb_hil/dbc/codec.py``);
- classic CAN, 11-bit IDs, DLC 8 for every vehicle frame, 500 kbit/s.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Sig:
    name: str
    start: int
    length: int
    scale: float = 1.0
    offset: float = 0.0
    minimum: float | None = None
    maximum: float | None = None
    unit: str = ""
    signed: bool = False
    comment: str = ""
    choices: tuple[tuple[int, str], ...] = ()

    def limits(self) -> tuple[float, float]:
        if self.signed:
            raw_lo, raw_hi = -(2 ** (self.length - 1)), 2 ** (self.length - 1) - 1
        else:
            raw_lo, raw_hi = 0, 2**self.length - 1
        lo = raw_lo * self.scale + self.offset
        hi = raw_hi * self.scale + self.offset
        return (
            lo if self.minimum is None else self.minimum,
            hi if self.maximum is None else self.maximum,
        )


@dataclass(frozen=True)
class Msg:
    name: str
    frame_id: int
    sender: str
    cycle_ms: int
    comment: str
    signals: tuple[Sig, ...]
    receivers: tuple[str, ...]
    e2e: bool = True
    dlc: int = 8
    extra: dict[str, str] = field(default_factory=dict)


E2E = (
    Sig("Checksum", 0, 8, comment="CRC-8 SAE J1850 over data ID (frame ID) and bytes 1..7"),
    Sig("AliveCounter", 8, 4, comment="Alive counter, +1 (mod 16) per transmission"),
)


def num(x: float) -> str:
    return f"{x:.10g}"


# ---------------------------------------------------------------------------------------------
# vehicle.dbc
# ---------------------------------------------------------------------------------------------
AEB_STATE = ((0, "Off"), (1, "Standby"), (2, "Warning"), (3, "Braking"), (4, "Hold"), (5, "Fault"))
AEB_STAGE = (
    (0, "None"),
    (1, "LevelA"),
    (2, "LevelB"),
    (3, "LevelC"),
    (4, "TypeBProfile"),
    (5, "TypeBEscalation"),
)
ACTIVE_SYSTEM = ((0, "None"), (1, "Radar"), (2, "TypeA"), (3, "TypeB"))
ACTUATION_MODE = ((0, "Pedal"), (1, "Decel"))
AEB_TRIGGER = (
    (0, "None"),
    (1, "TtcRadar"),
    (2, "TtcV2X"),
    (3, "BrakingDistance"),
    (4, "TypeB"),
)
AUTH_TARGET = ((0, "None"), (1, "RemoteVehicle"), (2, "FrictionMap"))
TYRE_STATUS = ((0, "Ok"), (1, "NotAvailable"), (2, "Fault"))
GNSS_FIX = ((0, "NoFix"), (1, "Standalone"), (2, "Dgnss"), (3, "RtkFloat"), (4, "RtkFixed"))

# AEB_Status.FaultFlags: bit -> (Python name, what the bit says); not a VAL_ table (a bit field)
FAULT_FLAGS = (
    (0, "SPEED", "speed"),
    (1, "IMU", "IMU"),
    (2, "RADAR", "radar"),
    (3, "GNSS", "GNSS"),
    (4, "V2X", "V2X"),
    (5, "TYRE", "tyre"),
    (6, "E2E", "E2E"),
    (7, "SECURITY", "security (a V2X authenticator failed)"),
)


def fault_flags_comment() -> str:
    return "Bit " + ", ".join(f"{bit} {text}" for bit, _, text in FAULT_FLAGS)


RADARS = (
    ("RadarF", "RADAR_FLR", 0x200, "front long-range radar (LRR), front centre"),
    ("RadarL", "RADAR_SRR_L", 0x210, "left short-range radar (SRR), front-left corner"),
    ("RadarR", "RADAR_SRR_R", 0x220, "right short-range radar (SRR), front-right corner"),
)
RADAR_MEMBER = {"RADAR_FLR": "FRONT", "RADAR_SRR_L": "LEFT", "RADAR_SRR_R": "RIGHT"}
RADAR_SLOTS = 4
WHEELS = (("FL", 0x300), ("FR", 0x301), ("RL", 0x302), ("RR", 0x303))


def radar_messages() -> list[Msg]:
    out = []
    for prefix, node, base, desc in RADARS:
        for slot in range(RADAR_SLOTS):
            out.append(
                Msg(
                    f"{prefix}_Obj{slot}",
                    base + slot,
                    node,
                    50,
                    f"Object slot {slot} of the {desc}. Positions of the object's nearest "
                    "reflection point and relative velocity (object minus ego) in the ego "
                    "frame: origin at the ego front-bumper centre, x forward, y left.",
                    (
                        *E2E,
                        Sig("ObjValid", 12, 1, comment="1 = slot holds a tracked object"),
                        Sig("ObjId", 13, 5, comment="Track id, stable while tracked"),
                        Sig(
                            "DistLong",
                            18,
                            12,
                            0.1,
                            -50.0,
                            -50.0,
                            250.0,
                            "m",
                            comment="Longitudinal position of the object",
                        ),
                        Sig(
                            "DistLat",
                            30,
                            11,
                            0.1,
                            -102.4,
                            -102.4,
                            102.3,
                            "m",
                            comment="Lateral position (left positive)",
                        ),
                        Sig(
                            "VrelLong",
                            41,
                            11,
                            0.1,
                            -102.4,
                            -102.4,
                            102.3,
                            "m/s",
                            comment="Longitudinal relative velocity",
                        ),
                        Sig(
                            "VrelLat",
                            52,
                            11,
                            0.1,
                            -102.4,
                            -102.4,
                            102.3,
                            "m/s",
                            comment="Lateral relative velocity (left positive)",
                        ),
                    ),
                    ("AEB_ECU",),
                )
            )
    return out


def tyre_messages() -> list[Msg]:
    return [
        Msg(
            f"CyberTyre_{wheel}",
            fid,
            "CYBER_TYRE",
            20,
            f"Cyber Tyre (smart tyre) of wheel {wheel}: vertical load, longitudinal force and "
            "longitudinal acceleration measured in the tyre, and sensor status.",
            (
                *E2E,
                Sig("Status", 12, 2, choices=TYRE_STATUS, comment="Sensor status"),
                Sig("VerticalLoad", 16, 14, 1.0, 0.0, 0.0, 16000.0, "N", comment="Fz"),
                Sig(
                    "LongForce",
                    30,
                    16,
                    1.0,
                    -32768.0,
                    -20000.0,
                    20000.0,
                    "N",
                    comment="Fx on the vehicle, forward positive (negative when braking)",
                ),
                Sig(
                    "LongAccel",
                    46,
                    12,
                    0.01,
                    -20.48,
                    -20.48,
                    20.47,
                    "m/s^2",
                    comment="Longitudinal acceleration of the wheel centre",
                ),
            ),
            ("AEB_ECU",),
        )
        for wheel, fid in WHEELS
    ]


def _ecu_messages() -> list[Msg]:
    """The AEB ECU's own frames (what the DUT sends)."""
    return [
        Msg(
            "AEB_BrakeRequest",
            0x0A0,
            "AEB_ECU",
            10,
            "AEB ECU output every 10 ms: what the brakes do (ActuationMode Pedal: BrakePedalCmd; "
            "Decel: the ESC tracks DecelRequest while BrakeRequestActive), throttle cut, warning, "
            "state, stage and active system. The plant uses a frame only if its CRC-8, alive "
            "counter (step 1 to 3) and every signal range are valid, and falls back to the "
            "driver when no valid frame arrived for 30 ms (3 periods): a DUT fault. "
            "See docs/dut-contract.md.",
            (
                *E2E,
                Sig(
                    "BrakeRequestActive",
                    12,
                    1,
                    comment="1 while the AEB requests braking; Decel mode brakes only while 1",
                ),
                Sig("ThrottleCut", 13, 1, comment="1 = driver throttle cut to zero (latches)"),
                Sig("WarningRequest", 14, 1, comment="1 = driver warning (display/acoustic)"),
                Sig(
                    "DecelRequest",
                    16,
                    11,
                    0.01,
                    0.0,
                    0.0,
                    15.0,
                    "m/s^2",
                    comment="Desired decel; Decel mode: the ESC tracks it, capped at 10 m/s^2",
                ),
                Sig(
                    "BrakePedalCmd",
                    27,
                    10,
                    0.001,
                    0.0,
                    0.0,
                    1.0,
                    "",
                    comment="Pedal mode: brake demand, 1 = 120 bar master cylinder; else ignored",
                ),
                Sig("AebState", 37, 3, choices=AEB_STATE, comment="AEB function state"),
                Sig("AebStage", 40, 3, choices=AEB_STAGE, comment="Braking stage"),
                Sig("ActiveSystem", 43, 2, choices=ACTIVE_SYSTEM, comment="Logic driving it"),
                Sig(
                    "ActuationMode",
                    45,
                    1,
                    choices=ACTUATION_MODE,
                    comment="Which signal brakes: 0 Pedal (BrakePedalCmd), 1 Decel (DecelRequest)",
                ),
            ),
            ("ESC", "VCU"),
        ),
        Msg(
            "AEB_Status",
            0x0A8,
            "AEB_ECU",
            20,
            "AEB ECU diagnostics: configured system, trigger, fault flags and the current "
            "crossing-point TTC.",
            (
                *E2E,
                Sig("ConfiguredSystem", 12, 2, choices=ACTIVE_SYSTEM, comment="--system"),
                Sig("TtcValid", 14, 1, comment="1 = Ttc holds a value"),
                Sig("AebTrigger", 16, 3, choices=AEB_TRIGGER, comment="What started braking"),
                Sig("FaultFlags", 24, 8, comment=fault_flags_comment()),
                Sig("Ttc", 32, 8, 0.02, 0.0, 0.0, 5.1, "s", comment="Crossing-point TTC"),
            ),
            ("VCU",),
        ),
        Msg(
            "AEB_FrictionEstimate",
            0x1A0,
            "AEB_ECU",
            100,
            "Potential friction identified by the ECU from the Cyber Tyre and wheel slip "
            "(uploaded to the infrastructure friction map through the V2X gateway).",
            (
                *E2E,
                Sig("EstimateKnown", 12, 1, comment="0 until braking excited enough slip"),
                Sig("MuEstimate", 16, 8, 0.01, 0.0, 0.0, 1.5, "", comment="Potential mu"),
                Sig("Confidence", 24, 7, 0.01, 0.0, 0.0, 1.0, "", comment="0..1"),
            ),
            ("V2X_GW",),
        ),
    ]


def _chassis_messages() -> list[Msg]:
    """ESC, airbag unit (IMU), VCU, radar and Cyber Tyre frames."""
    return [
        Msg(
            "ESC_VehicleSpeed",
            0x0C0,
            "ESC",
            10,
            "Vehicle reference speed computed by the ESC from the wheel speeds.",
            (
                *E2E,
                Sig("SpeedValid", 12, 1, comment="1 = speed valid"),
                Sig("StandStill", 13, 1, comment="1 = vehicle at rest"),
                Sig("VehicleSpeed", 16, 16, 0.01, 0.0, 0.0, 100.0, "m/s", comment="Ref speed"),
            ),
            ("AEB_ECU", "VCU"),
        ),
        Msg(
            "ESC_WheelSpeeds",
            0x0C1,
            "ESC",
            10,
            "Wheel speeds (circumferential, omega times dynamic radius) of the four wheels.",
            (
                *E2E,
                *(
                    Sig(f"WheelSpeed{w}", 12 + 13 * i, 13, 0.01, 0.0, 0.0, 81.91, "m/s")
                    for i, w in enumerate(("FL", "FR", "RL", "RR"))
                ),
            ),
            ("AEB_ECU",),
        ),
        Msg(
            "ACU_IMU",
            0x0C8,
            "ACU",
            10,
            "Inertial measurement of the airbag control unit: longitudinal and lateral "
            "acceleration (forward/left positive) and yaw rate (counter-clockwise positive).",
            (
                *E2E,
                Sig("LongAccel", 16, 16, 0.001, 0.0, -30.0, 30.0, "m/s^2", signed=True),
                Sig("LatAccel", 32, 16, 0.001, 0.0, -30.0, 30.0, "m/s^2", signed=True),
                Sig("YawRate", 48, 16, 0.0001, 0.0, -3.0, 3.0, "rad/s", signed=True),
            ),
            ("AEB_ECU",),
        ),
        Msg(
            "ESC_BrakePressure",
            0x0D0,
            "ESC",
            10,
            "Brake hydraulics: master-cylinder pressure and the pressure at each axle.",
            (
                *E2E,
                Sig("AbsActive", 12, 1, comment="1 = ABS modulating"),
                Sig("BrakeLight", 13, 1, comment="1 = brake light on"),
                Sig("MasterCylPressure", 16, 12, 0.05, 0.0, 0.0, 200.0, "bar"),
                Sig("FrontAxlePressure", 28, 12, 0.05, 0.0, 0.0, 200.0, "bar"),
                Sig("RearAxlePressure", 40, 12, 0.05, 0.0, 0.0, 200.0, "bar"),
            ),
            ("AEB_ECU",),
        ),
        Msg(
            "VCU_Pedals",
            0x120,
            "VCU",
            20,
            "Driver's accelerator and brake pedal positions.",
            (
                Sig("AccelPedal", 0, 8, 0.005, 0.0, 0.0, 1.0, "", comment="0..1"),
                Sig("BrakePedal", 8, 8, 0.005, 0.0, 0.0, 1.0, "", comment="0..1"),
                Sig("BrakeSwitch", 16, 1, comment="1 = driver brake switch pressed"),
            ),
            ("AEB_ECU",),
            e2e=False,
        ),
        *radar_messages(),
        *tyre_messages(),
    ]


def _gnss_v2x_messages() -> list[Msg]:
    """GNSS receiver and 5G V2X gateway frames."""
    return [
        Msg(
            "GNSS_Position",
            0x400,
            "GNSS",
            100,
            "Ego GNSS fix (antenna at the vehicle centre) in the local east-north frame of the "
            "intersection map.",
            (
                *E2E,
                Sig("FixType", 12, 3, choices=GNSS_FIX, comment="Fix quality"),
                Sig("PosX", 16, 24, 0.01, -83886.08, -80000.0, 80000.0, "m", comment="East"),
                Sig("PosY", 40, 24, 0.01, -83886.08, -80000.0, 80000.0, "m", comment="North"),
            ),
            ("AEB_ECU", "V2X_GW"),
        ),
        Msg(
            "GNSS_Motion",
            0x401,
            "GNSS",
            100,
            "Ego GNSS course over ground, speed and horizontal accuracy.",
            (
                *E2E,
                Sig("Heading", 16, 16, 0.0001, 0.0, 0.0, 6.2832, "rad", comment="CCW from east"),
                Sig("Speed", 32, 16, 0.01, 0.0, 0.0, 100.0, "m/s", comment="Ground speed"),
                Sig("Accuracy", 48, 8, 0.05, 0.0, 0.0, 12.75, "m", comment="1-sigma horizontal"),
            ),
            ("AEB_ECU", "V2X_GW"),
        ),
        Msg(
            "V2X_RemotePos",
            0x180,
            "V2X_GW",
            100,
            "5G V2V: position of a remote vehicle (its GNSS fix, vehicle centre) forwarded by "
            "the V2X gateway, in the local east-north frame. Pairs with V2X_RemoteMotion.",
            (
                *E2E,
                Sig("VehicleId", 12, 8, comment="Remote vehicle id"),
                Sig("PosX", 20, 22, 0.05, -104857.6, -100000.0, 100000.0, "m", comment="East"),
                Sig("PosY", 42, 22, 0.05, -104857.6, -100000.0, 100000.0, "m", comment="North"),
            ),
            ("AEB_ECU",),
        ),
        Msg(
            "V2X_RemoteMotion",
            0x181,
            "V2X_GW",
            100,
            "5G V2V: speed, heading and message age of a remote vehicle (age = gateway "
            "forwarding time minus the message's generation time).",
            (
                *E2E,
                Sig("VehicleId", 12, 8, comment="Remote vehicle id"),
                Sig("Speed", 20, 14, 0.01, 0.0, 0.0, 100.0, "m/s"),
                Sig("Heading", 34, 16, 0.0001, 0.0, 0.0, 6.2832, "rad", comment="CCW from east"),
                Sig("MsgAge", 50, 10, 1.0, 0.0, 0.0, 1023.0, "ms", comment="1023 = or older"),
            ),
            ("AEB_ECU",),
        ),
        *(
            Msg(
                name,
                fid,
                "V2X_GW",
                100,
                f"SecOC-style authenticator of {covers}, sent right after it: truncated "
                "freshness value and truncated HMAC-SHA256 over the data ID (AuthTarget), those "
                "payloads and the full freshness (see aeb_hil/dbc/secoc.py). The ECU uses the V2X "
                "data only once its authenticator verifies.",
                (
                    Sig("AuthTarget", 0, 4, choices=AUTH_TARGET, comment="Data ID"),
                    Sig("Freshness", 8, 24, comment="Low 24 bits of the freshness counter"),
                    Sig("Mac", 32, 32, comment="HMAC-SHA256 truncated to 32 bits"),
                ),
                ("AEB_ECU",),
                e2e=False,
            )
            for name, fid, covers in (
                ("V2X_RemoteAuth", 0x182, "V2X_RemotePos + V2X_RemoteMotion"),
                ("V2X_MapAuth", 0x189, "V2X_FrictionMap"),
            )
        ),
        Msg(
            "V2X_FrictionMap",
            0x188,
            "V2X_GW",
            100,
            "5G V2I: active friction map entry for the road segment ahead (potential friction "
            "estimated by other vehicles' Cyber Tyres).",
            (
                *E2E,
                Sig("EntryValid", 12, 1, comment="1 = an entry is available"),
                Sig("SegmentId", 16, 12, comment="Road segment"),
                Sig("MuPotential", 28, 8, 0.01, 0.0, 0.0, 1.5, "", comment="Potential mu"),
                Sig("Confidence", 36, 7, 0.01, 0.0, 0.0, 1.0, "", comment="0..1"),
                Sig("Age", 43, 12, 0.1, 0.0, 0.0, 409.5, "s", comment="Age of the entry"),
            ),
            ("AEB_ECU",),
        ),
    ]


def vehicle_messages() -> list[Msg]:
    return [*_ecu_messages(), *_chassis_messages(), *_gnss_v2x_messages()]


VEHICLE_NODES = (
    ("AEB_ECU", "Autonomous emergency braking ECU (device under test)"),
    ("ESC", "Electronic stability control: wheel speeds, reference speed, brake hydraulics"),
    ("ACU", "Airbag control unit with the IMU"),
    ("VCU", "Vehicle control unit: pedals, powertrain"),
    ("RADAR_FLR", "Front long-range radar"),
    ("RADAR_SRR_L", "Front-left short-range radar"),
    ("RADAR_SRR_R", "Front-right short-range radar"),
    ("CYBER_TYRE", "Pirelli Cyber Tyre receiver (four smart tyres)"),
    ("GNSS", "RTK GNSS receiver (u-blox ZED-F9P class)"),
    ("V2X_GW", "5G V2X gateway (receiver of V2V and V2I messages)"),
)

# ---------------------------------------------------------------------------------------------
# hil.dbc
# ---------------------------------------------------------------------------------------------
HIL_NODE = ((1, "Ecu"), (2, "Runner"), (3, "Dut"), (4, "Recorder"))
HIL_COMMAND = ((0, "None"), (1, "Start"), (2, "Stop"), (3, "Reset"), (4, "Shutdown"))
HIL_STATUS = ((0, "Idle"), (1, "Running"), (2, "Ended"), (3, "Error"))
HIL_END = (
    (0, "None"),
    (1, "EgoStopped"),
    (2, "Collision"),
    (3, "TargetCleared"),
    (4, "Timeout"),
    (5, "Aborted"),
    (6, "NodeLost"),
    (7, "EgoCleared"),
    (8, "ScenarioEnd"),
)

HIL_NODES = (
    ("HIL_RUNNER", "Test runner: run control, verdicts"),
    ("PLANT", "Plant simulator: master of simulated time in lockstep"),
    ("AEB_ECU", "ECU under test (only when it speaks lockstep)"),
)


def hil_messages() -> list[Msg]:
    return [
        Msg(
            "HIL_Tick",
            0x7F0,
            "PLANT",
            10,
            "Lockstep: the plant has sent every frame due up to simulated step Step (1 ms "
            "steps); each lockstep node runs the work due at that step and answers HIL_TickDone "
            "with the same Step and RunId. One tick per 10 ms (the AEB_BrakeRequest period); "
            "Step 0, repeated every 20 ms until answered, is the handshake (no work is due). "
            "No answer within 5 s: the DUT has hung. See docs/dut-contract.md.",
            (
                Sig("Step", 0, 32, unit="ms", comment="Simulated time in ms since run start"),
                Sig("RunId", 32, 16, comment="Run identifier: answer it unchanged"),
            ),
            ("AEB_ECU", "HIL_RUNNER"),
            e2e=False,
            dlc=6,
        ),
        Msg(
            "HIL_TickDone",
            0x7F1,
            "AEB_ECU",
            10,
            "Lockstep: a node finished the work due at Step (its outputs are already on the bus).",
            (
                Sig("Step", 0, 32, unit="ms", comment="The Step of the HIL_Tick answered"),
                Sig(
                    "NodeId",
                    32,
                    8,
                    choices=HIL_NODE,
                    comment="The device under test answers as Ecu (1) or Dut (3)",
                ),
                Sig("RunId", 40, 16, comment="The RunId of the HIL_Tick answered"),
            ),
            ("PLANT",),
            e2e=False,
            dlc=7,
        ),
        Msg(
            "HIL_RunControl",
            0x7E0,
            "HIL_RUNNER",
            0,
            "Run control from the runner: start, stop, reset, shutdown, with scenario and run id.",
            (
                Sig("Command", 0, 4, choices=HIL_COMMAND),
                Sig("ScenarioId", 8, 16),
                Sig("RunId", 24, 16),
            ),
            ("PLANT", "AEB_ECU"),
            e2e=False,
            dlc=5,
        ),
        Msg(
            "HIL_RunStatus",
            0x7E1,
            "PLANT",
            100,
            "Plant run status: sent once when a run ends (Status Ended, why, the last simulated "
            "step, the run's RunId); a DUT may use it to know the run is over.",
            (
                Sig("Status", 0, 3, choices=HIL_STATUS),
                Sig("EndReason", 3, 4, choices=HIL_END),
                Sig("Step", 8, 32, unit="ms"),
                Sig("RunId", 40, 16),
            ),
            ("HIL_RUNNER",),
            e2e=False,
            dlc=7,
        ),
    ]


# ---------------------------------------------------------------------------------------------
def render(title: str, nodes: tuple[tuple[str, str], ...], msgs: list[Msg]) -> str:
    lines = [
        'VERSION "aeb-hil 1.0"',
        "",
        "NS_ :",
        "\tCM_",
        "\tBA_DEF_",
        "\tBA_",
        "\tVAL_",
        "\tBA_DEF_DEF_",
        "",
        "BS_:",
        "",
        "BU_: " + " ".join(n for n, _ in nodes),
        "",
    ]
    ids = [m.frame_id for m in msgs]
    assert len(ids) == len(set(ids)), "duplicate frame id"
    for m in sorted(msgs, key=lambda m: m.frame_id):
        assert m.frame_id < 0x800
        lines.append(f"BO_ {m.frame_id} {m.name}: {m.dlc} {m.sender}")
        used = 0
        for s in m.signals:
            bits = ((1 << s.length) - 1) << s.start
            assert not used & bits, f"{m.name}.{s.name} overlaps"
            assert s.start + s.length <= 8 * m.dlc, f"{m.name}.{s.name} beyond DLC"
            used |= bits
            lo, hi = s.limits()
            sign = "-" if s.signed else "+"
            rx = ",".join(m.receivers)
            lines.append(
                f" SG_ {s.name} : {s.start}|{s.length}@1{sign} ({num(s.scale)},{num(s.offset)}) "
                f'[{num(lo)}|{num(hi)}] "{s.unit}" {rx}'
            )
        lines.append("")
    lines.append("")
    lines.append(f'CM_ "{title}";')
    for n, text in nodes:
        lines.append(f'CM_ BU_ {n} "{text}";')
    for m in sorted(msgs, key=lambda m: m.frame_id):
        lines.append(f'CM_ BO_ {m.frame_id} "{m.comment}";')
        for s in m.signals:
            if s.comment:
                lines.append(f'CM_ SG_ {m.frame_id} {s.name} "{s.comment}";')
    lines += _attribute_lines(msgs)
    lines.append("")
    return "\n".join(lines)


def _attribute_lines(msgs: list[Msg]) -> list[str]:
    """BA_DEF_, BA_DEF_DEF_, BA_ and VAL_ lines of a DBC."""
    lines = [
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;',
        'BA_DEF_ BO_ "GenMsgSendType" ENUM "Cyclic","Event";',
        'BA_DEF_ BO_ "E2EProtected" ENUM "No","Yes";',
        'BA_DEF_ "BusType" STRING ;',
        'BA_DEF_ "Baudrate" INT 1000 1000000;',
        'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
        'BA_DEF_DEF_ "GenMsgSendType" "Cyclic";',
        'BA_DEF_DEF_ "E2EProtected" "No";',
        'BA_DEF_DEF_ "BusType" "CAN";',
        'BA_DEF_DEF_ "Baudrate" 500000;',
        'BA_ "BusType" "CAN";',
        'BA_ "Baudrate" 500000;',
    ]
    for m in sorted(msgs, key=lambda m: m.frame_id):
        lines.append(f'BA_ "GenMsgCycleTime" BO_ {m.frame_id} {m.cycle_ms};')
        if m.cycle_ms == 0:
            lines.append(f'BA_ "GenMsgSendType" BO_ {m.frame_id} 1;')
        if m.e2e:
            lines.append(f'BA_ "E2EProtected" BO_ {m.frame_id} 1;')
    for m in sorted(msgs, key=lambda m: m.frame_id):
        for s in m.signals:
            if s.choices:
                vals = " ".join(f'{v} "{label}"' for v, label in s.choices)
                lines.append(f"VAL_ {m.frame_id} {s.name} {vals} ;")
    return lines


# ---------------------------------------------------------------------------------------------
# enums.py: the VAL_ tables (and the naming facts of the message set) as Python
# ---------------------------------------------------------------------------------------------
# class name, its docstring, (message, signal) whose VAL_ table it is, the table
ENUMS: tuple[tuple[str, str, tuple[tuple[str, str], ...], tuple[tuple[int, str], ...]], ...] = (
    (
        "AebState",
        "Overall AEB function state.",
        (("AEB_BrakeRequest", "AebState"),),
        AEB_STATE,
    ),
    ("AebStage", "Braking stage of the request.", (("AEB_BrakeRequest", "AebStage"),), AEB_STAGE),
    (
        "ActiveSystem",
        "Which AEB logic is configured / currently drives the request.",
        (("AEB_BrakeRequest", "ActiveSystem"), ("AEB_Status", "ConfiguredSystem")),
        ACTIVE_SYSTEM,
    ),
    ("AebTrigger", "What started the braking.", (("AEB_Status", "AebTrigger"),), AEB_TRIGGER),
    (
        "ActuationMode",
        "Which signal of AEB_BrakeRequest the brakes act on.",
        (("AEB_BrakeRequest", "ActuationMode"),),
        ACTUATION_MODE,
    ),
    (
        "AuthTarget",
        "What a V2X authenticator frame covers: its SecOC data ID.",
        (("V2X_RemoteAuth", "AuthTarget"), ("V2X_MapAuth", "AuthTarget")),
        AUTH_TARGET,
    ),
    (
        "TyreStatus",
        "Cyber Tyre sensor status.",
        tuple((f"CyberTyre_{w}", "Status") for w, _ in WHEELS),
        TYRE_STATUS,
    ),
    ("FixType", "GNSS fix quality.", (("GNSS_Position", "FixType"),), GNSS_FIX),
    ("NodeId", "Lockstep node identifiers.", (("HIL_TickDone", "NodeId"),), HIL_NODE),
    ("RunCommand", "Run control commands.", (("HIL_RunControl", "Command"),), HIL_COMMAND),
    ("RunStatus", "Plant run status.", (("HIL_RunStatus", "Status"),), HIL_STATUS),
    ("EndReason", "Why a run ended.", (("HIL_RunStatus", "EndReason"),), HIL_END),
)


def enum_member_name(label: str) -> str:
    """DBC label (CamelCase) -> Python member name: ``TypeBProfile`` -> ``TYPE_B_PROFILE``,
    ``TtcV2X`` -> ``TTC_V2X``."""
    out = []
    for i, ch in enumerate(label):
        prev = label[i - 1] if i else ""
        nxt = label[i + 1] if i + 1 < len(label) else ""
        if i and ch.isupper() and (prev.islower() or (prev.isupper() and nxt.islower())):
            out.append("_")
        out.append(ch.upper())
    return "".join(out)


def render_enums() -> str:
    lines = [
        '"""The VAL_ tables of ``vehicle.dbc`` and ``hil.dbc`` as Python enumerations, and the'
        " naming",
        "facts of the message set (wheels, radars, object slots).",
        "",
        "GENERATED by ``python -m aeb_hil.dbc.generate`` from the same tables as the DBC files: do"
        " not",
        "edit; ``tests/unit/test_dbc.py`` checks that the committed file is what the generator"
        " writes.",
        '"""',
        "",
        "from __future__ import annotations",
        "",
        "from enum import IntEnum, IntFlag",
        "",
    ]
    for name, doc, where, table in ENUMS:
        signals = ", ".join(f"``{m}.{s}``" for m, s in where[:2])
        more = f" (and {len(where) - 2} more)" if len(where) > 2 else ""
        wrapped = textwrap.wrap(f"{doc} VAL_ of {signals}{more}.", 92)
        wrapped[0] = '    """' + wrapped[0]
        wrapped[-1] += '"""'
        body = [f"    {t}".rstrip() if n else t for n, t in enumerate(wrapped)]
        lines += ["", f"class {name}(IntEnum):", *body, ""]
        lines += [f"    {enum_member_name(label)} = {value}" for value, label in table]
        lines.append("")
    lines += [
        "",
        "class FaultFlag(IntFlag):",
        '    """Bits of ``AEB_Status.FaultFlags``: which input group is stale or corrupted."""',
        "",
    ]
    lines += [f"    {name} = {1 << bit}  # bit {bit}" for bit, name, _ in FAULT_FLAGS]
    lines += [
        "",
        "",
        "class RadarSensor(IntEnum):",
        '    """The three radars; each sends ``RADAR_SLOTS`` object frames'
        ' ``<prefix>_Obj<slot>``."""',
        "",
    ]
    members = [RADAR_MEMBER[node] for _, node, _, _ in RADARS]
    for index, ((prefix, _, _, text), member) in enumerate(zip(RADARS, members, strict=True)):
        lines.append(f"    {member} = {index}  # {prefix}: {text}")
    lines += [
        "",
        "",
        "RADAR_PREFIX: dict[RadarSensor, str] = {",
        *(
            f'    RadarSensor.{member}: "{prefix}",'
            for (prefix, _, _, _), member in zip(RADARS, members, strict=True)
        ),
        "}",
        f"RADAR_SLOTS = {RADAR_SLOTS}  # object frames per radar",
        "#: the command line's names of the AEB systems (``--system``): ActiveSystem, kebab case",
        "SYSTEM_NAMES: dict[str, ActiveSystem] = {",
        *(
            f'    "{enum_member_name(label).lower().replace("_", "-")}": '
            f"ActiveSystem.{enum_member_name(label)},"
            for _, label in ACTIVE_SYSTEM
        ),
        "}",
        "WHEELS = ("
        + ", ".join(f'"{w}"' for w, _ in WHEELS)
        + ")  # order of every per-wheel tuple",
        "#: every message of vehicle.dbc and of hil.dbc (a file without one is not the contract)",
        "VEHICLE_MESSAGES = frozenset(",
        "    {",
        *(f'        "{m.name}",' for m in sorted(vehicle_messages(), key=lambda m: m.name)),
        "    }",
        ")",
        "HIL_MESSAGES = frozenset(",
        "    {",
        *(f'        "{m.name}",' for m in sorted(hil_messages(), key=lambda m: m.name)),
        "    }",
        ")",
        "",
    ]
    return "\n".join(lines)


def build() -> dict[str, str]:
    vehicle = vehicle_messages()
    return {
        "enums.py": render_enums(),
        "vehicle.dbc": render(
            "aeb-hil vehicle bus: what a production intersection AEB ECU sees (500 kbit/s)",
            VEHICLE_NODES,
            vehicle,
        ),
        "hil.dbc": render(
            "aeb-hil bench-only frames: lockstep time and run control (never on a vehicle bus)",
            HIL_NODES,
            hil_messages(),
        ),
    }


def main() -> int:
    for name, text in build().items():
        (HERE / name).write_text(text, encoding="ascii")
        print(f"wrote aeb_hil/dbc/{name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
