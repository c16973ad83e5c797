"""The paper's scenarios (section 4.3) and reference results (Tables 2 and 3).

Numbers are the paper's; the geometry choices needed to turn them into mission files
are ours and are recorded here, in the generated plan files (top-level ``"powerline"``
section) and by ``missions/scenarios_build.py``, which writes those files:

- World frame: ENU metres (x East, y North, z Up) with its origin at
  ``missions.frames.DEFAULT_ORIGIN``.
- The vehicle starts on a 0.3 m high take-off pad: that is why the paper's take-off
  starts at z = 0.3 m. The paper's pad at (1.2, 0) and its landing point (1.2, 1.5)
  lie under the inspection leg, so its vertical climb and descent would pass through
  the conductor (x = 1.2, z = 0.6), which is solid in the simulation
  (``missions.collision``). The pad stands 0.95 m west of the line instead, at
  (0.25, 0), and the landing point with it at (0.25, 1.5): the vehicle climbs
  vertically to 0.5 m, then slanting (0.95 m across, 1.0 m up: mostly vertical, so a
  climb) to the paper's inspection start; after the inspection leg it descends
  slanting back to (0.25, 1.5, 0.5) and vertically to the ground. 0.95 m keeps the
  pad (its near edge 0.65 m from the line) outside the band in which the vision looks
  for objects along the line, though in the camera's view. The inspection leg,
  Table 2's window, is the paper's; the path's closest approach to the conductor's
  axis is 0.62 m.
- Home is the vehicle's position at arming, i.e. the pad top. Items use frame 3
  (GLOBAL_RELATIVE_ALT; on the wire 6) with altitudes relative to home, so the
  inspection altitude is 1.5 - 0.3 = 1.2 m; ``plannedHomePosition`` is the geodetic
  position of (0.25, 0, 0.3). The landing item's altitude is -0.3 m relative (the
  ground at z = 0); autopilots ignore a landing altitude and land on the ground.
- Items: NAV_TAKEOFF at (0.25, 0) to 0.2 m; DO_CHANGE_SPEED ground speed 0.2 m/s;
  NAV_WAYPOINT (1.2, 0, 1.2) inspection start; NAV_WAYPOINT (1.2, 1.5, 1.2) inspection
  end; NAV_WAYPOINT (0.25, 1.5, 0.2) beside the line; NAV_LAND at (0.25, 1.5). Waypoints
  have a 0.1 m acceptance radius, as the autopilots' default radii (metres) would
  accept the 1.5 m inspection leg at once.
- The 0.2 m/s climb and descent speeds are vehicle settings, not mission items (PX4
  MPC_TKO_SPEED and MPC_LAND_SPEED), and the axis limit M = 0.5 m/s is the finite-time
  law's constraint; both are recorded in the plan's ``"powerline"`` section.
- Scenario 2 flies the same path. Its foreign object, the line and the pylons live in
  the world file; the paper's inconsistent object zone is resolved there.
"""

from __future__ import annotations

import atexit
import contextlib
import importlib.resources
from dataclasses import dataclass
from pathlib import Path

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class InspectionPath:
    """Section 4.3's flight path, in world ENU metres, the pad beside the line (see the
    module docstring): pad, top of the vertical climb, inspection start and end, end
    of the slanting descent, landing."""

    takeoff_start_enu_m: Vec3 = (0.25, 0.0, 0.3)
    climb_end_enu_m: Vec3 = (0.25, 0.0, 0.5)
    inspection_start_enu_m: Vec3 = (1.2, 0.0, 1.5)
    inspection_end_enu_m: Vec3 = (1.2, 1.5, 1.5)
    descent_start_enu_m: Vec3 = (0.25, 1.5, 0.5)
    landing_enu_m: Vec3 = (0.25, 1.5, 0.0)
    climb_speed_m_s: float = 0.2
    inspection_speed_m_s: float = 0.2
    descent_speed_m_s: float = 0.2
    axis_speed_limit_m_s: Vec3 = (0.5, 0.5, 0.5)  # M_x, M_y, M_z

    @property
    def pad_height_m(self) -> float:
        """Height of the take-off pad: the path starts on top of it."""
        return self.takeoff_start_enu_m[2]


@dataclass(frozen=True)
class AxisErrors:
    """Tracking error statistics of one axis (m)."""

    rmse_m: float
    max_abs_m: float
    mean_abs_m: float


@dataclass(frozen=True)
class TrackingReference:
    """Table 2: tracking errors over the horizontal inspection phase, scenario 1."""

    x: AxisErrors = AxisErrors(rmse_m=0.012, max_abs_m=0.025, mean_abs_m=0.009)
    y: AxisErrors = AxisErrors(rmse_m=0.015, max_abs_m=0.032, mean_abs_m=0.011)
    z: AxisErrors = AxisErrors(rmse_m=0.008, max_abs_m=0.018, mean_abs_m=0.006)


@dataclass(frozen=True)
class HoverRun:
    """One row of Table 3 (positions and error in metres; None when not detected)."""

    run: int
    detected: bool
    hover_enu_m: Vec3 | None = None
    hover_error_m: float | None = None


@dataclass(frozen=True)
class HoverReference:
    """Table 3: foreign-object detection and hover, scenario 2 (10 runs).

    The paper's averages of the hover position (0.813, 1.476) differ in the third digit
    from the mean of its own rows (0.811, 1.479); both are kept as printed.
    """

    runs: int = 10
    detections: int = 9
    mean_hover_error_m: float = 0.131
    mean_hover_enu_m: Vec3 = (0.813, 1.476, 1.378)
    std_hover_enu_m: Vec3 = (0.049, 0.033, 0.014)
    hover_offset_m: float = 0.9  # "hovering at a predefined offset distance of 0.9 m"
    rows: tuple[HoverRun, ...] = (
        HoverRun(1, True, (0.77, 1.46, 1.38), 0.13),
        HoverRun(2, True, (0.80, 1.43, 1.36), 0.14),
        HoverRun(3, False),  # missed: low light
        HoverRun(4, True, (0.75, 1.52, 1.31), 0.19),
        HoverRun(5, True, (0.76, 1.55, 1.40), 0.15),
        HoverRun(6, True, (0.90, 1.48, 1.41), 0.09),
        HoverRun(7, True, (0.85, 1.43, 1.37), 0.13),
        HoverRun(8, True, (0.81, 1.40, 1.41), 0.11),
        HoverRun(9, True, (0.83, 1.52, 1.39), 0.12),
        HoverRun(10, True, (0.83, 1.52, 1.39), 0.12),
    )


@dataclass(frozen=True)
class Scenario:
    """A bundled scenario: its flight path and the paper's reference results."""

    name: str
    title: str
    path: InspectionPath
    notes: tuple[str, ...]


PATH = InspectionPath()
TABLE2 = TrackingReference()
TABLE3 = HoverReference()

SCENARIOS: dict[str, Scenario] = {
    "scenario1": Scenario(
        name="scenario1",
        title="Scenario 1: nominal tracking",
        path=PATH,
        notes=("Paper section 4.3, scenario 1 (nominal tracking); Table 2 holds its "
               "reference tracking errors.",),
    ),
    "scenario2": Scenario(
        name="scenario2",
        title="Scenario 2: foreign object interruption",
        path=PATH,
        notes=("Paper section 4.3, scenario 2 (foreign object interruption); Table 3 "
               "holds its reference detections and hover errors.",
               "Same flight path as scenario 1: the foreign object is defined in the world "
               "file, not in the mission; on detection the companion interrupts the "
               "mission, hovers, inspects and resumes."),
    ),
}

_files = contextlib.ExitStack()
atexit.register(_files.close)


def scenario_path(name: str) -> Path:
    """Path of a bundled scenario's .plan file (``"scenario1"``, ``"scenario2"``)."""
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; bundled: {', '.join(SCENARIOS)}")
    resource = importlib.resources.files("missions") / "scenarios" / f"{name}.plan"
    if isinstance(resource, Path):
        return resource
    # Installed as a zip: extract once, kept until the interpreter exits.
    return _files.enter_context(importlib.resources.as_file(resource))
