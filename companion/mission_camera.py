"""The mission's camera and gimbal items as the companion flies them. Transport-free.

The autopilot does not run a mission the companion flies (OFFBOARD), so its camera
items would never fire: the companion carries them out itself with the same
``missions.camera_commands.CameraScheduler`` as the SITL's AUTO.MISSION. A camera item
acts when the flight reaches the navigation item before it, i.e. when the reference
comes to rest at that item's leg target (every leg is flown rest to rest, and an interruption
replans through the same targets, so this is exact and survives the interruption
protocol); before any navigation item, it acts at the start. Distance and interval
captures then follow the vehicle's estimate every control period.

The caller saves each ``Capture`` from the newest camera frame and announces it
(CAMERA_IMAGE_CAPTURED), and sends each new gimbal pitch to the autopilot, which points
its camera (``pitch_changes``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from companion.controller import VehicleState
from companion.mission_flight import MissionFlight
from companion.trajectory import Leg
from missions.camera_commands import (
    CameraCapability,
    CameraFinding,
    CameraScheduler,
    Capture,
    camera_findings,
)
from missions.mission import NAV_COMMANDS, Mission, MissionItem
from missions.mission_io import CAMERA_ITEMS

#: The reference is at a leg's target: within this distance and this slow (it passes a
#: corner at rest, and within a millimetre of it for several control periods; a leg
#: that merely crosses a later target does so at its cruise speed).
AT_TARGET_M = 1e-3
AT_REST_M_S = 0.01
#: After the gimbal is confirmed, this long before the items after it act (the frame
#: then shows the new pitch; a real gimbal slews too).
GIMBAL_SETTLE_S = 0.3


@dataclass(frozen=True)
class CameraGroup:
    """Camera items that act together: when the reference rests at ``target_m`` (None:
    at the start)."""

    target_m: tuple[float, float, float] | None
    items: tuple[tuple[int, MissionItem], ...]


def camera_groups(mission: Mission, legs: Sequence[Leg]) -> list[CameraGroup]:
    """The mission's camera and gimbal items grouped by the leg target they act at."""
    targets: dict[int, tuple[float, float, float]] = {}
    for leg in legs:  # labels are "item N" (companion.trajectory.waypoints_from_mission)
        if leg.label.startswith("item ") and leg.label[5:].isdigit():
            targets[int(leg.label[5:])] = leg.target_m  # the last leg of the item wins
    groups: list[CameraGroup] = []
    at: tuple[float, float, float] | None = None
    pending: list[tuple[int, MissionItem]] = []
    for index, item in enumerate(mission.items):
        if item.command in NAV_COMMANDS or index in targets:
            if pending:
                groups.append(CameraGroup(at, tuple(pending)))
                pending = []
            at = targets.get(index, at)
        elif item.command in CAMERA_ITEMS:
            pending.append((index, item))
    if pending:
        groups.append(CameraGroup(at, tuple(pending)))
    return groups


@dataclass
class FlightCamera:
    """The camera through one flight: ``step`` every control period."""

    groups: list[CameraGroup]
    capability: CameraCapability
    findings: list[CameraFinding] = field(default_factory=list)
    scheduler: CameraScheduler = field(init=False)
    pitch_changes: list[float] = field(default_factory=list)  # new pitches, to send
    _next: int = 0
    _held: list[tuple[int, MissionItem]] = field(default_factory=list)  # after a gimbal item
    _hold_until_s: float | None = None

    def __post_init__(self) -> None:
        self.scheduler = CameraScheduler(self.capability)

    @classmethod
    def for_mission(cls, mission: Mission, legs: Sequence[Leg],
                    capability: CameraCapability) -> FlightCamera:
        return cls(camera_groups(mission, legs), capability,
                   camera_findings(mission.items, capability))

    @property
    def active(self) -> bool:
        return bool(self.groups)

    def step(self, time_s: float, ref_pos_m: np.ndarray, ref_vel_m_s: np.ndarray,
             pos_enu_m: np.ndarray, *, gimbal_ready: bool = True) -> list[Capture]:
        """The captures due now: the reference at ``ref_pos_m`` (``ref_vel_m_s``), the
        vehicle's estimate at ``pos_enu_m``. After a gimbal item, the items after it wait
        until the caller says the gimbal is there (``gimbal_ready``: the autopilot
        accepted the command) and GIMBAL_SETTLE_S more: an image then shows where the
        camera was pointed, not where it was."""
        out: list[Capture] = []
        while True:
            if self._held:
                if not gimbal_ready:
                    break
                if self._hold_until_s is None:
                    self._hold_until_s = time_s + GIMBAL_SETTLE_S
                if time_s < self._hold_until_s:
                    break
                items, self._held, self._hold_until_s = self._held, [], None
            elif self._next < len(self.groups):
                group = self.groups[self._next]
                if group.target_m is not None and not (
                        float(np.linalg.norm(np.asarray(ref_pos_m) - group.target_m))
                        < AT_TARGET_M and float(np.linalg.norm(ref_vel_m_s)) < AT_REST_M_S):
                    break
                self._next += 1
                items = list(group.items)
            else:
                break
            for k, (index, item) in enumerate(items):
                before = self.scheduler.pitch_deg
                out.extend(self.scheduler.command(index, item, time_s, pos_enu_m))
                if self.scheduler.pitch_deg != before:
                    self.pitch_changes.append(self.scheduler.pitch_deg)
                    self._held = items[k + 1:]
                    break
        out.extend(self.scheduler.update(time_s, pos_enu_m))
        return out


def camera_step(camera: FlightCamera, mission: MissionFlight, state: VehicleState, *,
                gimbal_ready: bool = True) -> list[Capture]:
    """``camera.step`` on the flight's reference (unshifted by the vision's correction:
    it passes the leg targets) and the vehicle's estimate."""
    if mission.trajectory is None:
        return []
    ref = mission.trajectory.sample(state.time_s)
    return camera.step(state.time_s, ref.pos_m, ref.vel_m_s, state.pos_enu_m,
                       gimbal_ready=gimbal_ready)
