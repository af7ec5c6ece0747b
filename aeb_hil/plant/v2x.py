"""The 5G V2X gateway of the ego: V2V messages over the link model, authenticated frames out.

The target's GNSS fix is broadcast as a V2V message (:func:`V2xGateway.offer`); the 5G link
(latency, jitter, loss, in order: :mod:`aeb_hil.plant.sensors`) decides when it reaches the
ego's gateway, which then forwards it as ``V2X_RemotePos`` + ``V2X_RemoteMotion``. Every
forwarded message and every ``V2X_FrictionMap`` frame is followed by its SecOC-style
authenticator (:mod:`aeb_hil.dbc.secoc`); without a key the gateway cannot authenticate and
sends no authenticator (an ECU then never uses V2X data).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from aeb_hil.dbc.secoc import FreshnessStore, SecOcSender
from aeb_hil.plant import sensors

TARGET_VEHICLE_ID = 1  # the V2V identity of the target
MSG_AGE_MAX_MS = 1023.0  # V2X_RemoteMotion.MsgAge saturates here ("1023 = or older")


class V2xGateway:
    """The link's in-flight messages and the gateway's SecOC freshness counter."""

    def __init__(
        self,
        link: sensors.Link5GParams,
        rng: np.random.Generator,
        key: bytes | None,
        freshness: FreshnessStore | None = None,
    ) -> None:
        self.params = link
        self.rng = rng
        self.state: sensors.Link5GState[sensors.V2VMessage] = sensors.Link5GState()
        self.secoc = SecOcSender(key, freshness) if key else None

    def offer(self, now_s: float, message: sensors.V2VMessage) -> None:
        """A remote vehicle broadcasts ``message`` at ``now_s`` (it may be lost on the way)."""
        self.state = sensors.link_send(self.state, now_s, message, self.params, self.rng)

    def delivered(self, now_s: float) -> tuple[sensors.V2VMessage, ...]:
        """Messages the link delivers at or before ``now_s``, in order."""
        flight = self.state.in_flight
        if not flight or flight[0][0] > now_s:
            return ()
        self.state, messages = sensors.link_deliver(self.state, now_s)
        return messages

    def authenticator(self, target: int, payloads: bytes) -> dict[str, Any] | None:
        """Signals of the authenticator frame of ``payloads`` (None without a key)."""
        if self.secoc is None:
            return None
        return self.secoc.authenticate(target, payloads)  # type: ignore[arg-type]


def remote_pos_signals(message: sensors.V2VMessage) -> dict[str, Any]:
    return {"VehicleId": message.vehicle_id, "PosX": message.x_m, "PosY": message.y_m}


def remote_motion_signals(message: sensors.V2VMessage, now_s: float) -> dict[str, Any]:
    age_ms = min(MSG_AGE_MAX_MS, max(0.0, sensors.message_age_s(message, now_s) * 1000.0))
    return {
        "VehicleId": message.vehicle_id,
        "Speed": message.speed_mps,
        "Heading": message.heading_rad % (2 * math.pi),
        "MsgAge": round(age_ms),
    }
