"""The mission being edited: where it came from, its items, and every edit, validated.

Thread-safe (GUI callbacks run in viser's thread pool, drags arrive many per second);
``revision`` grows with every accepted change so that the page redraws only then.
Edits that would make the mission invalid are refused with the reason and leave the
mission as it was.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import numpy as np

from gcs import mission_edit
from missions.frames import GeodeticOrigin
from missions.mission import Command, Mission, MissionError
from missions.route import GroundHeight
from missions.scenarios import scenario_path
from missions.world import World


@dataclass(frozen=True)
class EditorView:
    mission: Mission | None
    source: str
    revision: int
    message: str  # the last outcome ("loaded ...", or the error)
    error: bool
    modified: bool


class MissionEditor:
    def __init__(self, origin: GeodeticOrigin) -> None:
        self.origin = origin
        self.vehicle_home_alt_m: float | None = None
        self.vehicle_home_enu: tuple[float, float, float] | None = None
        #: ENU z a landing comes down to: the world's surface when the GCS has a world
        self.ground: float | GroundHeight = 0.0
        self._lock = threading.Lock()
        self._view = EditorView(None, "", 0, "No mission loaded.", False, False)

    @property
    def view(self) -> EditorView:
        with self._lock:
            return self._view

    def _set(self, **changes: object) -> EditorView:
        with self._lock:
            bump = "mission" in changes
            self._view = replace(self._view, **changes,
                                 revision=self._view.revision + (1 if bump else 0))
            return self._view

    def fail(self, message: str) -> EditorView:
        return self._set(message=message, error=True)

    # --- loading ------------------------------------------------------------------------

    def load_upload(self, name: str, content: bytes) -> EditorView:
        """A file from the browser; refused as a whole unless valid."""
        try:
            mission = mission_edit.mission_from_upload(name, content)
        except MissionError as exc:
            return self.fail(f"Refused {name}: {exc}")
        return self._set(mission=mission, source=name, error=False, modified=False,
                         message=f"Loaded {name}: {len(mission)} items.")

    def load_scenario(self, name: str) -> EditorView:
        path = scenario_path(name)
        return self.load_upload(path.name, path.read_bytes())

    def load_downloaded(self, mission: Mission) -> EditorView:
        mission = mission_edit.for_file(mission)
        return self._set(mission=mission, source="vehicle", error=False, modified=False,
                         message=f"Downloaded from the vehicle: {len(mission)} items.")

    # --- geometry -----------------------------------------------------------------------

    def home_alt(self, mission: Mission) -> float:
        return mission_edit.home_alt_m(mission, vehicle_home_alt_m=self.vehicle_home_alt_m,
                                       origin=self.origin)

    def start_enu(self, mission: Mission) -> np.ndarray | None:
        """Where the flight starts: the plan's home, else the vehicle's (HOME_POSITION)."""
        if mission.planned_home is None:
            home = self.vehicle_home_enu
            return None if home is None else np.array(home, dtype=float)
        return self.origin.geodetic_to_enu(*mission.planned_home)

    def item_enu(self, mission: Mission, index: int) -> np.ndarray | None:
        return mission_edit.item_enu(mission.items[index], self.origin, self.home_alt(mission))

    def polyline(self, mission: Mission) -> np.ndarray:
        """The path the vehicle will fly (``missions.route``'s legs)."""
        return mission_edit.polyline(mission, self.origin, self.home_alt(mission),
                                     start_enu=self.start_enu(mission), ground=self.ground)

    # --- edits --------------------------------------------------------------------------

    def move(self, index: int, enu: np.ndarray | tuple[float, float, float]) -> EditorView:
        view = self.view
        if view.mission is None:
            return self.fail("No mission to edit.")
        try:
            mission = mission_edit.move_item(view.mission, index, enu, self.origin,
                                             self.home_alt(view.mission))
        except (MissionError, IndexError) as exc:
            return self.fail(f"Edit refused: {exc}")
        p = self.item_enu(mission, index)
        where = "" if p is None else f" to E {p[0]:.2f} N {p[1]:.2f} U {p[2]:.2f} m"
        return self._set(mission=mission, modified=True, error=False,
                         message=f"Moved item {index}{where}.")

    def set_speed(self, index: int, speed_m_s: float) -> EditorView:
        view = self.view
        if view.mission is None:
            return self.fail("No mission to edit.")
        try:
            mission = mission_edit.set_speed(view.mission, index, speed_m_s)
        except (MissionError, IndexError) as exc:
            return self.fail(f"Edit refused: {exc}")
        return self._set(mission=mission, modified=True, error=False,
                         message=f"Item {index}: speed {speed_m_s:g} m/s.")

    def speed_items(self) -> list[int]:
        mission = self.view.mission
        if mission is None:
            return []
        return [i for i, it in enumerate(mission.items) if it.command == Command.DO_CHANGE_SPEED]

    # --- corridor scans -----------------------------------------------------------------

    def corridors(self, mission: Mission) -> list[mission_edit.CorridorDrawing]:
        return mission_edit.corridor_drawings(mission, self.origin, self.home_alt(mission))

    def edit_corridor(self, k: int, *, polyline_enu: np.ndarray | None = None,
                      width_m: float | None = None) -> EditorView:
        """Corridor ``k`` with a new centre line or width, its waypoints regenerated."""
        view = self.view
        if view.mission is None:
            return self.fail("No mission to edit.")
        try:
            mission = mission_edit.edit_corridor(view.mission, k, self.origin,
                                                 polyline_enu=polyline_enu, width_m=width_m)
        except (MissionError, IndexError, ValueError) as exc:
            return self.fail(f"Corridor edit refused: {exc}")
        corridor = mission.complex_items[k]
        return self._set(mission=mission, modified=True, error=False, message=(
            f"Corridor {k}: width {corridor.corridor_width_m:g} m, "
            f"{len(corridor.polyline)} vertices, {len(corridor.items)} items regenerated."))

    def plan_along_conductor(self, world: World, **options: float) -> EditorView:
        """A new mission: a corridor scan along the world's conductor (see
        ``mission_edit.plan_along_conductor`` for the options)."""
        try:
            mission = mission_edit.plan_along_conductor(world, self.origin, **options)
        except (MissionError, ValueError, TypeError) as exc:
            return self.fail(f"Corridor not planned: {exc}")
        return self._set(mission=mission, source="corridor.plan", error=False, modified=True,
                         message=f"Planned a corridor scan along the conductor: "
                                 f"{len(mission)} items.")
