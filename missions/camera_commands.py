"""A mission's camera and gimbal commands, carried out alike by both pilots.

The SITL's AUTO.MISSION and the companion (the one flying OFFBOARD) run the same
``CameraScheduler`` on the items they reach and the positions they fly, so one plan takes
the same images whichever pilot flies it. What each command does here (PX4's
camera_trigger and gimbal behaviour, reduced to a camera that saves the frame it sees):

- IMAGE_START_CAPTURE (2000): param2 interval (s), param3 total images. Count 1 (or an
  interval of 0): one image now. Count N > 1: N images ``interval`` apart, the first
  now. Count 0: one every ``interval`` until IMAGE_STOP_CAPTURE (2001).
- DO_DIGICAM_CONTROL (203): param5 (x) "shoot" = 1: one image now; other values shoot
  nothing (MAVLink: "0: ignore, 1: shot or start filming").
- DO_SET_CAM_TRIGG_DIST (206): param1 distance (m) > 0 starts distance triggering (an
  image each time the vehicle is ``distance`` from the last one, horizontally, as PX4's
  camera_trigger measures; param3 = 1, as QGC writes it, also shoots at once); 0 stops.
- DO_MOUNT_CONTROL (205) in MAV_MOUNT_MODE_MAVLINK_TARGETING (param7 = 2) and
  DO_GIMBAL_MANAGER_PITCHYAW (1000): param1 pitch (deg, 0 the horizon, -90 straight
  down), clipped to the camera's range. The camera has no roll or yaw axis: a roll or
  yaw other than 0 (or NaN, "unchanged") is not carried out and is listed.

``camera_findings`` lists, before flight, what a vehicle with a given
``CameraCapability`` cannot carry out of these items (and of every other camera item);
nothing is dropped silently. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from missions.mission import MissionItem, command_name

IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE = 2000, 2001
DO_DIGICAM_CONTROL, DO_SET_CAM_TRIGG_DIST = 203, 206
DO_MOUNT_CONTROL, DO_GIMBAL_MANAGER_PITCHYAW = 205, 1000
#: The commands a camera here carries out (the others of missions.mission_io's camera and
#: gimbal commands are listed as not carried out).
CAMERA_COMMANDS = frozenset({IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE, DO_DIGICAM_CONTROL,
                             DO_SET_CAM_TRIGG_DIST})
GIMBAL_COMMANDS = frozenset({DO_MOUNT_CONTROL, DO_GIMBAL_MANAGER_PITCHYAW})
#: Camera and gimbal commands not carried out by any camera here, with why.
NOT_CARRIED_OUT: dict[int, str] = {
    202: "DO_DIGICAM_CONFIGURE: the simulated camera has no settings to configure",
    204: "DO_MOUNT_CONFIGURE: the mount's mode is not configurable here",
    214: "DO_SET_CAM_TRIGG_INTERVAL: not carried out (use IMAGE_START_CAPTURE's interval)",
    530: "SET_CAMERA_MODE: the camera has one mode (images)",
    531: "SET_CAMERA_ZOOM: the camera has no zoom",
    532: "SET_CAMERA_FOCUS: the camera has a fixed focus",
    1001: "DO_GIMBAL_MANAGER_CONFIGURE: one gimbal, always controlled by the mission",
    2500: "VIDEO_START_CAPTURE: no video is recorded",
    2501: "VIDEO_STOP_CAPTURE: no video is recorded",
}
MAV_MOUNT_MODE_MAVLINK_TARGETING = 2
#: Pitch of a camera looking straight down (the SITL's camera at rest).
NADIR_PITCH_DEG = -90.0
#: CAMERA_IMAGE_CAPTURED image_index of a flight's first mission capture (both pilots):
#: the interruption protocol's object captures are object id * 100 + k, below it.
MISSION_IMAGE_INDEX0 = 100000
#: Interval captures are never closer than this (s): a 0.001 s interval would flood.
MIN_INTERVAL_S = 0.1


@dataclass(frozen=True)
class CameraCapability:
    """What the vehicle's camera can do: save images (``capture_reason`` says why not)
    and pitch between ``pitch_range_deg`` (None: fixed, looking straight down)."""

    captures: bool = True
    pitch_range_deg: tuple[float, float] | None = None
    capture_reason: str = ""

    def __post_init__(self) -> None:
        r = self.pitch_range_deg
        if r is not None and not (len(r) == 2 and all(map(math.isfinite, r))
                                  and -180.0 <= r[0] <= r[1] <= 180.0):
            raise ValueError(f"pitch_range_deg must be (min, max) degrees, got {r}")

    def clip_pitch_deg(self, pitch_deg: float) -> float:
        lo, hi = self.pitch_range_deg or (NADIR_PITCH_DEG, NADIR_PITCH_DEG)
        return min(max(pitch_deg, lo), hi)


@dataclass(frozen=True)
class CameraFinding:
    """What the camera does not carry out of one item ("item N (NAME): why")."""

    index: int
    reason: str


def _unset(value: float) -> bool:
    return math.isnan(value) or value == 0.0


def item_findings(index: int, item: MissionItem,
                  capability: CameraCapability) -> list[CameraFinding]:
    """What ``capability`` leaves undone of one camera or gimbal item (empty: all done)."""
    where = f"item {index} ({command_name(item.command)})"
    c = item.command
    if c in NOT_CARRIED_OUT:
        return [CameraFinding(index, f"{where}: {NOT_CARRIED_OUT[c]}")]
    if c in CAMERA_COMMANDS:
        if not capability.captures:
            why = capability.capture_reason or "no camera"
            return [CameraFinding(index, f"{where}: no image is taken ({why})")]
        if c == IMAGE_START_CAPTURE and not (math.isfinite(item.param2) and item.param2 >= 0
                                             and math.isfinite(item.param3)
                                             and item.param3 >= 0):
            return [CameraFinding(index, f"{where}: interval {item.param2} s, count "
                                         f"{item.param3}: not a capture it can take")]
        if c == DO_DIGICAM_CONTROL and item.x != 1.0:
            return [CameraFinding(index, f"{where}: param5 (shoot) = {item.x:g}: no shot "
                                         "asked, nothing taken")]
        if c == DO_SET_CAM_TRIGG_DIST and not (math.isfinite(item.param1)
                                               and item.param1 >= 0):
            return [CameraFinding(index, f"{where}: distance {item.param1}: not carried out")]
        return []
    if c not in GIMBAL_COMMANDS:
        return []
    if c == DO_MOUNT_CONTROL and item.z != MAV_MOUNT_MODE_MAVLINK_TARGETING:
        return [CameraFinding(index, f"{where}: mount mode {item.z:g} not carried out (only "
                                     "2, MAVLINK_TARGETING: the camera stays where it is)")]
    out: list[CameraFinding] = []
    if capability.pitch_range_deg is None:
        out.append(CameraFinding(index, f"{where}: the camera is fixed (looking straight "
                                        "down): not pointed"))
        return out
    pitch = item.param1
    if math.isfinite(pitch) and capability.clip_pitch_deg(pitch) != pitch:
        lo, hi = capability.pitch_range_deg
        out.append(CameraFinding(index, f"{where}: pitch {pitch:g} deg outside the camera's "
                                        f"[{lo:g}, {hi:g}] deg: clipped"))
    elif not math.isnan(pitch) and not math.isfinite(pitch):
        out.append(CameraFinding(index, f"{where}: pitch {pitch}: not pointed"))
    axes = (("roll", item.param2), ("yaw", item.param3)) if c == DO_MOUNT_CONTROL else (
        ("yaw", item.param2),)
    for name, value in axes:
        if not _unset(value):
            out.append(CameraFinding(index, f"{where}: {name} {value:g} deg not carried out "
                                            f"(the camera has no {name} axis)"))
    return out


def camera_findings(items: tuple[MissionItem, ...] | list[MissionItem],
                    capability: CameraCapability) -> list[CameraFinding]:
    """Every camera and gimbal item's findings, in item order (the list shown before
    flight)."""
    out: list[CameraFinding] = []
    for index, item in enumerate(items):
        out.extend(item_findings(index, item, capability))
    return out


@dataclass(frozen=True)
class Capture:
    """One image the mission asked for: when, where (world ENU), which item asked, and its
    number in the flight (0, 1, 2, ...; CAMERA_IMAGE_CAPTURED's image_index)."""

    time_s: float
    pos_enu_m: np.ndarray
    item_index: int
    sequence: int


@dataclass
class CameraScheduler:
    """The camera's state through one flight: call ``command`` for each camera or gimbal
    item as the flight reaches it and ``update`` every control period; both return the
    captures due. ``pitch_deg`` is where the gimbal points now."""

    capability: CameraCapability
    pitch_deg: float = NADIR_PITCH_DEG
    captures: int = 0
    _distance_m: float = 0.0
    _last_shot_xy: np.ndarray | None = None
    _distance_item: int = -1
    _interval_s: float = 0.0
    _next_shot_s: float = math.inf
    _remaining: int | None = None  # interval images still to take (None: until stopped)
    _interval_item: int = -1
    done_items: list[int] = field(default_factory=list)

    def _shoot(self, time_s: float, pos: np.ndarray, item_index: int) -> Capture:
        shot = Capture(time_s, np.array(pos, dtype=float), item_index, self.captures)
        self.captures += 1
        return shot

    def command(self, index: int, item: MissionItem, time_s: float,
                pos_enu_m: np.ndarray) -> list[Capture]:
        """Carry out item ``index`` (reached now at ``pos_enu_m``); the captures it takes."""
        if item_findings(index, item, self.capability) and not self._partly(item):
            return []
        self.done_items.append(index)
        c = item.command
        pos = np.asarray(pos_enu_m, dtype=float)
        if c == DO_DIGICAM_CONTROL:
            return [self._shoot(time_s, pos, index)]
        if c == DO_SET_CAM_TRIGG_DIST:
            self._distance_m = float(item.param1)
            self._distance_item = index
            if self._distance_m <= 0.0:
                self._last_shot_xy = None
                return []
            self._last_shot_xy = pos[:2].copy()
            return [self._shoot(time_s, pos, index)] if item.param3 == 1.0 else []
        if c == IMAGE_START_CAPTURE:
            interval, count = float(item.param2), int(item.param3)
            if count == 1 or interval <= 0.0:
                self._next_shot_s = math.inf
                return [self._shoot(time_s, pos, index)]
            self._interval_s = max(interval, MIN_INTERVAL_S)
            self._remaining = count - 1 if count > 0 else None
            self._interval_item = index
            self._next_shot_s = time_s + self._interval_s
            return [self._shoot(time_s, pos, index)]
        if c == IMAGE_STOP_CAPTURE:
            self._next_shot_s = math.inf
            return []
        if c in GIMBAL_COMMANDS and math.isfinite(item.param1):
            self.pitch_deg = self.capability.clip_pitch_deg(float(item.param1))
        return []

    def _partly(self, item: MissionItem) -> bool:
        """A gimbal item whose pitch is carried out though its yaw (or a clip) is listed."""
        return (item.command in GIMBAL_COMMANDS and self.capability.pitch_range_deg is not None
                and math.isfinite(item.param1)
                and (item.command != DO_MOUNT_CONTROL
                     or item.z == MAV_MOUNT_MODE_MAVLINK_TARGETING))

    def update(self, time_s: float, pos_enu_m: np.ndarray) -> list[Capture]:
        """The distance and interval captures due at ``time_s``, the vehicle at
        ``pos_enu_m`` (at most one of each per call)."""
        out: list[Capture] = []
        pos = np.asarray(pos_enu_m, dtype=float)
        if self._last_shot_xy is not None and self._distance_m > 0.0 and \
                math.hypot(*(pos[:2] - self._last_shot_xy)) >= self._distance_m:
            self._last_shot_xy = pos[:2].copy()
            out.append(self._shoot(time_s, pos, self._distance_item))
        if time_s >= self._next_shot_s:
            out.append(self._shoot(time_s, pos, self._interval_item))
            if self._remaining is not None:
                self._remaining -= 1
            self._next_shot_s = math.inf if self._remaining == 0 else \
                max(self._next_shot_s + self._interval_s, time_s)
        return out
