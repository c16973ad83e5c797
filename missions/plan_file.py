"""QGroundControl ``.plan`` files (JSON, plan version 1, mission version 2).

Only ``SimpleItem`` mission items are supported; a ``ComplexItem`` (survey, corridor
scan, structure scan, landing pattern) is refused with the index of the item.

Nothing in a file is lost on the way plan -> Mission -> plan. Content that the mission
model has no field for is kept in ``Mission.extra``:

- ``extra["plan"]["root"]``: unknown top-level keys (``groundStation``, ...);
- ``extra["plan"]["geoFence"]``, ``extra["plan"]["rallyPoints"]``: those sections as read;
- ``extra["plan"]["mission"]``: mission keys without a model field (``firmwareType``,
  ``vehicleType``, ``globalPlanAltitudeMode``, unknown keys);
- ``extra["plan"]["items"]``: one dict per item of keys without a model field
  (``doJumpId``, ``Altitude``, ``AltitudeMode``, ``AMSLAltAboveTerrain``, unknown keys).
  They are written back only while the number of items is unchanged; QGC's altitude
  keys are rewritten from the item whenever they disagree with it;
- ``extra["powerline"]``: this project's top-level ``"powerline"`` section without its
  ``"notes"`` list, which becomes ``Mission.notes`` (one line per note).

A mission without a planned home is written without ``plannedHomePosition``, which our
reader accepts but QGroundControl requires.
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any

from missions.mission import (
    GLOBAL_FRAMES,
    RELATIVE_ALT_FRAMES,
    Frame,
    Mission,
    MissionError,
    MissionItem,
)
from missions.textfile import DEFAULT_MAX_BYTES, atomic_write_text, read_limited_text

PLAN_FILE_VERSION = 1
MISSION_VERSION = 2
FIRMWARE_PX4 = 12
VEHICLE_QUADROTOR = 2
ALTITUDE_MODE_RELATIVE = 1  # QGC AltMode values
ALTITUDE_MODE_ABSOLUTE = 2
ALTITUDE_MODE_CALC_ABOVE_TERRAIN = 3

# MissionItem's own NaN default object. Dataclass equality compares field tuples, where
# identity short-circuits ==, so reusing this object keeps NaN params of parsed items
# equal to the defaults of hand-built ones (NaN != NaN otherwise).
NAN: float = MissionItem.param4

_ITEM_KEYS = ("type", "command", "frame", "params", "autoContinue")
_MISSION_KEYS = ("version", "items", "plannedHomePosition", "cruiseSpeed", "hoverSpeed")
_ROOT_KEYS = ("fileType", "version", "mission", "geoFence", "rallyPoints", "powerline")
_POSITION_PARAMS = {4: "latitude", 5: "longitude", 6: "altitude"}


class PlanFileError(MissionError):
    """A .plan file that cannot be read or written; the message names file and field."""


def load_plan(path: str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Read a QGroundControl .plan file."""
    text = read_limited_text(path, max_bytes=max_bytes, error=PlanFileError)
    return parse_plan(text, source=str(path), max_bytes=max_bytes)


def parse_plan(text: str, *, source: str = "<string>",
               max_bytes: int = DEFAULT_MAX_BYTES) -> Mission:
    """Mission from the text of a .plan file; ``source`` names it in error messages."""
    if len(text.encode("utf-8", "surrogatepass")) > max_bytes:
        raise PlanFileError(f"{source}: larger than the {max_bytes} byte limit")
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise PlanFileError(
            f"{source}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}"
        ) from exc
    except _ConstantError as exc:
        raise PlanFileError(f"{source}: invalid JSON: {exc} (write null for NaN)") from exc
    except RecursionError as exc:
        raise PlanFileError(f"{source}: invalid JSON: nested too deeply") from exc
    return _Reader(source).mission_from(doc)


def dump_plan(mission: Mission) -> str:
    """Text of a .plan file for ``mission`` (keys sorted and indented as QGC writes)."""
    plan_extra = mission.extra.get("plan", {})
    root: dict[str, Any] = copy.deepcopy(plan_extra.get("root", {}))
    root.update({
        "fileType": "Plan",
        "version": PLAN_FILE_VERSION,
        "geoFence": copy.deepcopy(plan_extra.get(
            "geoFence", {"circles": [], "polygons": [], "version": 2})),
        "rallyPoints": copy.deepcopy(plan_extra.get(
            "rallyPoints", {"points": [], "version": 2})),
        "mission": _mission_json(mission, plan_extra),
    })
    root.setdefault("groundStation", "QGroundControl")
    powerline = copy.deepcopy(mission.extra.get("powerline"))
    if mission.notes or powerline is not None:
        powerline = powerline or {}
        powerline["notes"] = mission.notes.split("\n") if mission.notes else []
        root["powerline"] = powerline
    try:
        return json.dumps(root, indent=4, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise PlanFileError(f"cannot write plan: Mission.extra: {exc}") from exc


def save_plan(mission: Mission, path: str | os.PathLike[str]) -> None:
    """Write ``mission`` to a .plan file (atomically)."""
    atomic_write_text(Path(path), dump_plan(mission))


# --- writing -------------------------------------------------------------------------


def _mission_json(mission: Mission, plan_extra: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "firmwareType": FIRMWARE_PX4,
        "vehicleType": VEHICLE_QUADROTOR,
        "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
    }
    out.update(copy.deepcopy(plan_extra.get("mission", {})))
    kept_items = plan_extra.get("items", [])
    if len(kept_items) != len(mission.items):
        kept_items = [{}] * len(mission.items)  # items were added or removed: stale
    out["items"] = [_item_json(i, item, kept_items[i]) for i, item in enumerate(mission.items)]
    out["version"] = MISSION_VERSION
    if mission.planned_home is not None:
        lat, lon, alt = mission.planned_home
        _check_writable("planned_home", (lat, lon, alt))
        out["plannedHomePosition"] = [lat, lon, alt]
    for key, value in (("cruiseSpeed", mission.cruise_speed_m_s),
                       ("hoverSpeed", mission.hover_speed_m_s)):
        if value is not None:
            _check_writable(key, (value,))
            out[key] = value
    return out


def _item_json(index: int, item: MissionItem, kept: dict[str, Any]) -> dict[str, Any]:
    params = [item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z]
    for k, value in enumerate(params):
        if math.isinf(value):
            raise PlanFileError(f"cannot write plan: item {index}: params[{k}] is {value}")
    if item.has_position and item.frame != Frame.MISSION and any(map(math.isnan, params[4:])):
        raise PlanFileError(f"cannot write plan: item {index}: position is not finite "
                            f"({item.x}, {item.y}, {item.z})")
    out = copy.deepcopy(kept)
    out.setdefault("doJumpId", index + 1)
    out.update({
        "type": "SimpleItem",
        "command": int(item.command),
        "frame": int(item.frame),
        "params": [None if math.isnan(v) else v for v in params],
        "autoContinue": bool(item.autocontinue),
    })
    if item.has_position and item.frame in GLOBAL_FRAMES and not _altitude_keys_agree(item, out):
        relative = item.frame in RELATIVE_ALT_FRAMES
        out["AltitudeMode"] = ALTITUDE_MODE_RELATIVE if relative else ALTITUDE_MODE_ABSOLUTE
        out["Altitude"] = item.z
        out["AMSLAltAboveTerrain"] = None
    return out


def _altitude_keys_agree(item: MissionItem, keys: dict[str, Any]) -> bool:
    """Whether QGC's display altitude keys describe this item's altitude (QGC uses them)."""
    mode = keys.get("AltitudeMode")
    if mode == ALTITUDE_MODE_CALC_ABOVE_TERRAIN:
        return item.frame == Frame.GLOBAL and keys.get("AMSLAltAboveTerrain") == item.z
    expected = (ALTITUDE_MODE_RELATIVE if item.frame in RELATIVE_ALT_FRAMES
                else ALTITUDE_MODE_ABSOLUTE)
    return mode == expected and keys.get("Altitude") == item.z


def _check_writable(name: str, values: tuple[float, ...]) -> None:
    if not all(math.isfinite(v) for v in values):
        raise PlanFileError(f"cannot write plan: {name} is not finite: {values}")


# --- reading -------------------------------------------------------------------------


class _ConstantError(ValueError):
    pass


def _reject_constant(name: str) -> float:
    raise _ConstantError(f"{name} is not a JSON value")


def _show(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Reader:
    """Checks a parsed JSON document field by field; errors carry the JSON path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, message: str) -> PlanFileError:
        return PlanFileError(f"{self.source}: {path}: {message}")

    def obj(self, value: Any, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected an object, got {_show(value)}")
        return value

    def integer(self, value: Any, path: str, lo: int, hi: int) -> int:
        if not _is_number(value) or not math.isfinite(value) or value != int(value):
            raise self.fail(path, f"expected an integer, got {_show(value)}")
        if not lo <= value <= hi:
            raise self.fail(path, f"{int(value)} is out of range [{lo}, {hi}]")
        return int(value)

    def number(self, value: Any, path: str) -> float:
        if not _is_number(value) or not math.isfinite(value):
            raise self.fail(path, f"expected a finite number, got {_show(value)}")
        return float(value)

    def constant(self, doc: dict[str, Any], key: str, path: str, expected: Any) -> None:
        if key not in doc:
            raise self.fail(path, f"missing (expected {_show(expected)})")
        if doc[key] != expected or isinstance(doc[key], bool):
            raise self.fail(path, f"expected {_show(expected)}, got {_show(doc[key])}")

    def mission_from(self, doc: Any) -> Mission:
        root = self.obj(doc, "(top level)")
        self.constant(root, "fileType", "fileType", "Plan")
        self.constant(root, "version", "version", PLAN_FILE_VERSION)
        if "mission" not in root:
            raise self.fail("mission", "missing")
        mission = self.obj(root["mission"], "mission")
        self.constant(mission, "version", "mission.version", MISSION_VERSION)
        if "items" not in mission:
            raise self.fail("mission.items", "missing")
        items_json = mission["items"]
        if not isinstance(items_json, list):
            raise self.fail("mission.items", f"expected an array, got {_show(items_json)}")
        items: list[MissionItem] = []
        kept_items: list[dict[str, Any]] = []
        for i, item_json in enumerate(items_json):
            item, kept = self.item(item_json, f"mission.items[{i}]")
            items.append(item)
            kept_items.append(kept)

        extra: dict[str, Any] = {"plan": {
            "root": {k: v for k, v in root.items() if k not in _ROOT_KEYS},
            "mission": {k: v for k, v in mission.items() if k not in _MISSION_KEYS},
            "items": kept_items,
        }}
        for key in ("geoFence", "rallyPoints"):
            if key in root:
                extra["plan"][key] = self.obj(root[key], key)
        notes = ""
        if "powerline" in root:
            powerline = dict(self.obj(root["powerline"], "powerline"))
            notes = self.notes(powerline.pop("notes", []))
            extra["powerline"] = powerline
        return Mission(
            items=tuple(items),
            planned_home=self.home(mission),
            cruise_speed_m_s=self.speed(mission, "cruiseSpeed"),
            hover_speed_m_s=self.speed(mission, "hoverSpeed"),
            notes=notes,
            extra=extra,
        )

    def item(self, value: Any, path: str) -> tuple[MissionItem, dict[str, Any]]:
        item = self.obj(value, path)
        kind = item.get("type")
        if kind == "ComplexItem":
            name = item.get("complexItemType", "unknown")
            raise self.fail(path, f"ComplexItem {_show(name)} is not supported; "
                                  "only SimpleItem (convert it to waypoints in QGC first)")
        if kind != "SimpleItem":
            raise self.fail(f"{path}.type", f"expected \"SimpleItem\", got {_show(kind)}")
        for key in ("command", "frame", "params", "autoContinue"):
            if key not in item:
                raise self.fail(f"{path}.{key}", "missing")
        command = self.integer(item["command"], f"{path}.command", 0, 65535)
        frame = self.integer(item["frame"], f"{path}.frame", 0, 255)
        auto = item["autoContinue"]
        if not isinstance(auto, bool):
            raise self.fail(f"{path}.autoContinue", f"expected true or false, got {_show(auto)}")
        if "doJumpId" in item:
            self.integer(item["doJumpId"], f"{path}.doJumpId", 0, 2**31 - 1)
        params_json = item["params"]
        if not isinstance(params_json, list) or len(params_json) != 7:
            raise self.fail(f"{path}.params",
                            f"expected an array of 7 numbers or null, got {_show(params_json)}")
        params: list[float] = []
        for k, p in enumerate(params_json):
            if p is None:
                params.append(NAN)
            elif _is_number(p) and math.isfinite(p):
                params.append(float(p))
            else:
                raise self.fail(f"{path}.params[{k}]", f"expected a number or null, got {_show(p)}")
        result = MissionItem(command=command, frame=frame, param1=params[0], param2=params[1],
                             param3=params[2], param4=params[3], x=params[4], y=params[5],
                             z=params[6], autocontinue=auto)
        if result.has_position and frame != Frame.MISSION:
            self.position(params, path, is_global=frame in GLOBAL_FRAMES)
        return result, {k: v for k, v in item.items() if k not in _ITEM_KEYS}

    def position(self, params: list[float], path: str, *, is_global: bool) -> None:
        for k, name in _POSITION_PARAMS.items():
            if math.isnan(params[k]):
                raise self.fail(f"{path}.params[{k}] ({name})",
                                "expected a finite number for a positional item, got null")
        if is_global:
            self.lat_lon(params[4], params[5], f"{path}.params[4]", f"{path}.params[5]")

    def lat_lon(self, lat: float, lon: float, lat_path: str, lon_path: str) -> None:
        if not -90.0 <= lat <= 90.0:
            raise self.fail(f"{lat_path} (latitude)", f"{lat} is out of range [-90, 90]")
        if not -180.0 <= lon <= 180.0:
            raise self.fail(f"{lon_path} (longitude)", f"{lon} is out of range [-180, 180]")

    def home(self, mission: dict[str, Any]) -> tuple[float, float, float] | None:
        if "plannedHomePosition" not in mission:
            return None
        path = "mission.plannedHomePosition"
        value = mission["plannedHomePosition"]
        if not isinstance(value, list) or len(value) != 3:
            raise self.fail(path, f"expected [latitude, longitude, altitude], got {_show(value)}")
        lat, lon, alt = (self.number(v, f"{path}[{k}]") for k, v in enumerate(value))
        self.lat_lon(lat, lon, f"{path}[0]", f"{path}[1]")
        return lat, lon, alt

    def speed(self, mission: dict[str, Any], key: str) -> float | None:
        if mission.get(key) is None:
            return None
        return self.number(mission[key], f"mission.{key}")

    def notes(self, value: Any) -> str:
        if not isinstance(value, list):
            raise self.fail("powerline.notes", f"expected an array of strings, got {_show(value)}")
        for k, line in enumerate(value):
            if not isinstance(line, str):
                raise self.fail(f"powerline.notes[{k}]", f"expected a string, got {_show(line)}")
        return "\n".join(value)
