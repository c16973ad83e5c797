"""The ground station: link, state, mission and command clients, camera, page, wired.

Threads: the link thread (messages in, protocol timers), the camera thread, viser's
threads (the page, button callbacks) and the draw loop (``run``), which redraws the page
from a snapshot of the state at a fixed wall-clock rate, whatever the message rate.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser
from pymavlink.dialects.v20 import common as mavlink2

from gcs import commands as cmd
from gcs.camera_feed import CameraFeed
from gcs.commands import CommandClient
from gcs.editor import MissionEditor
from gcs.link import Link
from gcs.mission_client import MissionClient, TransferStatus
from gcs.mission_edit import describe, item_at_enu, with_item
from gcs.panels import ERROR_WINDOW_S, Actions, Panels
from gcs.scene import Scene, Waypoint
from gcs.stream_requests import StreamRequests
from gcs.vehicle_state import VehicleState
from gcs.web_guard import WebGuard
from missions.frames import GeodeticOrigin
from missions.mission import Mission, MissionError
from missions.plan_file import dump_plan
from missions.signing import SigningState
from missions.wire.constants import FORCE_ARM_MAGIC
from missions.wire.modes import mode_command
from missions.wire.urls import Endpoint
from missions.world import World

M = mavlink2
log = logging.getLogger("gcs")
DRAW_HZ = 10.0
ARM_FORCE = 0.0


@dataclass(frozen=True)
class Options:
    endpoint: Endpoint
    origin: GeodeticOrigin
    host: str = "127.0.0.1"
    port: int = 8080
    world: World | None = None
    camera_port: int | None = None
    initial_plan: Path | None = None
    upload_initial: bool = False
    signing: SigningState | None = None
    system_id: int | None = None  # the vehicle's MAV_SYS_ID; None: the first one heard


def _announce_transfer(status: TransferStatus) -> None:
    """A finished transfer in the log (``make demo`` waits for the upload line)."""
    if not status.running and status.state != "idle":
        log.info("mission %s %s: %s (%d items)", status.kind, status.state, status.result,
                 status.total)


class GroundStation:
    def __init__(self, options: Options) -> None:
        self.options = options
        self.server = viser.ViserServer(host=options.host, port=options.port, verbose=False,
                                        label="Power-line inspection GCS")
        # before any page can connect: only our own origin, only bounded uploads
        self.web_guard = WebGuard(self.server, extra_hosts=(options.host,))
        self.state = VehicleState(options.origin, system_id=options.system_id)
        self.link = Link(options.endpoint, signing=options.signing)
        self.missions = MissionClient(self.link.send)
        self.commands = CommandClient(self.link.send)
        self.streams = StreamRequests(self.link.send)  # ArduPilot's landed state, asked
        for subscriber in (self.state.handle, self._follow_vehicle, self.missions.handle,
                           self.commands.handle, self.streams.handle):
            self.link.subscribe(subscriber)
        self.link.on_tick(self.missions.tick)
        self.missions.on_change = _announce_transfer
        self.link.on_tick(self.commands.tick)
        self.link.on_tick(self.streams.tick)
        self.camera = CameraFeed(options.camera_port)
        self.editor = MissionEditor(options.origin)
        self.vehicle_mission: Mission | None = None
        self._drawn_revision = -1
        self._drawn_vehicle_mission: Mission | None = None
        self._seen_transfer: TransferStatus | None = None
        self._thumbs: dict[int, np.ndarray] = {}
        self._thumb_tries: dict[int, int] = {}
        self._stop = threading.Event()
        self._selected = 0

        self.scene = Scene(self.server)
        if options.world is not None:
            self.scene.draw_world(options.world)
            self.editor.ground = options.world.ground_height_m  # where a landing ends
        else:
            self.scene.draw_grid()
        self.scene.draw_origin()
        self.panels = Panels(self.server, Actions(
            command=self.command, needs_confirmation=self.needs_confirmation,
            load_scenario=self.editor.load_scenario, load_file=self.editor.load_upload,
            select_item=self.select_item, apply_item=self.apply_item, upload=self.upload,
            download=self.download, save_plan=self.save_plan,
            corridor_width=self.corridor_width, plan_corridor=self.plan_corridor))

    @property
    def url(self) -> str:
        host = self.options.host if self.options.host not in ("0.0.0.0", "::") else "127.0.0.1"
        return f"http://{host}:{self.server.get_port()}"

    def _target(self, component: int = cmd.AUTOPILOT_COMPONENT_ID) -> tuple[int, int]:
        """(system, component) of the vehicle the station follows (1 until it is heard)."""
        return (self.state.system_id or 1, component)

    def _follow_vehicle(self, _msg: mavlink2.MAVLink_message) -> None:
        """The mission client talks to the vehicle the state model follows."""
        if self.missions.target != self._target():
            self.missions.target = self._target()

    # --- lifecycle ----------------------------------------------------------------------

    def start(self) -> GroundStation:
        self.link.start()
        self.camera.start()
        if self.options.initial_plan is not None:
            path = self.options.initial_plan
            self.editor.load_upload(path.name, path.read_bytes())
            if self.options.upload_initial:
                threading.Thread(target=self._upload_when_connected, daemon=True).start()
        return self

    def _upload_when_connected(self) -> None:
        while not self._stop.is_set():
            if self.state.snapshot().connected:
                self.upload()
                return
            time.sleep(0.2)

    def stop(self) -> None:
        self._stop.set()
        self.link.stop()
        self.camera.stop()
        self.server.stop()

    def run(self) -> None:
        """Draw until stop(); call from the main thread."""
        period = 1.0 / DRAW_HZ
        tick = 0
        while not self._stop.is_set():
            started = time.monotonic()
            self.web_guard.expire()
            try:
                self.draw(tick)
            except Exception:  # a drawing bug must not take the link down with it
                log.exception("draw failed")
            tick += 1
            self._stop.wait(max(0.0, period - (time.monotonic() - started)))

    # --- drawing ------------------------------------------------------------------------

    def draw(self, tick: int) -> None:
        view = self.state.snapshot()
        label = f"{view.mode}{' ARMED' if view.armed else ''}"
        self.scene.set_vehicle(view.position_enu, view.q_wxyz, label)
        if view.home_alt_amsl_m is not None:
            self.editor.vehicle_home_alt_m = view.home_alt_amsl_m
            self.editor.vehicle_home_enu = view.home_enu
        if tick % 2:
            return
        status = self.link.status
        self.panels.show_status(view, link_text=f"{status.description} ({status.state}"
                                f"{': ' + status.detail if status.detail else ''})")
        self.panels.show_command(self.commands.latest())
        self._draw_mission()
        generation, trail = self.state.trail()
        self.scene.set_trail(generation, trail)
        self.scene.set_reference(self.state.reference_trail())
        self.scene.set_detections(view.detections)
        self.panels.show_detections(view)
        for c in view.captures:
            if c.index not in self._thumbs and self._thumb_tries.get(c.index, 0) < 10:
                self._thumb_tries[c.index] = self._thumb_tries.get(c.index, 0) + 1
                thumb = self.camera.thumbnail_near(c.sim_s)
                if thumb is not None:
                    self._thumbs[c.index] = thumb
        self.scene.set_captures(view.captures, lambda c: self._thumbs.get(c.index))
        self.panels.show_captures(view, self._thumbs.get)
        frame = self.camera.latest()
        self.panels.show_camera(None if frame is None else frame.rgb, self.camera.status)
        if tick % 4 == 0:
            self.panels.show_errors(self.state.errors(window_s=ERROR_WINDOW_S))
            self.panels.show_log(view)
            if frame is not None:
                self.scene.set_camera_image(frame.rgb[::2, ::2])

    def _draw_mission(self) -> None:
        editor = self.editor.view
        if editor.revision != self._drawn_revision:
            self._drawn_revision = editor.revision
            self._draw_plan()
        self.panels.show_editor(editor)
        transfer = self.missions.status
        if transfer is not self._seen_transfer:
            self._seen_transfer = transfer
            if transfer.state == "done" and transfer.mission is not None:
                self.vehicle_mission = transfer.mission
                if transfer.kind == "download":
                    self.editor.load_downloaded(transfer.mission)
        self.panels.show_transfer(transfer)
        if self.vehicle_mission is not self._drawn_vehicle_mission:
            self._drawn_vehicle_mission = self.vehicle_mission
            mission = self.vehicle_mission
            self.scene.set_vehicle_mission(
                None if mission is None else self.editor.polyline(mission))

    def _draw_plan(self) -> None:
        mission = self.editor.view.mission
        if mission is None:
            self.scene.set_plan([], np.zeros((0, 3)), on_drag=None)
            self.scene.set_corridors([], on_vertex_drag=None)
            return
        corridors = self.editor.corridors(mission)
        self.scene.set_corridors(corridors, on_vertex_drag=self.on_corridor_drag)
        self.panels.show_corridors(corridors, mission)
        waypoints: list[Waypoint] = []
        for index, item in enumerate(mission.items):
            p = self.editor.item_enu(mission, index)
            if p is None:
                continue
            label = describe(index, item).replace("NAV_", "")
            twin = next((k for k, w in enumerate(waypoints) if w.label and
                         np.linalg.norm(w.position_enu - p) < 0.01), None)
            if twin is not None:  # one label for items at the same place
                w = waypoints[twin]
                waypoints[twin] = Waypoint(w.index, f"{w.label} / {label}", w.position_enu,
                                           w.editable)
                label = ""
            waypoints.append(Waypoint(index, label, p, editable=True))
        self.scene.set_plan(waypoints, self.editor.polyline(mission), on_drag=self.on_drag)
        if 0 <= self._selected < len(mission.items):
            self.panels.show_item(mission, self._selected,
                                  self.editor.item_enu(mission, self._selected))

    # --- actions (viser threads) ------------------------------------------------------

    def needs_confirmation(self, action: str) -> str | None:
        view = self.state.snapshot()
        if action == "arm":
            return ("Arm the motors? Propellers will spin. Make sure the vehicle is clear "
                    "and the start point is safe.")
        if action == "disarm" and view.in_air:
            return ("The vehicle looks **in the air**: disarming now stops the motors and "
                    "it will fall. Disarm anyway?")
        return None

    def command(self, action: str) -> None:
        view = self.state.snapshot()
        autopilot = view.autopilot or 12
        if action == "arm":
            self.commands.send("Arm", M.MAV_CMD_COMPONENT_ARM_DISARM, 1, ARM_FORCE,
                               target=self._target())
        elif action == "disarm":
            self.commands.send("Disarm", M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                               FORCE_ARM_MAGIC if view.in_air else 0, target=self._target())
        elif action == "start":
            self.commands.send("Start inspection", M.MAV_CMD_MISSION_START, 0, 0,
                               target=self._target(cmd.COMPANION_COMPONENT_ID))
        elif action in ("hold", "land", "return"):
            mode = mode_command(autopilot, action)
            self.commands.send(f"{action.capitalize()} ({mode.name})", M.MAV_CMD_DO_SET_MODE,
                               *mode.params, target=self._target())

    def select_item(self, index: int) -> None:
        self._selected = index
        mission = self.editor.view.mission
        if mission is not None and 0 <= index < len(mission.items):
            self.panels.show_item(mission, index, self.editor.item_enu(mission, index))

    def apply_item(self, index: int, east: float, north: float, up: float,
                   speed: float) -> None:
        mission = self.editor.view.mission
        if mission is None or not 0 <= index < len(mission.items):
            return
        if self.editor.item_enu(mission, index) is not None:
            self.editor.move(index, (east, north, up))
        elif index in self.editor.speed_items():
            self.editor.set_speed(index, speed)

    def on_drag(self, index: int, enu: np.ndarray, finished: bool) -> None:
        mission = self.editor.view.mission
        if mission is None:
            return
        if not finished:
            # Preview: the path flown with the item where the gizmo is (not yet checked:
            # letting go validates the move)
            try:
                moved = with_item(mission, index, item_at_enu(
                    mission.items[index], enu, self.editor.origin,
                    self.editor.home_alt(mission)))
            except (MissionError, IndexError):
                return
            self.scene.preview_plan_line(self.editor.polyline(moved))
            return
        self._selected = index
        self.editor.move(index, enu)
        self._drawn_revision = -1  # redraw: a refused drag snaps the gizmo back

    def on_corridor_drag(self, k: int, vertex: int, enu: np.ndarray) -> None:
        """A corridor vertex let go: the line moves there, the waypoints are generated
        again (a refused edit redraws the corridor where it was)."""
        mission = self.editor.view.mission
        if mission is None:
            return
        drawing = next((d for d in self.editor.corridors(mission) if d.k == k), None)
        if drawing is None or not 0 <= vertex < len(drawing.line_enu):
            return
        line = drawing.line_enu.copy()
        line[vertex, :2] = np.asarray(enu, dtype=float)[:2]
        self.editor.edit_corridor(k, polyline_enu=line)
        self._drawn_revision = -1

    def corridor_width(self, width_m: float) -> None:
        mission = self.editor.view.mission
        corridors = self.editor.corridors(mission) if mission is not None else []
        if not corridors:
            self.editor.fail("No corridor scan to edit: load or plan one first.")
            return
        self.editor.edit_corridor(corridors[0].k, width_m=width_m)

    def plan_corridor(self, clearance_m: float, trigger_distance_m: float, from_m: float,
                      to_m: float) -> None:
        """"Plan along this line": a corridor scan along the world's first conductor."""
        world = self.options.world
        if world is None or not world.conductors:
            self.editor.fail("No conductor to plan along: start the GCS with --world.")
            return
        self.editor.plan_along_conductor(
            world, clearance_m=clearance_m, trigger_distance_m=trigger_distance_m,
            start_distance_m=from_m, end_distance_m=to_m if to_m > 0.0 else None)

    def upload(self) -> None:
        mission = self.editor.view.mission
        if mission is None:
            self.editor.fail("Nothing to upload: load a mission first.")
            return
        try:
            started = self.missions.upload(mission)
        except MissionError as exc:  # outside the GCS's fixed envelope
            self.editor.fail(f"Not uploaded: {exc}")
            return
        if not started:
            self.editor.fail("A mission transfer is already running.")

    def download(self) -> None:
        if not self.missions.download():
            self.editor.fail("A mission transfer is already running.")

    def save_plan(self, client: viser.ClientHandle) -> None:
        mission = self.editor.view.mission
        if mission is None:
            self.editor.fail("Nothing to save: load a mission first.")
            return
        name = Path(self.editor.view.source or "mission.plan").stem + ".plan"
        client.send_file_download(name, dump_plan(mission).encode(), save_immediately=True)
