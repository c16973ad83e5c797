"""Our renderer's downward camera, placed by a real autopilot's pose:
``python -m sitl.autopilot_camera``.

    python -m sitl.autopilot_camera --connect udpin:127.0.0.1:14030 --world scenario2

It reads the autopilot's estimate over MAVLink (LOCAL_POSITION_NED and
ATTITUDE_QUATERNION, or ATTITUDE; HOME_POSITION for where the local frame is), asks
for them with SET_MESSAGE_INTERVAL on its own link, and streams the camera of a bundled
(or any) world exactly as ``python -m sitl`` does (``sitl.frame_streamer``, the format
of ``missions.camera_stream``), so that ``python -m companion --camera 5600`` works
unchanged against PX4 SIH or ArduCopter SITL.

- Frames are due at ``--fps`` of the autopilot's time (``time_boot_ms``), stamped with
  the exposure's vehicle time, which is the companion's clock too; at ArduCopter's
  ``--speedup`` the stream speeds up with it.
- Placement. Horizontally the local frame sits where HOME_POSITION says (its WGS84
  position less its local x, y), so the world's conductors lie under a mission planned
  in WGS84 around ``--origin`` (the world's origin; default PX4's SITL home, as
  ``python -m sitl --home``). Vertically home (where the vehicle stood when the
  autopilot set it) is at the world's ``--home-height`` (default 0: the ground): a GPS
  or baro altitude, and so the local frame's z = 0, is decimetres off the ground (EKF2
  starts -0.1..-0.5 m off on PX4 SIH), and the companion's ``--line-datum home`` takes
  the conductor's height from home too. Home's z is taken while disarmed only: PX4
  SIH's HOME_POSITION moves its z (and altitude) by up to a metre in flight.
- The camera sees the world from the autopilot's *estimate*: the vision's view agrees
  with the state the companion flies on (the estimate's own error is not in the images).
- Nothing received is trusted: messages from other systems or components, non-finite or
  out-of-range fields are counted and dropped; frames wait for a home and an attitude.

Connection strings are pymavlink's: ``udpin:HOST:PORT`` (listen: PX4's onboard payload
link sends to 14030 + N), ``tcp:HOST:PORT`` (ArduPilot's SERIAL1/2), ``udpout:``; the
``udpin://`` form is accepted too.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from missions.camera import CameraModel
from missions.frames import (
    DEFAULT_ORIGIN,
    GeodeticOrigin,
    local_origin_from_home,
    ned_to_enu,
    quat_from_euler,
    quat_ned_frd_to_enu_flu,
)
from missions.world import World, WorldError, load_world, world_path
from sitl.frame_streamer import FrameStreamer
from sitl.render import Renderer

M = mavlink2
CAMERA_COMPONENT = M.MAV_COMP_ID_CAMERA  # 100
REQUEST_PERIOD_S = 2.0  # wall seconds between requests until the streams arrive
STREAM_STALE_S = 1.0  # wall seconds without a message: ask again (reboot, lost request)
MAX_LOCAL_M = 1e5  # a local position farther than this is not a vehicle near home


@dataclass
class BridgeStats:
    messages: int = 0
    refused: int = 0  # from another system, out of range, not finite
    poses: int = 0
    frames_sent: int = 0
    requests: int = 0


@dataclass
class PoseTracker:
    """The autopilot's newest estimate, in the world frame of ``world_origin``.

    ``update(msg)`` takes any message and keeps what it needs; ``pose()`` gives
    ``(time_s, pos_enu_m, q_wxyz)`` once a local position, an attitude and a home have
    arrived, else None.
    """

    world_origin: GeodeticOrigin = DEFAULT_ORIGIN
    home_height_m: float = 0.0  # the world's z of home
    system_id: int | None = None  # the autopilot's; learned from its first heartbeat
    armed: bool = False  # the autopilot's heartbeat says so
    stats: BridgeStats = field(default_factory=BridgeStats)
    time_s: float | None = None
    pos_local_enu_m: np.ndarray | None = None
    q_wxyz: np.ndarray | None = None
    local_origin_offset_m: np.ndarray | None = None  # world ENU of the local origin (x, y)
    last_position_wall_s: float = -math.inf
    last_attitude_wall_s: float = -math.inf
    last_home_wall_s: float = -math.inf

    def update(self, msg: object, now_wall_s: float) -> bool:
        """Take one message; True when it carried a new local position."""
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "BAD_DATA":
            return False
        self.stats.messages += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())  # type: ignore[attr-defined]
        if kind == "HEARTBEAT" and src[1] == M.MAV_COMP_ID_AUTOPILOT1 and \
                msg.autopilot != M.MAV_AUTOPILOT_INVALID:  # type: ignore[attr-defined]
            if self.system_id is None:
                self.system_id = src[0]
            if src[0] == self.system_id:
                self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]
            return False
        if self.system_id is None or src != (self.system_id, M.MAV_COMP_ID_AUTOPILOT1):
            if kind in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE",
                        "HOME_POSITION"):
                self.stats.refused += 1
            return False
        try:
            if kind == "LOCAL_POSITION_NED":
                return self._position(msg, now_wall_s)
            if kind == "ATTITUDE_QUATERNION":
                self._attitude(np.array([msg.q1, msg.q2, msg.q3, msg.q4]),  # type: ignore[attr-defined]
                               now_wall_s)
            elif kind == "ATTITUDE" and now_wall_s - self.last_attitude_wall_s > 0.2:
                # Euler angles only while no quaternion comes (ArduPilot may send both).
                e = (msg.roll, msg.pitch, msg.yaw)  # type: ignore[attr-defined]
                if all(map(math.isfinite, e)):
                    self._attitude(quat_from_euler(*e), now_wall_s, euler=True)
                else:
                    self.stats.refused += 1
            elif kind == "HOME_POSITION":
                self._home(msg, now_wall_s)
        except (ValueError, FloatingPointError):
            self.stats.refused += 1
        return False

    def _position(self, msg: object, now_wall_s: float) -> bool:
        ned = np.array([msg.x, msg.y, msg.z], dtype=float)  # type: ignore[attr-defined]
        if not (np.all(np.isfinite(ned)) and np.all(np.abs(ned) < MAX_LOCAL_M)):
            self.stats.refused += 1
            return False
        self.time_s = msg.time_boot_ms * 1e-3  # type: ignore[attr-defined]
        self.pos_local_enu_m = ned_to_enu(ned)
        self.last_position_wall_s = now_wall_s
        self.stats.poses += 1
        return True

    def _attitude(self, q_ned_frd: np.ndarray, now_wall_s: float, *, euler: bool = False) -> None:
        n = float(np.linalg.norm(q_ned_frd))
        if not (np.all(np.isfinite(q_ned_frd)) and abs(n - 1.0) < 0.1):
            self.stats.refused += 1
            return
        self.q_wxyz = quat_ned_frd_to_enu_flu(q_ned_frd / n)
        if not euler:
            self.last_attitude_wall_s = now_wall_s

    def _home(self, msg: object, now_wall_s: float) -> None:
        lat, lon = msg.latitude * 1e-7, msg.longitude * 1e-7  # type: ignore[attr-defined]
        alt = msg.altitude * 1e-3  # type: ignore[attr-defined]
        local = np.array([msg.x, msg.y, msg.z], dtype=float)  # type: ignore[attr-defined]
        if not (np.all(np.isfinite(local)) and np.all(np.abs(local) < MAX_LOCAL_M)):
            self.stats.refused += 1
            return
        origin = local_origin_from_home(lat, lon, alt, ned_to_enu(local))  # ValueError if bad
        offset = self.world_origin.geodetic_to_enu(origin.lat_deg, origin.lon_deg,
                                                   origin.alt_m)
        if self.armed and self.local_origin_offset_m is not None:
            offset[2] = self.local_origin_offset_m[2]  # home's z moves in flight: kept
        else:
            offset[2] = self.home_height_m - float(ned_to_enu(local)[2])  # home at its height
        self.local_origin_offset_m = offset
        self.last_home_wall_s = now_wall_s

    def pose(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        if self.time_s is None or self.pos_local_enu_m is None or self.q_wxyz is None or \
                self.local_origin_offset_m is None:
            return None
        return self.time_s, self.pos_local_enu_m + self.local_origin_offset_m, self.q_wxyz


def _url(text: str) -> str:
    """pymavlink's connection string from ours (``udpin://h:p`` -> ``udpin:h:p``)."""
    for scheme in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        if text.startswith(f"{scheme}://"):
            return f"{scheme}:{text[len(scheme) + 3:]}"
    return text


class AutopilotCamera:
    """The bridge: MAVLink in, camera frames out (``run`` until ``stop``)."""

    def __init__(self, *, connect: str, world: World, camera_host: str = "127.0.0.1",
                 camera_port: int = 5600, fps: float | None = None,
                 world_origin: GeodeticOrigin = DEFAULT_ORIGIN, home_height_m: float = 0.0,
                 camera: CameraModel | None = None) -> None:
        self.conn = mavutil.mavlink_connection(_url(connect), source_system=1,
                                               source_component=CAMERA_COMPONENT,
                                               dialect="common", autoreconnect=True)
        self.tracker = PoseTracker(world_origin=world_origin, home_height_m=home_height_m)
        self.streamer = FrameStreamer(Renderer(world, camera), host=camera_host,
                                      port=camera_port, fps=fps)
        self.rate_hz = 2.0 * self.streamer.fps  # telemetry asked at twice the frame rate
        self._stop = False
        self._first_frame_said = False
        self._last_request_wall_s = -math.inf
        self._last_heartbeat_wall_s = -math.inf

    @property
    def stats(self) -> BridgeStats:
        s = self.tracker.stats
        s.frames_sent = self.streamer.stats.frames_sent
        return s

    def stop(self) -> None:
        self._stop = True

    def _send_requests(self, now: float) -> None:
        t = self.tracker
        if t.system_id is None:
            return
        self.conn.mav.srcSystem = t.system_id  # a camera on the vehicle: its system id
        if now - self._last_heartbeat_wall_s >= 1.0:
            self._last_heartbeat_wall_s = now
            self.conn.mav.heartbeat_send(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)
        fresh = (now - t.last_position_wall_s < STREAM_STALE_S and
                 now - t.last_attitude_wall_s < STREAM_STALE_S and
                 now - t.last_home_wall_s < 10.0)
        if fresh or now - self._last_request_wall_s < REQUEST_PERIOD_S:
            return
        self._last_request_wall_s = now
        interval_us = 1e6 / self.rate_hz
        for msg_id, us in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, interval_us),
                           (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, interval_us),
                           (M.MAVLINK_MSG_ID_HOME_POSITION, 1e6)):
            self.conn.mav.command_long_send(t.system_id, M.MAV_COMP_ID_AUTOPILOT1,
                                            M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, us,
                                            0, 0, 0, 0, 0)
        self.conn.mav.command_long_send(t.system_id, M.MAV_COMP_ID_AUTOPILOT1,
                                        M.MAV_CMD_REQUEST_MESSAGE, 0,
                                        M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        self.tracker.stats.requests += 1

    def step(self, timeout_s: float = 0.05) -> None:
        """Receive what is there (waiting at most ``timeout_s``), send a frame if due."""
        try:
            msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        except (OSError, ValueError):  # a link fault or garbage: the next call retries
            msg = None
            time.sleep(timeout_s)
        now = time.monotonic()
        while msg is not None:
            if self.tracker.update(msg, now):
                pose = self.tracker.pose()
                if pose is not None:
                    self.streamer.maybe_send(*pose)
                    if not self._first_frame_said and self.stats.frames_sent:
                        # what a script starting the companion after it can wait on
                        print("autopilot_camera: first frame sent", flush=True)
                        self._first_frame_said = True
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError):
                msg = None
        # Not connected yet (TCP) or nobody to send to yet (udpin before contact).
        with contextlib.suppress(OSError):
            self._send_requests(now)

    def run(self) -> None:
        while not self._stop:
            self.step()

    def close(self) -> None:
        self.streamer.close()
        self.conn.close()


def _load_world(text: str) -> World:
    path = Path(text)
    return load_world(path if path.suffix or path.exists() else world_path(text))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sitl.autopilot_camera", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True, metavar="URL",
                   help="the autopilot: udpin:127.0.0.1:14030 (PX4's payload link), "
                        "tcp:127.0.0.1:5763 (ArduPilot SERIAL2), ...")
    p.add_argument("--world", required=True, help="world .toml file or bundled world name")
    p.add_argument("--camera-port", type=int, default=5600, metavar="PORT",
                   help="UDP port the frames go to (the companion's --camera; default 5600)")
    p.add_argument("--camera-host", default="127.0.0.1")
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of the autopilot's time (default: the camera's, 30)")
    p.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                   help="WGS84 position of the world's origin (default "
                        f"{DEFAULT_ORIGIN.lat_deg},{DEFAULT_ORIGIN.lon_deg},"
                        f"{DEFAULT_ORIGIN.alt_m:g}, as python -m sitl --home)")
    p.add_argument("--home-height", type=float, default=0.0, metavar="M",
                   help="the world's z of home, where the vehicle takes off (default 0, the "
                        "ground; a take-off pad's height)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        world = _load_world(args.world)
        origin = GeodeticOrigin.parse(args.origin) if args.origin else DEFAULT_ORIGIN
        if not 1 <= args.camera_port <= 65535:
            raise ValueError(f"--camera-port {args.camera_port} is not a UDP port")
        if not (math.isfinite(args.home_height) and abs(args.home_height) < 1e4):
            raise ValueError(f"--home-height {args.home_height} is not a height")
        bridge = AutopilotCamera(connect=args.connect, world=world,
                                 camera_host=args.camera_host, camera_port=args.camera_port,
                                 fps=args.fps, world_origin=origin,
                                 home_height_m=args.home_height)
    except (WorldError, ValueError, OSError) as exc:
        print(f"autopilot_camera: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: bridge.stop())
    signal.signal(signal.SIGINT, lambda *_: bridge.stop())
    print(f"autopilot_camera: {args.connect} -> camera UDP {args.camera_host}:"
          f"{args.camera_port} ({bridge.streamer.fps:g} fps of vehicle time)", flush=True)
    try:
        bridge.run()
    finally:
        s = bridge.stats
        print(f"autopilot_camera: {s.poses} poses, {s.frames_sent} frames sent, "
              f"{s.refused} messages refused, {s.requests} requests", flush=True)
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
