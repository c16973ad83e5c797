"""The SITL's MAVLink face: routing between links, commands, parameters, missions,
offboard setpoints, time sync and telemetry streams, all on top of ``Autopilot``.

Routing follows the MAVLink routing rules an autopilot applies: every message learnt
on a link teaches where its (system, component) lives; a message addressed to someone
else is forwarded to the link where that target was seen (or to every other link when
broadcast or unknown), never back where it came from. This is what lets the GCS talk
to the companion (component 191) through the vehicle.

A handler that raises is counted and logged; the vehicle keeps flying.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from missions.camera_commands import MISSION_IMAGE_INDEX0
from missions.frames import quat_enu_flu_to_ned_frd, quat_from_euler, quat_to_euler
from missions.mission import Command, MissionError, MissionItem, WireItem, item_position_enu
from missions.route import SpeedAxis, speed_axis
from missions.wire.constants import FORCE_ARM_MAGIC, MODE_FLAG_CUSTOM_MODE_ENABLED, Result
from missions.wire.items import statustext_messages
from sitl import ftp_server, offboard_input, px4_modes, telemetry
from sitl.autopilot import ACCEPTED, Autopilot, FlightMode, Outcome
from sitl.geofence import FenceError, zones_from_plan
from sitl.links import Link
from sitl.mission_camera import SavedImage
from sitl.mission_server import MissionServer
from sitl.param_server import ParamServer

M = mavlink2
log = logging.getLogger("sitl.mavlink")
_NO_TARGET = -1
# DO_CHANGE_SPEED's axis -> (its cruise parameter, the limit that caps it)
_CRUISE_PARAMS = {SpeedAxis.HORIZONTAL: ("MPC_XY_CRUISE", "MPC_XY_VEL_MAX"),
                  SpeedAxis.CLIMB: ("MPC_Z_V_AUTO_UP", "MPC_Z_VEL_MAX_UP"),
                  SpeedAxis.DESCENT: ("MPC_Z_V_AUTO_DN", "MPC_Z_VEL_MAX_DN")}
_INT32_MAX = 2**31 - 1
# Altitudes a command may ask for (AMSL): from the shore of the Dead Sea to space.
_MIN_ALT_AMSL_M, _MAX_ALT_AMSL_M = -1000.0, 100_000.0
# A command handler's answer: the outcome to ACK, optionally a message sent after the ACK.
CommandReply = Outcome | tuple[Outcome, mavlink2.MAVLink_message]


def _target(msg: mavlink2.MAVLink_message) -> tuple[int, int]:
    sysid = getattr(msg, "target_system", _NO_TARGET)
    compid = getattr(msg, "target_component", 0)
    return sysid, compid


class Endpoint:
    """All links of one vehicle, and what it answers on them."""

    def __init__(self, autopilot: Autopilot, *, system_id: int = 1, unix_epoch_us: int = 0,
                 on_frame_request: Callable[[], None] | None = None) -> None:
        self.ap = autopilot
        self.system_id = system_id
        self.component_id = 1
        self.unix_epoch_us = unix_epoch_us
        self.links: list[Link] = []
        self.kinds: dict[Link, str] = {}
        self.schedules: dict[Link, telemetry.StreamSchedule] = {}
        self.routes: dict[tuple[int, int], Link] = {}
        self.params = ParamServer(autopilot.params, say=self._notice,
                                  armed=lambda: self.ap.armed)
        self.missions = MissionServer(on_mission=self._on_mission, say=self._notice,
                                      system_id=system_id, check_item=self._check_item,
                                      check_plan=self._check_plan, on_fence=self._on_fence)
        self.setpoint_errors = 0
        self.handler_errors = 0
        self._last_setpoint_warning_s = -math.inf
        self._handlers: dict[str, Callable[[Link, mavlink2.MAVLink_message], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target,
            "TIMESYNC": self._on_timesync,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        for kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
                     "MISSION_ACK"):
            self._handlers[kind] = self._on_mission_message
        self._commands: dict[int, Callable[[mavlink2.MAVLink_message, Link], CommandReply]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_LAND: lambda m, _l: self.ap.set_mode(FlightMode.LAND),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m, _l: self.ap.set_mode(FlightMode.RTL),
            M.MAV_CMD_NAV_LOITER_UNLIM: lambda m, _l: self.ap.set_mode(FlightMode.HOLD),
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_MISSION_START: self._cmd_mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: lambda m, _l: self.ap.set_mission_current(
                int(m.param1)),
            M.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            M.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            M.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            M.MAV_CMD_DO_FLIGHTTERMINATION: self._cmd_terminate,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: lambda m, link: self._send_now(
                link, M.MAVLINK_MSG_ID_HOME_POSITION),
            M.MAV_CMD_DO_MOUNT_CONTROL: self._cmd_gimbal,
            M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: self._cmd_gimbal,
        }

    # --- links ----------------------------------------------------------------------

    def add_link(self, link: Link, kind: str) -> None:
        """kind: 'gcs' or 'onboard' (selects the default telemetry rates)."""
        self.links.append(link)
        self.kinds[link] = kind
        self.schedules[link] = telemetry.StreamSchedule(kind)

    def remove_link(self, link: Link) -> None:
        if link in self.kinds:
            self.links.remove(link)
            del self.kinds[link], self.schedules[link]
            self.routes = {k: v for k, v in self.routes.items() if v is not link}

    @property
    def clock(self) -> telemetry.Clock:
        return telemetry.Clock(self.ap.time_s, self.unix_epoch_us)

    def send(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        link.send(msg)

    def broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        for link in self.links:
            link.send(msg)

    def _text(self, text: str, severity: int) -> None:
        """One STATUSTEXT (cut to 50 bytes, as PX4's own are), to every link."""
        for msg in statustext_messages(text, severity):
            self.broadcast(msg)

    def _notice(self, text: str) -> None:
        self._text(text, M.MAV_SEVERITY_NOTICE)

    # --- incoming ----------------------------------------------------------------------

    def receive(self, link: Link) -> None:
        for msg in link.read():
            try:
                self._route(link, msg)
            except Exception:  # never let one message take the vehicle down
                self.handler_errors += 1
                link.stats.handler_errors += 1
                log.exception("error handling %s from %s", msg.get_type(), link.name)

    def _route(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src[0] == self.system_id and src[1] == self.component_id:
            return  # our own message echoed back
        self.routes[src] = link
        target_sys, target_comp = _target(msg)
        for_us = target_sys in (_NO_TARGET, 0, self.system_id) and \
            target_comp in (0, self.component_id)
        if target_sys != self.system_id or target_comp != self.component_id:
            self._forward(link, msg, target_sys, target_comp)
        if for_us:
            handler = self._handlers.get(msg.get_type())
            if handler is not None:
                handler(link, msg)

    def _forward(self, source: Link, msg: mavlink2.MAVLink_message, target_sys: int,
                 target_comp: int) -> None:
        raw = msg.get_msgbuf()
        known = self.routes.get((target_sys, target_comp))
        if target_sys > 0 and target_comp > 0 and known is not None:
            if known is not source:
                known.send_raw(raw)
            return
        for link in self.links:
            if link is not source:
                link.send_raw(raw)

    # --- handlers ----------------------------------------------------------------------

    def _on_heartbeat(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.ap.note_gcs_heartbeat()

    def _on_param_list(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        for value in self.params.all_values():
            link.send(value)

    def _on_param_read(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        for value in self.params.read(msg):
            link.send(value)

    def _on_param_set(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        for value in self.params.set(msg):
            self.broadcast(value)

    def _on_mission_message(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        for out_link, reply in self.missions.handle(msg, link):
            out_link.send(reply)

    def _on_mission(self, items: list[MissionItem]) -> None:
        self.ap.set_mission(items)

    def _check_item(self, seq: int, item: MissionItem) -> None:
        """What this vehicle refuses in a mission item: an altitude outside fixed bounds
        (z = 1e30 is finite, and was flown), a point outside the geofence, a waypoint
        below the ground. MissionError names the field (-> MAV_MISSION_INVALID_PARAM*)."""
        ap = self.ap
        pos = item_position_enu(item, ap.origin, ap.home_alt_amsl_m)
        if pos is None:
            return
        alt_amsl = float(pos[2]) + ap.origin.alt_m
        if not (math.isfinite(alt_amsl) and _MIN_ALT_AMSL_M <= alt_amsl <= _MAX_ALT_AMSL_M):
            raise MissionError(f"item {seq}: z (altitude): {item.z:g} m outside "
                               f"[{_MIN_ALT_AMSL_M:g}, {_MAX_ALT_AMSL_M:g}] m AMSL", field="z")
        here = item.is_global and item.x == 0.0 and item.y == 0.0  # QGC: current position
        if not here:
            reason = ap.fence_violation(np.array([pos[0], pos[1], ap.home_enu_m[2]]))
            if reason is not None:
                raise MissionError(f"item {seq}: outside the geofence: {reason}", field="x")
        if item.command == Command.NAV_LAND:
            return  # its altitude is not flown: it descends to the ground
        reason = ap.fence_violation(np.array([ap.home_enu_m[0], ap.home_enu_m[1], pos[2]]))
        if reason is not None:
            raise MissionError(f"item {seq}: outside the geofence: {reason}", field="z")
        if not here and pos[2] < ap.vehicle.ground_height_m(float(pos[0]), float(pos[1])):
            raise MissionError(f"item {seq}: z (altitude): below the ground", field="z")

    def _check_plan(self, mission_type: int, items: list[WireItem]) -> None:
        if mission_type != M.MAV_MISSION_TYPE_FENCE:
            return
        try:
            zones_from_plan(items, self.ap.origin)
        except FenceError as exc:
            raise MissionError(str(exc), field=exc.field) from None

    def _on_fence(self, items: list[WireItem]) -> None:
        self.ap.set_fence(zones_from_plan(items, self.ap.origin))

    def _on_mission_set_current(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        self.ap.set_mission_current(msg.seq)

    def _setpoint_rejected(self, kind: str, exc: Exception) -> None:
        self.setpoint_errors += 1
        if self.ap.time_s - self._last_setpoint_warning_s > 1.0:  # at most 1 Hz of warnings
            self._last_setpoint_warning_s = self.ap.time_s
            self._text(f"{kind} rejected: {exc}", M.MAV_SEVERITY_WARNING)

    def _on_attitude_target(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        try:
            target = offboard_input.attitude_target(msg, self.ap.thrust_sp)
        except offboard_input.SetpointError as exc:
            self._setpoint_rejected("Attitude setpoint", exc)
            return
        self.ap.offboard_attitude(target)

    def _on_position_target(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        try:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                target = offboard_input.local_position_target(msg)
            else:
                target = offboard_input.global_position_target(msg, self.ap.origin,
                                                               self.ap.home_alt_amsl_m)
        except offboard_input.SetpointError as exc:
            self._setpoint_rejected("Position setpoint", exc)
            return
        self.ap.offboard_position(target)

    def _on_ftp(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        answer, what = ftp_server.reply(msg)
        log.info("%s from %d/%d", what, msg.get_srcSystem(), msg.get_srcComponent())
        link.send(answer)

    def _on_timesync(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulated) time in ns
            link.send(M.MAVLink_timesync_message(round(self.ap.time_s * 1e9), msg.ts1))

    # --- commands ----------------------------------------------------------------------

    def _on_command(self, link: Link, msg: mavlink2.MAVLink_message) -> None:
        handler = self._commands.get(msg.command)
        follow_up = None
        if handler is None:
            outcome = Outcome(Result.UNSUPPORTED, f"command {msg.command} unsupported")
        else:
            try:
                reply = handler(msg, link)
            except (ValueError, OverflowError) as exc:
                reply = Outcome(Result.DENIED, f"bad parameter: {exc}")
            except Exception:  # a handler bug: still exactly one ack, and the vehicle flies on
                self.handler_errors += 1
                link.stats.handler_errors += 1
                log.exception("command %d failed", msg.command)
                reply = Outcome(Result.FAILED, "internal error")
            outcome, follow_up = reply if isinstance(reply, tuple) else (reply, None)
        link.send(M.MAVLink_command_ack_message(
            msg.command, int(outcome.result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        if outcome.result != Result.ACCEPTED and outcome.reason:
            log.info("command %d: %s", msg.command, outcome.reason)
        if follow_up is not None:
            link.send(follow_up)

    def _cmd_arm(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        # MAVSDK and others send NaN for unused parameters
        force = math.isfinite(msg.param2) and round(msg.param2) == FORCE_ARM_MAGIC
        if msg.param1 == 1.0:
            return self.ap.arm(force=force)
        if msg.param1 == 0.0:
            return self.ap.disarm(force=force)
        return Outcome(Result.DENIED, f"param1 {msg.param1} is neither 0 nor 1")

    def _cmd_takeoff(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        altitude = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
        return self.ap.takeoff(None if math.isnan(altitude) else float(altitude))

    def _cmd_set_mode(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        if not int(msg.param1) & MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(Result.UNSUPPORTED, "only custom modes are supported")
        mode = px4_modes.mode_from_wire(int(msg.param2), int(msg.param3))
        if mode is None:
            return Outcome(Result.UNSUPPORTED, f"mode {msg.param2:.0f}/{msg.param3:.0f}")
        return self.ap.set_mode(mode)

    def _cmd_mission_start(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        first = 0 if math.isnan(msg.param1) else int(msg.param1)
        return self.ap.start_mission(max(first, 0))

    def _command_position(self, msg: mavlink2.MAVLink_message) -> np.ndarray:
        """ENU position from a command's lat/lon/alt (COMMAND_INT: x, y, z; LONG: 5, 6, 7).

        ValueError (acked DENIED) unless finite, on the globe, and at an altitude that
        telemetry can carry (an absurd home altitude would overflow GLOBAL_POSITION_INT).
        """
        if msg.get_type() == "COMMAND_INT":
            lat, lon, alt = msg.x * 1e-7, msg.y * 1e-7, msg.z
            relative = msg.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        else:
            lat, lon, alt, relative = msg.param5, msg.param6, msg.param7, False
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            raise ValueError(f"needs latitude, longitude and altitude, got {lat}, {lon}, {alt}")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError(f"latitude {lat}, longitude {lon} out of range")
        if relative:
            alt += self.ap.home_alt_amsl_m
        if not _MIN_ALT_AMSL_M <= alt <= _MAX_ALT_AMSL_M:
            raise ValueError(f"altitude {alt:g} m outside [{_MIN_ALT_AMSL_M:g}, "
                             f"{_MAX_ALT_AMSL_M:g}] m AMSL")
        return self.ap.origin.geodetic_to_enu(lat, lon, alt)

    def _cmd_reposition(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        """ENU target with NaN where the command leaves a coordinate unset (PX4: NaN
        latitude/longitude keep the horizontal position, NaN altitude the altitude;
        COMMAND_INT's INT32_MAX x/y mean unset)."""
        if msg.get_type() == "COMMAND_INT":
            unset = msg.x == _INT32_MAX and msg.y == _INT32_MAX
            lat, lon = (math.nan, math.nan) if unset else (msg.x * 1e-7, msg.y * 1e-7)
            alt = msg.z
            if msg.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                alt += self.ap.home_alt_amsl_m
            elif msg.frame not in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
                return Outcome(Result.UNSUPPORTED, f"frame {msg.frame} unsupported")
        else:
            lat, lon, alt = msg.param5, msg.param6, msg.param7
        if math.isfinite(lat) != math.isfinite(lon) or math.isinf(lat) or math.isinf(lon) \
                or math.isinf(alt):
            raise ValueError(f"latitude {lat}, longitude {lon}, altitude {alt}")
        target = np.full(3, math.nan)
        if math.isfinite(lat):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise ValueError(f"latitude {lat}, longitude {lon} out of range")
            target[:2] = self.ap.origin.geodetic_to_enu(lat, lon, self.ap.origin.alt_m)[:2]
        if math.isfinite(alt):
            if not _MIN_ALT_AMSL_M <= alt <= _MAX_ALT_AMSL_M:
                raise ValueError(f"altitude {alt:g} m outside [{_MIN_ALT_AMSL_M:g}, "
                                 f"{_MAX_ALT_AMSL_M:g}] m AMSL")
            target[2] = alt - self.ap.origin.alt_m
        speed = msg.param1 if math.isfinite(msg.param1) and msg.param1 > 0 else None
        return self.ap.reposition(target, ground_speed_m_s=speed)

    def _cmd_set_home(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        if msg.param1 == 1.0:
            return self.ap.set_home(self.ap.est.pos_enu_m)
        home = self._command_position(msg)
        # the geofence is drawn around home: a home outside it would move the fence
        # (and the return point) wherever a peer likes
        reason = self.ap.fence_violation(home)
        if reason is not None:
            return Outcome(Result.DENIED, f"Home outside the geofence: {reason}")
        return self.ap.set_home(home)

    def _cmd_change_speed(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        """The cruise speed of the axis param1 names (missions.route: PX4's SPEED_TYPE)."""
        speed = msg.param2
        if not math.isfinite(speed) or speed <= 0:
            return Outcome(Result.DENIED, f"speed {speed} invalid")
        try:
            axis = speed_axis(msg.param1)
        except MissionError as exc:
            return Outcome(Result.DENIED, str(exc))
        cruise, limit = _CRUISE_PARAMS[axis]
        self.ap.params.set(cruise, min(speed, self.ap.params[limit]))
        return ACCEPTED

    def _cmd_gimbal(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        """DO_MOUNT_CONTROL (MAVLINK_TARGETING) or DO_GIMBAL_MANAGER_PITCHYAW: the pitch,
        clipped to SIM_CAM_PTCH_MIN..MAX; the camera has no roll or yaw axis."""
        pitch = msg.param1
        if msg.command == M.MAV_CMD_DO_MOUNT_CONTROL:
            mode = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
            if mode != M.MAV_MOUNT_MODE_MAVLINK_TARGETING:
                return Outcome(Result.UNSUPPORTED, f"mount mode {mode:g}: only 2 (targeting)")
            others = (msg.param2, msg.param3)
        else:
            others = (msg.param2,)
        if any(math.isfinite(v) and v != 0.0 for v in others):
            return Outcome(Result.UNSUPPORTED, "the camera has no roll or yaw axis")
        if math.isnan(pitch):
            return ACCEPTED
        if not math.isfinite(pitch):
            return Outcome(Result.DENIED, f"pitch {pitch} invalid")
        self.ap.camera.point(float(pitch))
        return ACCEPTED

    def _cmd_terminate(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        if msg.param1 > 0.5:
            return self.ap.terminate()
        return ACCEPTED

    def _cmd_set_interval(self, msg: mavlink2.MAVLink_message, link: Link) -> Outcome:
        ok = self.schedules[link].set_interval(int(msg.param1), msg.param2, self.ap.time_s)
        return ACCEPTED if ok else Outcome(
            Result.DENIED, f"cannot stream message {msg.param1:.0f} at {msg.param2:.0f} us")

    def _cmd_get_interval(self, msg: mavlink2.MAVLink_message, link: Link) -> CommandReply:
        msg_id = int(msg.param1)
        return ACCEPTED, M.MAVLink_message_interval_message(
            msg_id, self.schedules[link].interval_us(msg_id))

    def _image_captured(self, saved: SavedImage) -> mavlink2.MAVLink_message:
        """CAMERA_IMAGE_CAPTURED of a mission capture: where the vehicle was (estimate),
        the camera's attitude (NED: the vehicle's heading, the gimbal's pitch)."""
        c = saved.capture
        lat, lon, alt = self.ap.origin.enu_to_geodetic(c.pos_enu_m)
        heading = quat_to_euler(quat_enu_flu_to_ned_frd(self.ap.est.q_wxyz))[2]
        q = quat_from_euler(0.0, math.radians(self.ap.camera.pitch_deg), heading)
        return M.MAVLink_camera_image_captured_message(
            int(c.time_s * 1e3) & 0xFFFFFFFF, self.clock.unix_epoch_us + int(c.time_s * 1e6),
            0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
            round((c.pos_enu_m[2] - self.ap.home_enu_m[2]) * 1e3), [float(v) for v in q],
            MISSION_IMAGE_INDEX0 + c.sequence, 1 if saved.ok else 0,
            saved.file_url.encode()[:205])

    def _send_now(self, link: Link, msg_id: int) -> CommandReply:
        builder = telemetry.BUILDERS.get(msg_id)
        msg = None if builder is None else builder(self.ap, self.clock)
        if msg is None:
            return Outcome(Result.DENIED, f"message {msg_id} not available")
        return ACCEPTED, msg

    def _cmd_request_message(self, msg: mavlink2.MAVLink_message, link: Link) -> CommandReply:
        return self._send_now(link, int(msg.param1))

    def _cmd_capabilities(self, msg: mavlink2.MAVLink_message, link: Link) -> CommandReply:
        return self._send_now(link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    # --- outgoing, once per autopilot tick ----------------------------------------------

    def after_tick(self) -> None:
        ap = self.ap
        while ap.texts:
            text = ap.texts.popleft()
            self._text(text.text, int(text.severity))
        while ap.mission_events:
            kind, seq = ap.mission_events.popleft()
            if kind == "reached":
                self.broadcast(M.MAVLink_mission_item_reached_message(seq))
            else:
                self.broadcast(telemetry.mission_current(ap, self.clock))
        camera = ap.camera
        while camera.saved_images:
            self.broadcast(self._image_captured(camera.saved_images.popleft()))
        for out_link, reply in self.missions.poll_timeouts():
            out_link.send(reply)
        clock = self.clock
        built: dict[int, mavlink2.MAVLink_message | None] = {}
        for link in self.links:
            for msg_id in self.schedules[link].due(ap.time_s):
                if msg_id not in built:
                    built[msg_id] = telemetry.BUILDERS[msg_id](ap, clock)
                msg = built[msg_id]
                if msg is not None:  # (a sensor the vehicle does not have: nothing)
                    link.send(msg)
