"""What the plant's ECUs and sensors put on the bus: the signals of every frame it sends.

:class:`FrameBuilder` turns the plant's state at a step (:class:`PlantView`) into the physical
signal values of one vehicle.dbc message, drawing measurement noise from the run's seeded
streams. Measurements shared by several frames of one step are taken once (wheel speeds for
the two ESC frames, one radar detection per sensor for its object slots, one Cyber Tyre
measurement for the four wheels). Injected faults silence a frame (:meth:`silenced`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from aeb_hil.dbc.enums import RADAR_PREFIX, WHEELS, RadarSensor
from aeb_hil.plant import sensors, vehicle
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.geometry import Pose
from aeb_hil.plant.truth import STOP_SPEED_MPS
from aeb_hil.plant.v2x import TARGET_VEHICLE_ID, V2xGateway
from aeb_hil.plant.vehicle import VehicleOutputs, VehicleState
from aeb_hil.plant.world import IntersectionParams

BRAKE_LIGHT_BAR = 0.5  # master-cylinder pressure above which the brakes count as applied
# (the last was "spare" until the GNSS errors common to both receivers needed a stream: the
# spawn order, and so every other stream, is unchanged)
RNG_STREAMS = (
    "radar",
    "wheel",
    "imu",
    "gnss_ego",
    "gnss_target",
    "link",
    "tyre",
    "gnss_common",
)
_PREFIX_SENSOR = {prefix: sensor for sensor, prefix in RADAR_PREFIX.items()}
_EMPTY_OBJECT = {
    "ObjValid": 0,
    "ObjId": 0,
    "DistLong": 0,
    "DistLat": 0,
    "VrelLong": 0,
    "VrelLat": 0,
}


def rng_streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent seeded noise streams, one per sensor family (adding a sensor later does not
    change the noise of the others)."""
    streams = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(s) for name, s in zip(RNG_STREAMS, streams, strict=True)}


@dataclass(frozen=True, slots=True)
class PlantView:
    """The plant's state at step ``k``, as the frame builders see it."""

    k: int
    now_s: float
    vehicle: VehicleState
    outputs: VehicleOutputs | None
    ego: Pose
    target: Pose
    target_velocity_mps: tuple[float, float]
    throttle: float


class FrameBuilder:
    """Signals of the plant's frames; holds the sensors' own state (GNSS errors, caches)."""

    def __init__(
        self,
        config: PlantConfig,
        world: IntersectionParams,
        rng: dict[str, np.random.Generator],
        gateway: V2xGateway,
    ) -> None:
        self.config = config
        self.world = world
        self.rng = rng
        self.gateway = gateway
        self.radars = sensors.DEFAULT_RADARS
        self.wheel_params = sensors.WheelSpeedParams()
        self.imu_params = sensors.ImuParams()
        self.gnss_params = sensors.GnssParams(mode=sensors.GnssMode(config.gnss_mode))
        common = sensors.common_draws(self.gnss_params, rng["gnss_common"])
        self.gnss_ego = sensors.gnss_initial_state(self.gnss_params, rng["gnss_ego"], common)
        self.gnss_target = sensors.gnss_initial_state(self.gnss_params, rng["gnss_target"], common)
        self.map_params = sensors.FrictionMapParams(mu_map=config.mu_map)
        self.tyre_params = sensors.CyberTyreParams()
        self._gnss_last_s: float | None = None
        self._ego_fix: sensors.GnssFix | None = None
        self._wheels_k = -1
        self._wheels: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._radar_cache: dict[str, tuple[sensors.RadarObject, ...]] = {}
        self._tyre_cache: tuple[sensors.CyberTyreMeasurement, ...] = ()
        self._silent_prefix = (
            RADAR_PREFIX[RadarSensor[config.radar_dropout.upper()]]
            if config.radar_dropout
            else None
        )
        self._builders: dict[str, Callable[[PlantView], dict[str, Any]]] = {
            "ESC_VehicleSpeed": self._vehicle_speed,
            "ESC_WheelSpeeds": self._wheel_speeds,
            "ACU_IMU": self._imu,
            "ESC_BrakePressure": self._pressure,
            "VCU_Pedals": self._pedals,
            "GNSS_Position": self._gnss_position,
            "GNSS_Motion": self._gnss_motion,
            "V2X_FrictionMap": self._friction_map,
        }

    def silenced(self, name: str, now_s: float) -> bool:
        """Injected faults: a radar that sends nothing, a GNSS outage (no fix, no V2V)."""
        if self._silent_prefix is not None and name.startswith(self._silent_prefix):
            return True
        outage = self.config.gnss_outage_s
        return outage is not None and now_s >= outage and name.startswith("GNSS_")

    def signals(self, name: str, view: PlantView) -> dict[str, Any]:
        builder = self._builders.get(name)
        if builder is not None:
            return builder(view)
        if name.startswith("Radar"):
            return self._radar(name, view)
        if name.startswith("CyberTyre_"):
            return self._tyre(name, view)
        raise KeyError(f"plant has no model for frame {name}")

    # --- ESC, ACU, VCU --------------------------------------------------------------------
    def _measured_wheels(self, view: PlantView) -> tuple[float, float, float, float]:
        """This step's wheel-speed measurement, shared by the ESC frames of the step."""
        if self._wheels_k != view.k:
            r = self.config.vehicle.wheel_radius_m
            w = view.vehicle.wheel_omega_radps
            true = (w[0] * r, w[1] * r, w[2] * r, w[3] * r)
            self._wheels = sensors.wheel_speeds_measure(true, self.wheel_params, self.rng["wheel"])
            self._wheels_k = view.k
        return self._wheels

    def _vehicle_speed(self, view: PlantView) -> dict[str, Any]:
        braking = view.outputs is not None and view.outputs.master_pressure_bar > BRAKE_LIGHT_BAR
        speed = sensors.esc_vehicle_speed_mps(self._measured_wheels(view), braking)
        return {"SpeedValid": 1, "StandStill": int(speed < STOP_SPEED_MPS), "VehicleSpeed": speed}

    def _wheel_speeds(self, view: PlantView) -> dict[str, Any]:
        meas = self._measured_wheels(view)
        return {f"WheelSpeed{w}": v for w, v in zip(WHEELS, meas, strict=True)}

    def _imu(self, view: PlantView) -> dict[str, Any]:
        m = sensors.imu_measure(view.vehicle.accel_mps2, 0.0, 0.0, self.imu_params, self.rng["imu"])
        return {
            "LongAccel": m.long_accel_mps2,
            "LatAccel": m.lat_accel_mps2,
            "YawRate": m.yaw_rate_radps,
        }

    def _pressure(self, view: PlantView) -> dict[str, Any]:
        out = view.outputs
        if out is None:
            return {
                "AbsActive": 0,
                "BrakeLight": 0,
                "MasterCylPressure": 0.0,
                "FrontAxlePressure": 0.0,
                "RearAxlePressure": 0.0,
            }
        return {
            "AbsActive": int(any(out.abs_mode)),
            "BrakeLight": int(out.master_pressure_bar > BRAKE_LIGHT_BAR),
            "MasterCylPressure": out.master_pressure_bar,
            "FrontAxlePressure": out.front_pressure_bar,
            "RearAxlePressure": out.rear_pressure_bar,
        }

    def _pedals(self, view: PlantView) -> dict[str, Any]:
        return {"AccelPedal": view.throttle, "BrakePedal": 0.0, "BrakeSwitch": 0}

    # --- GNSS and V2X ---------------------------------------------------------------------
    def _gnss(self, view: PlantView) -> None:
        """Sample both vehicles' GNSS (10 Hz); the target's fix goes out over 5G as V2V."""
        now = view.now_s
        dt = 0.0 if self._gnss_last_s is None else now - self._gnss_last_s
        self._gnss_last_s = now
        ego_vel = (view.vehicle.speed_mps, 0.0)
        common = sensors.common_draws(self.gnss_params, self.rng["gnss_common"])
        self.gnss_ego, self._ego_fix = sensors.gnss_step(
            self.gnss_ego,
            view.ego,
            ego_vel,
            now,
            self.gnss_params,
            dt,
            self.rng["gnss_ego"],
            common,
        )
        self.gnss_target, fix = sensors.gnss_step(
            self.gnss_target,
            view.target,
            view.target_velocity_mps,
            now,
            self.gnss_params,
            dt,
            self.rng["gnss_target"],
            common,
        )
        self.gateway.offer(now, sensors.v2v_message(TARGET_VEHICLE_ID, fix))

    def _gnss_position(self, view: PlantView) -> dict[str, Any]:
        self._gnss(view)
        fix = self._ego_fix
        assert fix is not None
        return {"FixType": int(fix.fix_type), "PosX": fix.x_m, "PosY": fix.y_m}

    def _gnss_motion(self, view: PlantView) -> dict[str, Any]:
        fix = self._ego_fix
        if fix is None:  # GNSS_Motion before the first GNSS_Position: take the fix now
            self._gnss(view)
            fix = self._ego_fix
            assert fix is not None
        return {
            "Heading": fix.heading_rad % (2 * math.pi),
            "Speed": fix.speed_mps,
            "Accuracy": fix.h_accuracy_m,
        }

    def _friction_map(self, view: PlantView) -> dict[str, Any]:
        entries = sensors.friction_map_entries(self.map_params, view.now_s)
        if not entries:
            return {"EntryValid": 0, "SegmentId": 0, "MuPotential": 0, "Confidence": 0, "Age": 0}
        e = entries[0]
        return {
            "EntryValid": 1,
            "SegmentId": e.segment_id,
            "MuPotential": e.mu_potential,
            "Confidence": e.confidence,
            "Age": e.age_s,
        }

    # --- radars and Cyber Tyres ------------------------------------------------------------
    def _radar(self, name: str, view: PlantView) -> dict[str, Any]:
        prefix, slot_text = name.split("_Obj")
        slot = int(slot_text)
        if slot == 0:  # one detection per sensor and cycle, shared by its slots
            sensor = _PREFIX_SENSOR[prefix]
            self._radar_cache[prefix] = sensors.radar_detect(
                self.radars[int(sensor)],
                view.ego,
                [view.target],
                (view.vehicle.speed_mps, 0.0),
                [view.target_velocity_mps],
                self.world,
                self.rng["radar"],
            )
        objects = self._radar_cache.get(prefix, ())
        if slot < len(objects):
            o = objects[slot]
            return {
                "ObjValid": 1,
                "ObjId": o.object_id,
                "DistLong": o.dx_m,
                "DistLat": o.dy_m,
                "VrelLong": o.vx_rel_mps,
                "VrelLat": o.vy_rel_mps,
            }
        return dict(_EMPTY_OBJECT)

    def _tyre(self, name: str, view: PlantView) -> dict[str, Any]:
        wheel = WHEELS.index(name.split("_")[1])
        if wheel == 0 or not self._tyre_cache:
            out = view.outputs
            fz = out.fz_n if out else vehicle.static_wheel_loads_n(self.config.vehicle)
            fx = out.fx_n if out else (0.0, 0.0, 0.0, 0.0)
            ax = view.vehicle.accel_mps2
            self._tyre_cache = sensors.cyber_tyre_measure(
                fz, fx, self.tyre_params, self.rng["tyre"], (ax, ax, ax, ax)
            )
        m = self._tyre_cache[wheel]
        return {
            "Status": int(m.status),
            "VerticalLoad": m.vertical_load_n,
            "LongForce": m.long_force_n,
            "LongAccel": m.long_accel_mps2,
        }
