"""``python -m sitl.autopilot_camera``: our renderer's camera placed by an autopilot's pose.

The pose logic on real pymavlink messages (placement by HOME_POSITION, what is refused),
then the bridge as a process against our own SITL over TCP: its frames must be the
SITL's own camera stream (same format, same vehicle time, same camera pose, the same
picture) when the estimate is the truth (our SITL's default estimator).
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from missions.camera_stream import FrameReceiver
from missions.frames import DEFAULT_ORIGIN, enu_to_ned, quat_enu_flu_to_ned_frd, quat_from_euler
from sitl.autopilot_camera import PoseTracker
from tests.sitl_process import REPO, stop_process

M = mavlink2
_MAV = M.MAVLink(None)


def _msg(msg: mavlink2.MAVLink_message, system: int = 1, component: int = 1):
    """A message as received: packed and parsed back (source ids set)."""
    mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
    return M.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def _heartbeat(system: int = 1, armed: bool = False):
    base = M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    return _msg(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                            0, M.MAV_STATE_STANDBY, 3), system)


def _home(east_of_origin_m: float, local_enu: tuple[float, float, float], system: int = 1):
    lat, lon, alt = DEFAULT_ORIGIN.enu_to_geodetic(
        np.array([east_of_origin_m + local_enu[0], local_enu[1], local_enu[2]]))
    x, y, z = enu_to_ned(np.array(local_enu))
    return _msg(M.MAVLink_home_position_message(round(lat * 1e7), round(lon * 1e7),
                                                round(alt * 1e3), x, y, z, [1, 0, 0, 0],
                                                0, 0, 0), system)


def _position(t_ms: int, enu: tuple[float, float, float], system: int = 1):
    x, y, z = enu_to_ned(np.array(enu))
    return _msg(M.MAVLink_local_position_ned_message(t_ms, x, y, z, 0, 0, 0), system)


def _attitude(q_enu_flu: np.ndarray, t_ms: int, system: int = 1):
    q = quat_enu_flu_to_ned_frd(q_enu_flu)
    return _msg(M.MAVLink_attitude_quaternion_message(t_ms, *map(float, q), 0, 0, 0), system)


def test_pose_placed_by_home_and_refusing_what_is_not_the_autopilots() -> None:
    tracker = PoseTracker()
    q = quat_from_euler(0.1, -0.05, 1.3)
    # Nothing counts before the autopilot's heartbeat names its system.
    assert not tracker.update(_position(1000, (1.0, 2.0, 1.5)), 0.0)
    assert tracker.stats.refused == 1
    tracker.update(_heartbeat(system=2), 0.0)
    assert tracker.system_id == 2
    tracker.update(_position(1000, (1.0, 2.0, 1.5), system=3), 0.0)  # another system
    tracker.update(_position(1000, (float("nan"), 2.0, 1.5), system=2), 0.0)
    assert tracker.stats.refused == 3 and tracker.pose() is None
    # The local frame's origin 1.2 m east of the world's, home 0.5 m north of it and
    # 0.3 m up in the local frame (an estimator's altitude offset): the world pose is the
    # local one moved 1.2 m east and 0.3 m down (home on the ground).
    tracker.update(_home(1.2, (0.0, 0.5, 0.3), system=2), 0.1)
    tracker.update(_attitude(q, 1010, system=2), 0.1)
    assert tracker.update(_position(1020, (1.0, 2.0, 1.5), system=2), 0.1)
    t, pos, q_got = tracker.pose()
    assert t == pytest.approx(1.02)
    np.testing.assert_allclose(pos, [2.2, 2.0, 1.2], atol=2e-3)  # 1e-7 deg of the wire
    tracker.home_height_m = 0.3  # home on a 0.3 m pad
    tracker.update(_home(1.2, (0.0, 0.5, 0.3), system=2), 0.1)
    np.testing.assert_allclose(tracker.pose()[1], [2.2, 2.0, 1.5], atol=2e-3)
    # Armed, home's z moves (PX4 SIH moves it by up to a metre in flight): kept.
    tracker.update(_heartbeat(system=2, armed=True), 0.2)
    tracker.update(_home(1.2, (0.0, 0.5, 1.1), system=2), 0.2)
    np.testing.assert_allclose(tracker.pose()[1], [2.2, 2.0, 1.5], atol=2e-3)
    assert abs(abs(float(np.dot(q_got, q))) - 1.0) < 1e-6
    # A non-unit quaternion is refused and the last attitude kept.
    bad = _msg(M.MAVLink_attitude_quaternion_message(1030, 2.0, 0, 0, 0, 0, 0, 0), 2)
    tracker.update(bad, 0.2)
    assert tracker.stats.refused == 4
    assert abs(abs(float(np.dot(tracker.pose()[2], q))) - 1.0) < 1e-6


def _frames(rx: FrameReceiver, n: int, timeout_s: float) -> list:
    got, deadline = [], time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        frame = rx.poll()
        if frame is None:
            time.sleep(0.005)
        else:
            got.append(frame)
    return got


@pytest.mark.integration
def test_bridge_streams_what_the_sitl_camera_streams(start_sitl) -> None:
    sitl = start_sitl("--world", "scenario2")
    own = FrameReceiver(sitl.ports.camera)
    bridged = FrameReceiver(0)
    bridge = subprocess.Popen(
        [sys.executable, "-m", "sitl.autopilot_camera", "--connect",
         f"tcp:127.0.0.1:{sitl.ports.tcp}", "--world", "scenario2",
         "--camera-port", str(bridged.port), "--home-height", "0.3"],  # spawned on the pad
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        frames = _frames(bridged, 20, timeout_s=30.0)
        assert len(frames) == 20, "the bridge sent no frames"
        reference = _frames(own, 5, timeout_s=10.0)
        assert len(reference) == 5
    finally:
        stop_process(bridge)
        own.close()
        bridged.close()
    out = bridge.stdout.read() if bridge.stdout else ""
    assert "frames sent" in out and "0 messages refused" in out, out
    assert out.count("autopilot_camera: first frame sent") == 1, out  # what the tier waits on
    times = np.array([f.sim_time_s for f in frames])
    assert np.all(np.diff(times) > 0)  # in vehicle time, each a new pose
    # Stamped in vehicle time (time_boot_ms), within a few frames of the SITL's own.
    assert abs(times[-1] - reference[-1].sim_time_s) < 1.0
    last, ref = frames[-1], reference[-1]
    assert last.header.pose_valid and last.image is not None
    assert (last.header.width_px, last.header.height_px) == (ref.header.width_px,
                                                             ref.header.height_px)
    # The vehicle rests on its pad: the same camera pose to the millimetre ...
    np.testing.assert_allclose(last.header.camera_pos_enu, ref.header.camera_pos_enu,
                               atol=5e-3)
    dq = abs(float(np.dot(last.header.camera_q_wxyz, ref.header.camera_q_wxyz)))
    assert dq > 1 - 1e-5
    # ... and the same picture (sensor noise and JPEG apart).
    diff = np.abs(last.image.astype(float) - ref.image.astype(float)).mean()
    assert diff < 4.0, diff
