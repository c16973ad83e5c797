"""The GCS's mission transfers: ``missions.wire.mission_client`` (the protocol, the same
client the companion downloads with), plus the fixed envelope of what the GCS uploads.

The state machine runs in the link thread (``handle`` for each message, ``tick`` for
timers), so that each request is answered at once, whatever the vehicle's speed-up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from missions.frames import GeodeticOrigin
from missions.mission import RELATIVE_ALT_FRAMES, Mission, MissionError
from missions.mission_io import validate_mission
from missions.wire import mission_client as protocol
from missions.wire.mission_client import MISSION_TYPE, TransferStatus, ack_name

__all__ = ["MISSION_TYPE", "MissionClient", "TransferStatus", "UploadEnvelope", "ack_name"]


@dataclass(frozen=True)
class UploadEnvelope:
    """What the GCS sends to a vehicle at all, whatever a plan file says about itself
    (a file's own ``axis_speed_limit_m_s`` is the file's claim, not a limit). Lab
    scale, as the SITL's defaults: the paper's 0.5 m/s axis limit, the SITL's geofence
    (GF_MAX_HOR_DIST 100 m, GF_MAX_VER_DIST 30 m) and mission size (500 items)."""

    max_speed_m_s: float = 0.5
    max_distance_m: float = 100.0  # horizontal, from the planned home (else item 0)
    max_height_m: float = 30.0  # above the planned home
    max_depth_m: float = 30.0  # below it (a landing pad lower than the take-off)
    max_items: int = 500

    def check(self, mission: Mission) -> None:
        """MissionError naming the item unless the mission fits."""
        validate_mission(mission, max_speed_m_s=self.max_speed_m_s)
        if len(mission.items) > self.max_items:
            raise MissionError(f"{len(mission.items)} items > {self.max_items}")
        origin = _reference(mission)
        if origin is None:
            return
        for index, item in enumerate(mission.items):
            if not (item.has_position and item.is_global) or (item.x, item.y) == (0.0, 0.0):
                continue  # no position, or QGC's "here"
            relative = item.frame in RELATIVE_ALT_FRAMES
            if relative or mission.planned_home is not None:  # else: AMSL, no home to compare
                height = item.z if relative else item.z - origin.alt_m
                if not -self.max_depth_m <= height <= self.max_height_m:
                    raise MissionError(f"item {index}: {height:.4g} m above home outside "
                                       f"[-{self.max_depth_m:g}, {self.max_height_m:g}] m",
                                       field="z")
            east, north, _ = origin.geodetic_to_enu(item.x, item.y, origin.alt_m)
            distance = math.hypot(east, north)
            if not distance <= self.max_distance_m:
                raise MissionError(f"item {index}: {distance:.0f} m from home > "
                                   f"{self.max_distance_m:g} m", field="x")


def _reference(mission: Mission) -> GeodeticOrigin | None:
    if mission.planned_home is not None:
        return GeodeticOrigin(*mission.planned_home)
    for item in mission.items:
        if item.is_global and item.has_position and (item.x, item.y) != (0.0, 0.0):
            # the first item's horizontal position; heights relative to home as flown
            return GeodeticOrigin(item.x, item.y, 0.0)
    return None


class MissionClient(protocol.MissionClient):
    """The protocol client; an upload must first fit the fixed ``envelope``."""

    def __init__(self, send: Callable[[mavlink2.MAVLink_message], bool], *,
                 target: tuple[int, int] = (1, 1), timeout_s: float = 1.5,
                 retries: int = 5, envelope: UploadEnvelope = UploadEnvelope()) -> None:
        super().__init__(send, target=target, timeout_s=timeout_s, retries=retries)
        self.envelope = envelope

    def upload(self, mission: Mission) -> bool:
        """Start uploading ``mission``; False if a transfer is already running,
        MissionError (nothing sent) unless it fits the fixed ``envelope``."""
        self.envelope.check(mission)
        return super().upload(mission)
