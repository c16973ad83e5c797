"""QGroundControl complex items (survey, corridor scan, structure scan) in the mission model.

QGC saves a complex item as one entry of ``mission.items`` with its own fields (the
corridor's polyline and width, the survey's polygon, the camera calculation ...). For the
transect styles (``survey``, ``CorridorScan``) it also saves the waypoints it generated, in
``TransectStyleComplexItem.Items``, and that list is what QGC uploads and what MAVSDK
reads. A ``StructureScan`` (and a landing pattern) saves no waypoints: QGC regenerates them
when it loads the plan.

Here a complex item is a ``ComplexItem`` in ``Mission.complex_items``: its fields exactly as
read (minus ``Items``), and the waypoints it generated, which are also the items
``start .. start + len(items) - 1`` of ``Mission.items``, so everything that flies or
uploads a mission sees plain items. The plan writer writes a complex item back as QGC
would (its fields, with ``Items`` rebuilt from ``Mission.items``) while its span in
``Mission.items`` still holds exactly its waypoints (``intact``); a complex item whose
waypoints were edited one by one is written as those plain waypoints instead (its own
fields are then lost, and ``missions.mission_io.losses`` says so).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Any

from missions.mission import Mission, MissionItem

#: QGC complex items derived from TransectStyleComplexItem, which save their waypoints.
TRANSECT_KINDS = frozenset({"survey", "CorridorScan"})
SURVEY = "survey"
CORRIDOR_SCAN = "CorridorScan"
STRUCTURE_SCAN = "StructureScan"
TRANSECT_KEY = "TransectStyleComplexItem"
ITEMS_KEY = "Items"

LatLon = tuple[float, float]


@dataclass(frozen=True)
class ComplexItem:
    """One QGC complex item: its kind, its own fields, and the waypoints it generated.

    ``fields`` is the item's JSON object as QGC wrote it, without
    ``TransectStyleComplexItem.Items`` (those are ``items``). ``start`` is the index in
    ``Mission.items`` of the first generated item (for one without items, the index of
    the item that follows it).
    """

    kind: str
    start: int
    items: tuple[MissionItem, ...]
    fields: dict[str, Any]

    def __hash__(self) -> int:
        return hash((self.kind, self.start, self.items))

    @property
    def end(self) -> int:
        """Index in ``Mission.items`` just past this item's waypoints."""
        return self.start + len(self.items)

    @property
    def saves_items(self) -> bool:
        """Whether the file holds this item's waypoints (TransectStyleComplexItem.Items)."""
        return isinstance(self.fields.get(TRANSECT_KEY), dict) or self.kind in TRANSECT_KINDS

    def intact(self, items: tuple[MissionItem, ...] | list[MissionItem]) -> bool:
        """Whether ``items`` (a mission's) still hold exactly this item's waypoints."""
        return 0 <= self.start <= self.end <= len(items) and \
            tuple(items[self.start:self.end]) == self.items

    @property
    def transect(self) -> dict[str, Any]:
        """TransectStyleComplexItem fields (without Items); {} for other kinds."""
        value = self.fields.get(TRANSECT_KEY)
        return value if isinstance(value, dict) else {}

    @property
    def camera_calc(self) -> dict[str, Any]:
        """QGC's CameraCalc: footprints, distance to surface, camera name ..."""
        value = self.transect.get("CameraCalc", self.fields.get("CameraCalc"))
        return value if isinstance(value, dict) else {}

    @property
    def polyline(self) -> tuple[LatLon, ...]:
        """CorridorScan centre line (lat_deg, lon_deg) vertices; () for other kinds."""
        return _coords(self.fields.get("polyline", []))

    @property
    def polygon(self) -> tuple[LatLon, ...]:
        """Survey area or structure outline (lat_deg, lon_deg) vertices; () if none."""
        return _coords(self.fields.get("polygon", []))

    @property
    def corridor_width_m(self) -> float | None:
        value = self.fields.get("CorridorWidth")
        return float(value) if _is_number(value) else None

    @property
    def entry_point(self) -> int | None:
        """CorridorScan EntryPoint 0..3 (which end and side the first transect starts)."""
        value = self.fields.get("EntryPoint", self.fields.get("entryLocation"))
        return int(value) if _is_number(value) else None

    @property
    def distance_to_surface_m(self) -> float | None:
        """CameraCalc.DistanceToSurface: the transects' altitude (above home if relative)."""
        value = self.camera_calc.get("DistanceToSurface")
        return float(value) if _is_number(value) else None

    @property
    def turnaround_m(self) -> float | None:
        value = self.transect.get("TurnAroundDistance")
        return float(value) if _is_number(value) else None

    def json_object(self, items_json: list[dict[str, Any]]) -> dict[str, Any]:
        """The complex item as QGC writes it, with ``items_json`` as its Items."""
        out = copy.deepcopy(self.fields)
        if self.saves_items:
            transect = out.setdefault(TRANSECT_KEY, {})
            transect[ITEMS_KEY] = items_json
        return out


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _coords(value: Any) -> tuple[LatLon, ...]:
    if not isinstance(value, list):
        return ()
    return tuple((float(p[0]), float(p[1])) for p in value
                 if isinstance(p, list) and len(p) >= 2 and _is_number(p[0]) and _is_number(p[1]))


def complex_at(mission: Mission, index: int) -> ComplexItem | None:
    """The intact complex item whose waypoints include ``mission.items[index]``, if any."""
    for c in mission.complex_items:
        if c.start <= index < c.end and c.intact(mission.items):
            return c
    return None


def replace_complex(mission: Mission, k: int, new: ComplexItem) -> Mission:
    """The mission with complex item ``k`` replaced by ``new`` (e.g. a regenerated corridor).

    The old item's waypoints in ``mission.items`` give way to ``new.items``; later complex
    items move with them, and the per-item file keys of the other items are kept.
    """
    if not 0 <= k < len(mission.complex_items):
        raise IndexError(f"complex item {k}: the mission has {len(mission.complex_items)}")
    old = mission.complex_items[k]
    if not old.intact(mission.items):
        raise ValueError(f"complex item {k} ({old.kind}): its waypoints were edited one by one; "
                         "it can no longer be replaced as a whole")
    return _splice(mission, old.start, old.end, replace(new, start=old.start), drop=k)


def insert_complex(mission: Mission, new: ComplexItem) -> Mission:
    """The mission with ``new`` inserted before item ``new.start`` (len(items): at the end)."""
    if not 0 <= new.start <= len(mission.items):
        raise IndexError(f"complex item start {new.start}: the mission has "
                         f"{len(mission.items)} items")
    if any(c.start < new.start < c.end for c in mission.complex_items):
        raise ValueError(f"item {new.start} is inside another complex item")
    return _splice(mission, new.start, new.start, new, drop=None)


def insert_item(mission: Mission, index: int, item: MissionItem) -> Mission:
    """The mission with ``item`` inserted before ``index``; complex items after it move.

    Inserting inside a complex item's waypoints breaks it (written as plain waypoints).
    """
    if not 0 <= index <= len(mission.items):
        raise IndexError(f"item {index}: the mission has {len(mission.items)} items")
    return _shifted(mission, index, index, (item,))


def delete_item(mission: Mission, index: int) -> Mission:
    """The mission without item ``index``; complex items after it move (one whose
    waypoints include it is no longer intact and is written as plain waypoints)."""
    if not 0 <= index < len(mission.items):
        raise IndexError(f"item {index}: the mission has {len(mission.items)} items")
    return _shifted(mission, index, index + 1, ())


def _shifted(mission: Mission, lo: int, hi: int, new: tuple[MissionItem, ...]) -> Mission:
    shift = len(new) - (hi - lo)
    items = mission.items[:lo] + new + mission.items[hi:]
    complex_items = tuple(replace(c, start=c.start + shift) if c.start >= hi else c
                          for c in mission.complex_items)
    extra = copy.deepcopy(mission.extra)
    kept = extra.get("plan", {}).get("items")
    if isinstance(kept, list) and len(kept) == len(mission.items):
        extra["plan"]["items"] = kept[:lo] + [{} for _ in new] + kept[hi:]
    return replace(mission, items=items, complex_items=complex_items, extra=extra)


def _splice(mission: Mission, lo: int, hi: int, new: ComplexItem, *, drop: int | None) -> Mission:
    shift = len(new.items) - (hi - lo)
    items = mission.items[:lo] + new.items + mission.items[hi:]
    others = []
    for i, c in enumerate(mission.complex_items):
        if i == drop:
            continue
        others.append(replace(c, start=c.start + shift) if c.start >= hi else c)
    complex_items = tuple(sorted([*others, new], key=lambda c: (c.start, c.end)))
    extra = copy.deepcopy(mission.extra)
    kept = extra.get("plan", {}).get("items")
    if isinstance(kept, list) and len(kept) == len(mission.items):
        extra["plan"]["items"] = kept[:lo] + [{} for _ in new.items] + kept[hi:]
    return replace(mission, items=items, complex_items=complex_items, extra=extra)
