"""Mission files by suffix, what a conversion loses, and the flight check.

Reading and the flight check are separate: the readers accept every well-formed file
QGroundControl, Mission Planner and MAVSDK write (``load_mission``), and the flight check
(``check_mission``) then reports, item by item, what this vehicle cannot carry out:

- a finding of severity ``"skip"``: the vehicle passes over the item and flies on, and
  that is safe (camera and gimbal commands, regions of interest, DO_JUMP, DO_LAND_START,
  camera gates: nothing of the flight path depends on them; also a file's cruise or
  hover speed at or above the limit, which no pilot here flies). The mission flies.
  Given a ``CameraCapability`` (``missions.camera_commands``) the camera and gimbal
  items the vehicle's camera carries out give no finding, and the rest say what is not
  done.
- a finding of severity ``"error"``: flying without this item would not be the planned
  flight, or its position is unknown (unsupported navigation commands, terrain frames, an
  altitude QGC never calculated, a structure scan without waypoints, a bad speed). The
  mission must not fly.

``validate_mission`` raises ``MissionCheckError`` (a ``MissionError`` carrying all the
findings) when there is an error and returns the skip findings otherwise.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from missions.camera_commands import (
    CAMERA_COMMANDS,
    GIMBAL_COMMANDS,
    NOT_CARRIED_OUT,
    CameraCapability,
    item_findings,
)
from missions.complex_items import ComplexItem
from missions.mission import (
    NAV_COMMANDS,
    TERRAIN_FRAMES,
    Command,
    Frame,
    Mission,
    MissionError,
    MissionItem,
    command_name,
    wire_int_fits,
    wire_xy_scale,
)
from missions.plan_file import DEFAULT_MAX_BYTES, load_legacy_mission, load_plan, save_plan
from missions.wpl_file import load_wpl, save_wpl

PLAN_SUFFIXES = frozenset({".plan"})
WPL_SUFFIXES = frozenset({".waypoints", ".txt"})
LEGACY_SUFFIXES = frozenset({".mission"})
READ_SUFFIXES = PLAN_SUFFIXES | WPL_SUFFIXES | LEGACY_SUFFIXES

#: Frames accepted for items that fly to a position (x, y are latitude, longitude).
POSITION_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT,
                             Frame.GLOBAL_RELATIVE_ALT_INT})
#: Frames accepted for navigation commands without a position (return to launch).
NAV_FRAMES = POSITION_FRAMES | {Frame.MISSION}
#: Frames accepted for DO_ commands: MAV_FRAME_MISSION as QGC and PX4 write them, and
#: MAV_FRAME_GLOBAL (0), the frame ArduPilot returns them in on a mission download.
DO_FRAMES = frozenset({Frame.MISSION, Frame.GLOBAL})
SPEED_TYPES = {0: "airspeed", 1: "ground speed", 2: "climb speed", 3: "descent speed"}

# Without a camera capability (check_mission(camera=None): a file check, not a vehicle's)
# nothing is known of a camera; the SITL and the companion check with theirs.
_CAMERA = "camera command: no camera in this check (no image is taken for it)"
_GIMBAL = "gimbal command: no gimbal in this check (the camera stays where it is)"
_ROI = "region of interest: not carried out here (the heading is not turned toward it)"
#: Commands the vehicle passes over safely, with what passing over them means.
SKIPPED_COMMANDS: dict[int, str] = {
    202: _CAMERA, 203: _CAMERA, 206: _CAMERA, 214: _CAMERA, 530: _CAMERA, 531: _CAMERA,
    532: _CAMERA, 2000: _CAMERA, 2001: _CAMERA, 2500: _CAMERA, 2501: _CAMERA,
    204: _GIMBAL, 205: _GIMBAL, 1000: _GIMBAL, 1001: _GIMBAL,
    195: _ROI, 196: _ROI, 197: _ROI, 201: _ROI,
    177: "DO_JUMP: not followed (the items it would repeat are flown once)",
    189: "DO_LAND_START: landing-sequence marker, not used (RTL returns straight home)",
    4501: "CONDITION_GATE: camera gate, not waited for (the waypoints around it are flown)",
    3000: "DO_VTOL_TRANSITION: not a VTOL, nothing to do",
}

#: Camera and gimbal items, judged by a CameraCapability when the check is given one.
CAMERA_ITEMS = CAMERA_COMMANDS | GIMBAL_COMMANDS | frozenset(NOT_CARRIED_OUT)

SKIP = "skip"
ERROR = "error"


@dataclass(frozen=True)
class Finding:
    """What the vehicle cannot carry out of one item (or of the mission, ``index`` None)."""

    index: int | None
    severity: str  # SKIP or ERROR
    reason: str  # starts with "item N (NAME): " when there is an item
    field: str | None = None  # the item field at fault (see MissionError.field)

    def __str__(self) -> str:
        return f"{self.severity}: {self.reason}"


class MissionCheckError(MissionError):
    """The flight check found errors; ``findings`` has them all (and the skips)."""

    #: Errors named in the message; the rest are counted (all are in ``findings``).
    SHOWN = 5

    def __init__(self, findings: list[Finding]) -> None:
        errors = [f for f in findings if f.severity == ERROR]
        text = "; ".join(f.reason for f in errors[:self.SHOWN])
        if len(errors) > self.SHOWN:
            text += f"; and {len(errors) - self.SHOWN} more"
        super().__init__(text, field=errors[0].field)
        self.findings = findings


# --- files -------------------------------------------------------------------------------


def load_mission(path: str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Read a .plan, a WPL (.waypoints, .txt) or a QGC legacy .mission file, by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_SUFFIXES:
        return load_plan(path, max_bytes=max_bytes)
    if suffix in WPL_SUFFIXES:
        return load_wpl(path, max_bytes=max_bytes)
    if suffix in LEGACY_SUFFIXES:
        return load_legacy_mission(path, max_bytes=max_bytes)
    raise MissionError(f"{path}: unknown mission file type {suffix!r} "
                       "(expected .plan, .waypoints, .txt or .mission)")


def save_mission(mission: Mission, path: str | os.PathLike[str]) -> None:
    """Write a .plan or a WPL file, chosen by suffix (.mission is read, never written)."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_SUFFIXES:
        save_plan(mission, path)
    elif suffix in WPL_SUFFIXES:
        save_wpl(mission, path)
    else:
        raise MissionError(f"{path}: unknown mission file type {suffix!r} "
                           "(expected .plan, .waypoints or .txt)")


def losses(mission: Mission, suffix: str) -> list[str]:
    """What writing ``mission`` to a file with ``suffix`` leaves out, one line each."""
    suffix = suffix.lower()
    out: list[str] = []
    stale = [c for c in mission.complex_items if not c.intact(mission.items)]
    for c in stale:
        out.append(f"{_describe(c)}: its waypoints were edited one by one, so it is written "
                   "as those waypoints (its own settings are lost)")
    if suffix in WPL_SUFFIXES:
        kept = [c for c in mission.complex_items if c not in stale]
        for c in kept:
            what = "written as its waypoints" if c.items else "not written (it has no waypoints)"
            out.append(f"{_describe(c)}: {what}; WPL has no place for its own settings")
        if mission.notes:
            out.append("notes: WPL has no place for them")
        for name, value in (("cruise speed", mission.cruise_speed_m_s),
                            ("hover speed", mission.hover_speed_m_s)):
            if value is not None:
                out.append(f"{name} {value:g} m/s: WPL has no place for it")
        plan = mission.extra.get("plan", {})
        for key in ("geoFence", "rallyPoints"):
            section = plan.get(key, {})
            if any(section.get(k) for k in ("circles", "polygons", "polygon", "points")):
                out.append(f"{key}: WPL has no place for it")
        if mission.extra.get("powerline"):
            out.append("the powerline section (world coordinates, limits): WPL has no place "
                       "for it")
        if mission.planned_home is None:
            out.append("planned home unknown: written as row 0 at latitude 0, longitude 0")
    elif suffix in PLAN_SUFFIXES and mission.planned_home is None:
        out.append("planned home unknown: written without plannedHomePosition, which "
                   "QGroundControl needs to open the file")
    return out


def wire_losses(mission: Mission) -> list[str]:
    """What an upload (MISSION_ITEM_INT) changes beyond rounding, one line each.

    Always lost, not listed: the file's other content (only items travel), params and z
    beyond float32, latitude/longitude beyond 1e-7 degree (about 1 cm). Listed: each
    complex item (only its waypoints travel), and x, y values that travel as plain
    integers (MAV_FRAME_MISSION, positionless commands) and so lose a fraction, or are
    NaN outside MAV_FRAME_MISSION (sent as 0).
    """
    out = [f"{_describe(c)}: only its waypoints are uploaded" for c in mission.complex_items]
    for index, item in enumerate(mission.items):
        if wire_xy_scale(item.frame, item.command) != 1.0:
            continue
        for name in ("x", "y"):
            value = getattr(item, name)
            unset = math.isnan(value) and item.frame == Frame.MISSION
            if not unset and not (math.isfinite(value) and value == round(value)):
                sent = round(value) if math.isfinite(value) else 0
                out.append(f"item {index} ({command_name(item.command)}): {name} = {value!r} "
                           f"travels as the integer {sent}")
    return out


def _describe(c: ComplexItem) -> str:
    return f"{c.kind} (complex item at item {c.start})"


# --- the flight check --------------------------------------------------------------------


def check_mission(mission: Mission, *, max_speed_m_s: float | None = None,
                  camera: CameraCapability | None = None) -> list[Finding]:
    """Every finding of the flight check, in item order (empty: the vehicle flies it all).

    ``max_speed_m_s``: speeds at or above it are errors (DO_CHANGE_SPEED). The mission's
    cruise and hover speeds (QGC writes its defaults, 15 and 5 m/s, in every plan) are
    not flown here (speeds come from DO_CHANGE_SPEED only), so one at or above the limit
    is a skip finding that says so, not an error. ``camera``: what the vehicle's camera
    does (``missions.camera_commands``); camera and gimbal items it carries out give no
    finding, the rest a skip finding saying what is not done. Without it every camera
    and gimbal item is a skip ("not carried out"). Raises ValueError only for a bad limit.
    """
    if max_speed_m_s is not None and not (math.isfinite(max_speed_m_s) and max_speed_m_s > 0):
        raise ValueError(f"max_speed_m_s must be a positive number, got {max_speed_m_s}")
    findings: list[Finding] = []
    if not mission.items:
        findings.append(Finding(None, ERROR, "mission has no items"))
    if mission.planned_home is not None:
        findings.extend(_lat_lon_alt(None, "planned_home", *mission.planned_home))
    for name, speed in (("cruise_speed_m_s", mission.cruise_speed_m_s),
                        ("hover_speed_m_s", mission.hover_speed_m_s)):
        if speed is not None:
            findings.extend(_file_speed(name, speed, max_speed_m_s))
    for c in mission.complex_items:
        if not c.items and c.intact(mission.items):
            findings.append(Finding(c.start, ERROR, (
                f"before item {c.start}: {c.kind} (QGC complex item): the file has no "
                "waypoints for it (QGroundControl does not save them, it regenerates them) "
                "and they are not generated here; it cannot be flown")))
    for index, item in enumerate(mission.items):
        findings.extend(check_item(index, item, max_speed_m_s=max_speed_m_s, camera=camera))
    return sorted(findings, key=lambda f: -1 if f.index is None else f.index)


def check_item(index: int, item: MissionItem, *, max_speed_m_s: float | None = None,
               camera: CameraCapability | None = None) -> list[Finding]:
    """The flight check's findings for one item (empty: the vehicle carries it out)."""
    name = command_name(item.command)
    where = f"item {index} ({name})"
    scale = wire_xy_scale(item.frame, item.command)
    for field, value in (("x", item.x), ("y", item.y)):
        if not wire_int_fits(value, scale):
            return [Finding(index, ERROR, f"{where}: {field}: {value} does not fit the int32 "
                                          "of MISSION_ITEM_INT", field)]
    if camera is not None and item.command in CAMERA_ITEMS:
        return [Finding(index, SKIP, f.reason) for f in item_findings(index, item, camera)]
    if item.command in SKIPPED_COMMANDS:
        return [Finding(index, SKIP, f"{where}: {SKIPPED_COMMANDS[item.command]}")]
    try:
        command = Command(item.command)
    except ValueError:
        supported = ", ".join(f"{c.value} {c.name}" for c in Command)
        known = f"{name}; " if not name.startswith("command ") else ""
        return [Finding(index, ERROR, f"item {index}: command: {item.command} is not supported "
                                      f"({known}supported: {supported})", "command")]
    if command in NAV_COMMANDS:
        allowed = POSITION_FRAMES
    elif command.name.startswith("NAV_"):
        allowed = NAV_FRAMES
    else:
        allowed = DO_FRAMES
    if item.frame not in allowed:
        names = ", ".join(f"{f} {Frame(f).name}" for f in sorted(allowed))
        why = (" (altitude above terrain: this vehicle has no terrain data)"
               if item.frame in TERRAIN_FRAMES else "")
        return [Finding(index, ERROR, f"{where}: frame: {item.frame} is not supported for this "
                                      f"command{why} (supported: {names})", "frame")]
    findings: list[Finding] = []
    if command in NAV_COMMANDS:
        findings.extend(_lat_lon_alt(index, where, item.x, item.y, item.z))
    if command == Command.NAV_LOITER_TIME and not (math.isfinite(item.param1)
                                                   and item.param1 >= 0):
        findings.append(Finding(index, ERROR, f"{where}: param1 (hold time, s): expected >= 0, "
                                              f"got {item.param1}", "param1"))
    if command == Command.DO_CHANGE_SPEED:
        if item.param1 not in SPEED_TYPES:
            findings.append(Finding(index, ERROR, f"{where}: param1 (speed type): expected one "
                                                  f"of {sorted(SPEED_TYPES)}, got {item.param1}",
                                    "param1"))
        findings.extend(_speed(index, f"{where}: param2 (speed, m/s)", item.param2,
                               max_speed_m_s, field="param2"))
    return findings


def validate_mission(mission: Mission, *, max_speed_m_s: float | None = None,
                     camera: CameraCapability | None = None) -> list[Finding]:
    """The skip findings, or MissionCheckError (naming item and field) if any error."""
    findings = check_mission(mission, max_speed_m_s=max_speed_m_s, camera=camera)
    if any(f.severity == ERROR for f in findings):
        raise MissionCheckError(findings)
    return findings


def validate_item(index: int, item: MissionItem, *,
                  max_speed_m_s: float | None = None) -> list[Finding]:
    """The item's skip findings, or MissionCheckError (with ``field`` set) on an error."""
    findings = check_item(index, item, max_speed_m_s=max_speed_m_s)
    if any(f.severity == ERROR for f in findings):
        raise MissionCheckError(findings)
    return findings


def skipped_indices(findings: list[Finding]) -> frozenset[int]:
    """Item indices the vehicle passes over (the skip findings)."""
    return frozenset(f.index for f in findings if f.severity == SKIP and f.index is not None)


def flown_items(mission: Mission, *, max_speed_m_s: float | None = None) -> list[
        tuple[int, MissionItem]]:
    """(index, item) of the items the vehicle carries out, in order, after the flight check
    (MissionCheckError if it fails): what a flight planner iterates over, the indices
    being those the autopilot reports (MISSION_CURRENT, MISSION_ITEM_REACHED)."""
    skipped = skipped_indices(validate_mission(mission, max_speed_m_s=max_speed_m_s))
    return [(i, item) for i, item in enumerate(mission.items) if i not in skipped]


def _lat_lon_alt(index: int | None, where: str, lat: float, lon: float,
                 alt: float) -> list[Finding]:
    for field, name, value in (("x", "x (latitude)", lat), ("y", "y (longitude)", lon),
                               ("z", "z (altitude)", alt)):
        if not math.isfinite(value):
            why = (" (not set: QGC writes null for a \"calculated above terrain\" altitude "
                   "until it has terrain data; set the altitude, or save the plan in QGC "
                   "with terrain data)" if field == "z" and math.isnan(value) else "")
            return [Finding(index, ERROR, f"{where}: {name}: not a finite number: {value}{why}",
                            field)]
    if not -90.0 <= lat <= 90.0:
        return [Finding(index, ERROR, f"{where}: x (latitude): {lat} is out of range [-90, 90]",
                        "x")]
    if not -180.0 <= lon <= 180.0:
        return [Finding(index, ERROR, f"{where}: y (longitude): {lon} is out of range "
                                      "[-180, 180]", "y")]
    return []


def _file_speed(name: str, speed: float, max_speed_m_s: float | None) -> list[Finding]:
    """A file's cruise or hover speed: never flown (DO_CHANGE_SPEED sets the speeds), so a
    fast one is reported, not refused; one that is not a positive number is refused."""
    where = f"mission {name}"
    if not (math.isfinite(speed) and speed > 0):
        return [Finding(None, ERROR, f"{where}: expected a positive speed, got {speed}")]
    if max_speed_m_s is not None and speed >= max_speed_m_s:
        return [Finding(None, SKIP, f"{where}: {speed:g} m/s is at or above the limit of "
                                    f"{max_speed_m_s:g} m/s; not flown (speeds come from "
                                    "DO_CHANGE_SPEED items, else the vehicle's defaults)")]
    return []


def _speed(index: int | None, where: str, speed: float, max_speed_m_s: float | None,
           field: str | None = None) -> list[Finding]:
    if not (math.isfinite(speed) and speed > 0):
        return [Finding(index, ERROR, f"{where}: expected a positive speed, got {speed}", field)]
    if max_speed_m_s is not None and speed >= max_speed_m_s:
        return [Finding(index, ERROR, f"{where}: {speed} m/s is at or above the limit "
                                      f"of {max_speed_m_s} m/s", field)]
    return []
