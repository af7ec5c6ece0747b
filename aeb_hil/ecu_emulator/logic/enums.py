"""Enumerations shared by the ECU logic and the bus contract.

Each enum mirrors a ``VAL_`` table in ``aeb_hil/dbc/vehicle.dbc``; ``tests/unit/test_dbc.py`` checks
that names and values agree, so the DBC stays the single source of truth for the wire.
"""

from __future__ import annotations

from enum import IntEnum


class AebState(IntEnum):
    """Overall AEB function state (signal ``AEB_Status.AebState``)."""

    OFF = 0  # configured system "none", or AEB switched off
    STANDBY = 1  # armed, no threat
    WARNING = 2  # warning request issued, not braking yet
    BRAKING = 3  # deceleration request active
    HOLD = 4  # ego stopped by AEB; request ended, standstill hold
    FAULT = 5  # a required input is stale or corrupted: function unavailable


class AebStage(IntEnum):
    """Braking stage of the request (signal ``AEB_Status.AebStage``)."""

    NONE = 0
    LEVEL_A = 1
    LEVEL_B = 2
    LEVEL_C = 3
    TYPE_B_PROFILE = 4  # connected Type B exponential profile


class ActiveSystem(IntEnum):
    """Which AEB logic is configured / currently drives the request."""

    NONE = 0
    RADAR = 1
    TYPE_A = 2
    TYPE_B = 3


class AebTrigger(IntEnum):
    """What started the braking (signal ``AEB_Status.AebTrigger``)."""

    NONE = 0
    TTC_RADAR = 1
    TTC_V2X = 2
    BRAKING_DISTANCE = 3
    TYPE_B = 4


class RadarSensor(IntEnum):
    """The three radars of the commercial system."""

    FRONT = 0  # long-range radar, front centre
    LEFT = 1  # short-range radar, front-left corner
    RIGHT = 2  # short-range radar, front-right corner


class TyreStatus(IntEnum):
    """Cyber Tyre sensor status (signal ``CyberTyre_xx.Status``)."""

    OK = 0
    NOT_AVAILABLE = 1
    FAULT = 2


class FaultFlag(IntEnum):
    """Bits of ``AEB_Status.FaultFlags``: which input group is stale or corrupted."""

    SPEED = 1
    IMU = 2
    RADAR = 4
    GNSS = 8
    V2X = 16
    TYRE = 32
    E2E = 64
