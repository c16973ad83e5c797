"""The GUI around the 3D view: status, commands, mission, camera, tracking errors, log.

Left (the main panel): vehicle status, commands, the mission editor and transfers.
Right (a docked panel): the camera image, the tracking-error plot, captures and the
STATUSTEXT log. All of it lives in the server's scope, so every browser tab shows the
same state; confirmation dialogs open only in the tab that asked.
"""

from __future__ import annotations

import html
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import viser

from gcs.commands import CommandResult
from gcs.editor import EditorView
from gcs.mission_client import TransferStatus
from gcs.mission_edit import CorridorDrawing, describe
from gcs.vehicle_state import StateView
from missions.mission import Command, Mission
from missions.scenarios import SCENARIOS

GPS_FIX = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float",
           6: "RTK fixed"}
LANDED = {0: "unknown", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}
ERROR_WINDOW_S = 60.0
MAX_PLOT_POINTS = 600


@dataclass
class Actions:
    """What the buttons do (wired by ``gcs.app``)."""

    command: Callable[[str], None]  # "arm", "start", "hold", "land", "return", "disarm"
    needs_confirmation: Callable[[str], str | None]  # the question, or None
    load_scenario: Callable[[str], None]
    load_file: Callable[[str, bytes], None]
    select_item: Callable[[int], None]
    apply_item: Callable[[int, float, float, float, float], None]  # index, e, n, u, speed
    upload: Callable[[], None]
    download: Callable[[], None]
    save_plan: Callable[[viser.ClientHandle], None]
    corridor_width: Callable[[float], None] = lambda width_m: None  # the first corridor's
    # "plan along this line": clearance, camera distance, from, to (m along the conductor)
    plan_corridor: Callable[[float, float, float, float], None] = lambda *a: None


def placeholder(text: str, *, size: tuple[int, int] = (320, 240)) -> np.ndarray:
    """A grey frame with a line of text, shown until the first camera frame."""
    import cv2

    image = np.full((size[1], size[0], 3), 48, dtype=np.uint8)
    cv2.putText(image, text, (12, size[1] // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (210, 210, 210), 1, cv2.LINE_AA)
    return image


def _age(seconds: float | None) -> str:
    if seconds is None:
        return "never"
    return f"{seconds:.1f} s ago" if seconds < 120 else f"{seconds / 60:.0f} min ago"


def status_markdown(view: StateView, *, link_text: str) -> str:
    """The status table (also what tests read through the page)."""
    if view.connected:
        link = f"**connected**, heartbeat {_age(view.heartbeat_age_s)}"
    elif view.last_heartbeat_wall_s is None:
        link = "**waiting for a heartbeat**"
    else:
        link = f"**LOST**, last heartbeat {_age(view.heartbeat_age_s)}"
    battery = "?"
    if view.battery_v is not None:
        battery = f"{view.battery_v:.1f} V"
        if view.battery_pct is not None:
            battery += f", {view.battery_pct} %"
        if view.battery_a is not None:
            battery += f", {view.battery_a:.1f} A"
    gps = GPS_FIX.get(view.gps_fix, "?") if view.gps_fix is not None else "?"
    if view.gps_sats is not None:
        gps += f", {view.gps_sats} sats"
    if view.gps_eph_m is not None:
        gps += f", HDOP {view.gps_eph_m:.1f}"
    if view.companion_age_s is None:
        companion = "not seen"
    elif view.companion_age_s < 3.0:
        companion = f"phase **{view.companion_phase or '(none yet)'}**<br/>" \
                    f"{html.escape(view.companion_text)}"
    else:
        companion = f"**lost** ({_age(view.companion_age_s)}), last phase " \
                    f"{view.companion_phase or '-'}"
    pos = "?"
    if view.position_enu is not None:
        e, n, u = view.position_enu
        pos = f"E {e:.2f}, N {n:.2f}, U {u:.2f} m"
    mission = "?"
    if view.mission_seq is not None:
        mission = f"item {view.mission_seq}" + (
            f" of {view.mission_total}" if view.mission_total else "")
    sim = "?" if view.sim_s is None else f"{view.sim_s:.1f} s"
    rows = [
        ("Link", f"{link}<br/>{html.escape(link_text)}"),
        ("Mode", f"**{view.mode}**"),
        ("Armed", "**ARMED**" if view.armed else "disarmed"),
        ("Landed", LANDED.get(view.landed_state, "?") if view.landed_state is not None
         else "?"),
        ("Battery", battery), ("GPS", gps), ("Companion", companion), ("Position", pos),
        ("Mission", mission), ("Vehicle time", sim),
        ("Trail", f"{view.trail_len} points"),
    ]
    if view.restarts:
        rows.append(("Restarts", str(view.restarts)))
    return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


class Panels:
    def __init__(self, server: viser.ViserServer, actions: Actions) -> None:
        self.server = server
        self.actions = actions
        gui = server.gui
        gui.configure_theme(dark_mode=False, show_share_button=False,
                            brand_color=(230, 120, 20), control_width="medium",
                            titlebar_content=None)
        server.gui.main_panel.dock_left()
        server.gui.main_panel.set_width(380)

        tabs = gui.add_tab_group()
        with tabs.add_tab("Flight", viser.Icon.DRONE):
            self.status = gui.add_markdown("Starting...")
            self._command_buttons()
            self.command_result = gui.add_markdown("No command sent yet.")
        with tabs.add_tab("Mission", viser.Icon.ROUTE):
            self._mission_controls()

        self.right = gui.add_panel()
        with self.right.add_tab("Live", viser.Icon.CAMERA):
            self.camera_status = gui.add_markdown("Camera: off")
            self.camera = gui.add_image(placeholder("No camera frames yet"), label=None,
                                        format="jpeg")
            self.plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1)),
                ({"label": "vehicle time (s)"},
                 {"label": "err x (m)", "stroke": "#d62728", "width": 1.5},
                 {"label": "err y (m)", "stroke": "#2ca02c", "width": 1.5},
                 {"label": "err z (m)", "stroke": "#1f77b4", "width": 1.5}),
                title="Tracking error (companion, reference - position)",
                scales={"x": {"time": False}}, aspect=1.6)
            self.detections = gui.add_markdown("Detections: none")
        with self.right.add_tab("Captures", viser.Icon.PHOTO):
            self.captures_md = gui.add_markdown("No captures yet.")
            self.capture_folder = gui.add_folder(None)
        with self.right.add_tab("Log", viser.Icon.LIST):
            self.log = gui.add_markdown("No messages yet.")
        self.right.dock_right()
        self.right.set_width(380)
        self._capture_images: dict[int, viser.GuiImageHandle] = {}
        self._last: dict[str, object] = {}

    # --- construction -------------------------------------------------------------------

    def _command_buttons(self) -> None:
        gui = self.server.gui
        spec = [("Arm", "arm", "green", viser.Icon.POWER),
                ("Start inspection", "start", "blue", viser.Icon.PLAYER_PLAY),
                ("Hold", "hold", "yellow", viser.Icon.PLAYER_PAUSE),
                ("Land", "land", "orange", viser.Icon.ARROW_DOWN),
                ("Return", "return", "orange", viser.Icon.HOME),
                ("Disarm", "disarm", "red", viser.Icon.POWER)]
        for label, action, color, icon in spec:
            button = gui.add_button(label, color=color, icon=icon)
            button.on_click(self._on_command(action, label))

    def _on_command(self, action: str, label: str) -> Callable[[viser.GuiEvent], None]:
        def handler(event: viser.GuiEvent) -> None:
            question = self.actions.needs_confirmation(action)
            if question is None or event.client is None:
                self.actions.command(action)
                return
            self._confirm(event.client, label, question, lambda: self.actions.command(action))
        return handler

    def _confirm(self, client: viser.ClientHandle, label: str, question: str,
                 then: Callable[[], None]) -> None:
        with client.gui.add_modal(f"Confirm: {label}") as modal:
            client.gui.add_markdown(question)
            yes = client.gui.add_button(f"Yes, {label.lower()}", color="red")
            no = client.gui.add_button("Cancel")

            @yes.on_click
            def _(_: viser.GuiEvent) -> None:
                modal.close()
                then()

            @no.on_click
            def _(_: viser.GuiEvent) -> None:
                modal.close()

    def _mission_controls(self) -> None:
        gui = self.server.gui
        names = list(SCENARIOS)
        self.scenario = gui.add_dropdown("Bundled", names, initial_value=names[-1])
        load = gui.add_button("Load scenario", icon=viser.Icon.FOLDER_OPEN)
        load.on_click(lambda _: self.actions.load_scenario(self.scenario.value))
        self.upload_file = gui.add_upload_button(
            "Open .plan / .waypoints file", icon=viser.Icon.UPLOAD,
            hint="QGroundControl .plan or QGC WPL 110 (.waypoints); validated before use")

        @self.upload_file.on_upload
        def _(_: viser.GuiEvent) -> None:
            f = self.upload_file.value
            self.actions.load_file(f.name, f.content)

        self.file_status = gui.add_markdown("No mission loaded.")
        with gui.add_folder("Edit item", expand_by_default=True):
            self.item = gui.add_dropdown("Item", ["(none)"], initial_value="(none)")
            self.item.on_update(lambda _: self._select_item())
            self.east = gui.add_number("East (m)", 0.0, step=0.01)
            self.north = gui.add_number("North (m)", 0.0, step=0.01)
            self.up = gui.add_number("Up (m, world)", 0.0, step=0.01)
            self.speed = gui.add_number("Speed (m/s)", 0.2, min=0.01, step=0.01)
            apply = gui.add_button("Apply", icon=viser.Icon.CHECK)
            apply.on_click(lambda _: self._apply_item())
        save = gui.add_button("Save .plan", icon=viser.Icon.DOWNLOAD)
        save.on_click(lambda e: e.client is not None and self.actions.save_plan(e.client))
        to_vehicle = gui.add_button("Upload to vehicle", color="blue", icon=viser.Icon.SEND)
        to_vehicle.on_click(lambda _: self.actions.upload())
        from_vehicle = gui.add_button("Download from vehicle", icon=viser.Icon.DOWNLOAD)
        from_vehicle.on_click(lambda _: self.actions.download())
        self.progress = gui.add_progress_bar(0.0)
        self.transfer = gui.add_markdown("No transfer yet.")
        with gui.add_folder("Corridor scan", expand_by_default=True):
            self.corridor_md = gui.add_markdown("No corridor scan in the mission.")
            self.corridor_width = gui.add_number("Corridor width (m)", 0.0, min=0.0, max=100.0,
                                                 step=0.1)
            apply_width = gui.add_button("Apply width", icon=viser.Icon.CHECK)
            apply_width.on_click(lambda _: self.actions.corridor_width(
                float(self.corridor_width.value)))
            self.clearance = gui.add_number("Clearance above the line (m)", 0.9, min=0.3,
                                            step=0.05)
            self.trigger = gui.add_number("Camera every (m)", 0.5, min=0.0, step=0.05)
            self.line_from = gui.add_number("From (m along the line)", 0.0, min=0.0, step=0.05)
            self.line_to = gui.add_number("To (m, 0 = its end)", 0.0, min=0.0, step=0.05)
            plan = gui.add_button("Plan along this line", icon=viser.Icon.ROUTE)
            plan.on_click(lambda _: self.actions.plan_corridor(
                float(self.clearance.value), float(self.trigger.value),
                float(self.line_from.value), float(self.line_to.value)))

    def _selected_index(self) -> int | None:
        text = self.item.value
        head = text.split(" ", 1)[0]
        return int(head) if head.isdigit() else None

    def _select_item(self) -> None:
        index = self._selected_index()
        if index is not None:
            self.actions.select_item(index)

    def _apply_item(self) -> None:
        index = self._selected_index()
        if index is not None:
            self.actions.apply_item(index, float(self.east.value), float(self.north.value),
                                    float(self.up.value), float(self.speed.value))

    # --- updates (the app's draw loop) --------------------------------------------------

    def _changed(self, key: str, value: object) -> bool:
        if self._last.get(key) == value:
            return False
        self._last[key] = value
        return True

    def show_status(self, view: StateView, *, link_text: str) -> None:
        text = status_markdown(view, link_text=link_text)
        if self._changed("status", text):
            self.status.content = text

    def show_command(self, result: CommandResult | None) -> None:
        if result is None:
            return
        when = time.strftime("%H:%M:%S", time.localtime(result.sent_wall_s))
        colour = {"waiting": "gray", "done": "green", "failed": "red"}[result.state]
        text = f"{when} <span style='color:{colour}'>**{html.escape(result.text)}**</span>"
        if self._changed("command", text):
            self.command_result.content = text

    def show_editor(self, view: EditorView) -> None:
        colour = "red" if view.error else "green"
        state = " (edited, not saved)" if view.modified else ""
        text = f"<span style='color:{colour}'>{html.escape(view.message)}</span>"
        if view.mission is not None:
            text += f"<br/>Mission: {html.escape(view.source)}{state}, " \
                    f"{len(view.mission)} items"
        if self._changed("editor", text):
            self.file_status.content = text
        if self._changed("revision", view.revision) and view.mission is not None:
            options = [describe(i, it) for i, it in enumerate(view.mission.items)]
            current = self.item.value
            self.item.options = options
            self.item.value = current if current in options else options[0]

    def show_corridors(self, drawings: Sequence[CorridorDrawing], mission: Mission) -> None:
        """The corridor scans of the mission: width, vertices, generated items."""
        lines = []
        for d in drawings:
            c = mission.complex_items[d.k]
            lines.append(f"Corridor scan {d.k}: width {d.width_m:g} m, "
                         f"{len(d.line_enu)} vertices, {len(c.items)} items from item "
                         f"{c.start}, {d.altitude_m:.2f} m above home")
        text = "<br/>".join(lines) if lines else "No corridor scan in the mission."
        if self._changed("corridors", text):
            self.corridor_md.content = text
            if drawings:
                self.corridor_width.value = drawings[0].width_m

    def show_item(self, mission: Mission, index: int, enu: np.ndarray | None) -> None:
        """Fill the number fields from item ``index``."""
        item = mission.items[index]
        has_position = enu is not None
        for field in (self.east, self.north, self.up):
            field.disabled = not has_position
        if enu is not None:
            self.east.value, self.north.value, self.up.value = (round(float(v), 3) for v in enu)
        is_speed = item.command == Command.DO_CHANGE_SPEED
        self.speed.disabled = not is_speed
        if is_speed:
            self.speed.value = float(item.param2)

    def show_transfer(self, status: TransferStatus) -> None:
        if status.state == "idle":
            return
        key = (status.kind, status.state, status.done, status.total, status.result)
        if not self._changed("transfer", key):
            return
        self.progress.value = 100.0 * status.fraction
        self.progress.color = {"running": "blue", "done": "green", "failed": "red"}.get(
            status.state, "gray")
        verb = "Upload" if status.kind == "upload" else "Download"
        if status.running:
            text = f"{verb}: {status.done} of {status.total or '?'} items..."
        else:
            colour = "green" if status.state == "done" else "red"
            text = (f"{verb} {status.state}: vehicle answered "
                    f"<span style='color:{colour}'>**{status.result}**</span>"
                    if status.kind == "upload" else
                    f"{verb} {status.state}: <span style='color:{colour}'>"
                    f"**{status.result}**</span>, {status.total} items")
        self.transfer.content = text

    def show_camera(self, rgb: np.ndarray | None, status: str) -> None:
        if self._changed("camera_status", status):
            self.camera_status.content = f"Camera: {html.escape(status)}"
            if rgb is None:
                self.camera.image = placeholder(status.split(" (")[0][:44])
        if rgb is not None:
            self.camera.image = rgb

    def show_errors(self, rows: np.ndarray) -> None:
        if len(rows) < 2 or not self._changed("errors", (len(rows), float(rows[-1, 0]))):
            return
        if len(rows) > MAX_PLOT_POINTS:
            rows = rows[:: math.ceil(len(rows) / MAX_PLOT_POINTS)]
        self.plot.data = (rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3])

    def show_detections(self, view: StateView) -> None:
        lines = []
        for d in view.detections:
            where = "position unknown" if d.position_enu is None else \
                "E {:.2f}, N {:.2f}, U {:.2f} m".format(*d.position_enu)
            lines.append(f"- **{html.escape(d.ident)}**: {html.escape(d.label)} ({where})")
        text = "Detections: none" if not lines else "Detections:\n" + "\n".join(lines)
        if self._changed("detections", text):
            self.detections.content = text

    def show_captures(self, view: StateView,
                      thumbnail: Callable[[int], np.ndarray | None]) -> None:
        text = "No captures yet." if not view.captures else \
            f"{len(view.captures)} captures (newest first)."
        if self._changed("captures", text):
            self.captures_md.content = text
        for c in view.captures:
            if c.index in self._capture_images:
                continue
            thumb = thumbnail(c.index)
            if thumb is None:
                continue
            e, n, u = c.position_enu
            with self.capture_folder:
                self._capture_images[c.index] = self.server.gui.add_image(
                    thumb, label=f"#{c.index} at E {e:.2f} N {n:.2f} U {u:.2f}, "
                                 f"t {c.sim_s:.1f} s", format="jpeg", order=-c.sim_s)

    def show_log(self, view: StateView) -> None:
        if not self._changed("log", len(view.log) and (view.log[-1], len(view.log))):
            return
        lines = []
        for line in reversed(view.log[-40:]):
            when = time.strftime("%H:%M:%S", time.localtime(line.wall_s))
            colour = "red" if line.severity <= 3 else ("#b8860b" if line.severity == 4
                                                       else "inherit")
            source = "companion" if line.component == 191 else (
                "autopilot" if line.component == 1 else f"comp {line.component}")
            lines.append(f"<span style='color:{colour}'>{when} {source} "
                         f"{line.severity_name}: {html.escape(line.text)}</span>")
        self.log.content = "<br/>".join(lines) if lines else "No messages yet."
