"""From the receiver to the logic: the ECU's input snapshot at one tick.

Each function reads the node's :class:`~aeb_hil.bus.receiver.Receiver` (fresh values only: a
message older than its timeout, or one whose frames failed their E2E or SecOC check, is not
there) and returns the pure logic's input types with the fault flag of what is missing. Times
are integer nanoseconds here and float seconds (:func:`aeb_hil.bus.clock.ns_to_s`) in the
logic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from aeb_hil.bus.clock import ns_to_s
from aeb_hil.bus.receiver import Receiver
from aeb_hil.dbc.enums import RADAR_PREFIX, RADAR_SLOTS, WHEELS, FaultFlag, RadarSensor, TyreStatus
from aeb_hil.ecu_emulator.friction import FrictionMeasurement
from aeb_hil.ecu_emulator.logic import ecu as logic
from aeb_hil.ecu_emulator.logic.tracking import Observation

#: (sensor, message) of every radar object slot, in DBC order
RADAR_SLOT_MESSAGES: tuple[tuple[RadarSensor, str], ...] = tuple(
    (sensor, f"{prefix}_Obj{slot}")
    for sensor, prefix in RADAR_PREFIX.items()
    for slot in range(RADAR_SLOTS)
)
TYRE_MESSAGES = tuple(f"CyberTyre_{w}" for w in WHEELS)


@dataclass(frozen=True, slots=True)
class Ego:
    speed_mps: float | None
    accel_mps2: float | None
    flags: int


def ego_motion(rx: Receiver, now_ns: int) -> Ego:
    """ESC vehicle speed (valid only) and IMU longitudinal acceleration."""
    flags = 0
    speed = rx.fresh("ESC_VehicleSpeed", now_ns)
    ego_speed = float(speed["VehicleSpeed"]) if speed and speed["SpeedValid"] else None
    if ego_speed is None:
        flags |= FaultFlag.SPEED
    imu = rx.fresh("ACU_IMU", now_ns)
    ego_accel = float(imu["LongAccel"]) if imu else None
    if imu is None:
        flags |= FaultFlag.IMU
    return Ego(ego_speed, ego_accel, int(flags))


def radar_observations(
    rx: Receiver, now_ns: int, slots: Sequence[tuple[RadarSensor, str]] = RADAR_SLOT_MESSAGES
) -> tuple[list[Observation], frozenset[RadarSensor]]:
    """Every valid object of a fresh slot, and the radars heard from (fresh frames)."""
    observations: list[Observation] = []
    seen: set[RadarSensor] = set()
    for sensor, name in slots:
        obj = rx.fresh(name, now_ns)
        if obj is None:
            continue
        seen.add(sensor)
        if obj["ObjValid"]:
            entry = rx.latest(name)
            assert entry is not None
            observations.append(
                Observation(
                    sensor,
                    int(obj["ObjId"]),
                    ns_to_s(entry.rx_ns),
                    float(obj["DistLong"]),
                    float(obj["DistLat"]),
                    float(obj["VrelLong"]),
                    float(obj["VrelLat"]),
                )
            )
    return observations, frozenset(seen)


def ego_gnss(rx: Receiver, now_ns: int) -> logic.EgoGnss | None:
    """The ego's GNSS fix (position and motion both fresh, a fix), else None."""
    pos = rx.fresh("GNSS_Position", now_ns)
    motion = rx.fresh("GNSS_Motion", now_ns)
    if not (pos and motion and pos["FixType"] != 0):
        return None
    entry = rx.latest("GNSS_Position")
    assert entry is not None
    return logic.EgoGnss(
        x_m=float(pos["PosX"]),
        y_m=float(pos["PosY"]),
        heading_rad=float(motion["Heading"]),
        speed_mps=float(motion["Speed"]),
        accuracy_m=float(motion["Accuracy"]),
        age_s=max(ns_to_s(now_ns) - ns_to_s(entry.rx_ns), 0.0),
        fix_type=int(pos["FixType"]),
    )


def remote_vehicles(rx: Receiver, now_ns: int) -> tuple[logic.RemoteVehicle, ...]:
    """The remote vehicle of the latest authenticated V2V message pair, if both halves are
    fresh and belong to the same vehicle; its age is the gateway's plus our time since."""
    rpos = rx.latest("V2X_RemotePos")
    rmot = rx.latest("V2X_RemoteMotion")
    fresh = rx.is_fresh("V2X_RemotePos", now_ns) and rx.is_fresh("V2X_RemoteMotion", now_ns)
    if not (rpos and rmot and fresh and rpos.signals["VehicleId"] == rmot.signals["VehicleId"]):
        return ()
    age_s = float(rmot.signals["MsgAge"]) / 1000.0 + (ns_to_s(now_ns) - ns_to_s(rmot.rx_ns))
    return (
        logic.RemoteVehicle(
            vehicle_id=int(rpos.signals["VehicleId"]),
            x_m=float(rpos.signals["PosX"]),
            y_m=float(rpos.signals["PosY"]),
            speed_mps=float(rmot.signals["Speed"]),
            heading_rad=float(rmot.signals["Heading"]),
            age_s=age_s,
        ),
    )


def friction_map_mu(rx: Receiver, now_ns: int) -> float | None:
    fmap = rx.fresh("V2X_FrictionMap", now_ns)
    return float(fmap["MuPotential"]) if fmap and fmap["EntryValid"] else None


def friction_measurement(
    rx: Receiver, now_ns: int, last_tyre_rx_ns: int | None
) -> tuple[FrictionMeasurement | None, int | None]:
    """What the friction estimator gets at this tick (None without wheel speeds, IMU and
    pressure), and the receive time of the newest Cyber Tyre frames it used (forces are used
    once, when all four tyres report OK and something new arrived)."""
    wheels = rx.fresh("ESC_WheelSpeeds", now_ns)
    imu = rx.fresh("ACU_IMU", now_ns)
    pressure = rx.fresh("ESC_BrakePressure", now_ns)
    if wheels is None or imu is None or pressure is None:
        return None, last_tyre_rx_ns
    tyres = [rx.fresh(name, now_ns) for name in TYRE_MESSAGES]
    fx = fz = None
    if all(t is not None and t["Status"] == TyreStatus.OK for t in tyres):
        newest = max(e.rx_ns for e in (rx.latest(name) for name in TYRE_MESSAGES) if e)
        if last_tyre_rx_ns is None or newest > last_tyre_rx_ns:
            fx = tuple(float(t["LongForce"]) for t in tyres if t is not None)
            fz = tuple(float(t["VerticalLoad"]) for t in tyres if t is not None)
            last_tyre_rx_ns = newest
    measurement = FrictionMeasurement(
        time_s=ns_to_s(now_ns),
        wheel_speed_mps=tuple(float(wheels[f"WheelSpeed{w}"]) for w in WHEELS),  # type: ignore[arg-type]
        ax_mps2=float(imu["LongAccel"]),
        pressure_front_bar=float(pressure["FrontAxlePressure"]),
        pressure_rear_bar=float(pressure["RearAxlePressure"]),
        tyre_fx_n=fx,  # type: ignore[arg-type]
        tyre_fz_n=fz,  # type: ignore[arg-type]
    )
    return measurement, last_tyre_rx_ns
