"""Scenario 2 (a foreign object on the line) on each real autopilot, with our renderer's
camera placed by the autopilot's pose (``python -m sitl.autopilot_camera``).

The companion runs with the command line of docs/real-autopilot.md plus ``--camera
5600``; the camera process has a MAVLink link of its own to the autopilot (PX4: its
onboard payload link, UDP 14280+N -> 14030+N; ArduCopter: SERIAL2, TCP 5763) and sends
its frames to UDP 5600, all inside the test's network namespace. Then, in the same run,
the autopilot's own position controller holds the companion's hover point for as long
as the companion inspected: the companion must hover within that error.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.vehicle_state import VehicleState
from missions.frames import DEFAULT_ORIGIN
from missions.wire import companion_gcs as wire
from tests.mavlink_peer import Received, _text
from tests.real_autopilot.autopilots import (
    ArduCopterSitl,
    Px4Sih,
    planned_home,
)
from tests.real_autopilot.flight import (
    REPO,
    AutopilotPeer,
    FlightResult,
    _ned_yaw,
    companion_argv,
    fly_scenario1,
    px4_own_track,
    scenario_items,
    truth_less_offset_rmse_mm,
    wait_until,
)
from tests.real_autopilot.netns import NetNamespace
from tests.real_autopilot.scenarios import (
    Outcome,
    _connect_tcp,
    ardupilot_inspection_limits,
    px4_inspection_limits,
)

M = mavlink2
# At ArduCopter's --speedup 5 the camera's 30 fps of vehicle time are 150 rendered,
# encoded, decoded and searched frames a wall second on top of the autopilot, MAVProxy
# and the law: on 2 shared cores the companion's loop then starved (a 2.3 s gap in the
# states it flew on: held). At 1.5, with 15 fps and no router, 23 frames a wall second
# (at 2 a loaded machine still starved it: 0.82 s).
ARDUPILOT_CAMERA_SPEEDUP = 1.5
ARDUPILOT_CAMERA_FPS = 15.0
CAMERA_PORT = 5600  # the companion's --camera (inside the namespace)
INSPECT_PHASE = "inspect_object"
OWN_HOLD_S = 8.0  # vehicle time the autopilot's own controller holds the hover point


SCENARIO2_HOME = planned_home("scenario2")
PAD_HEIGHT_M = 0.3  # the take-off pad of the bundled worlds (docs/scenarios.md)
LINE_ABOVE_HOME_M = 0.6 - PAD_HEIGHT_M  # the conductor at 0.6 m: 0.3 m above the pad


def gcs_figures(received: list[Received], *, system_id: int, period_s: float = 0.2) -> dict:
    """What the ground station's vehicle model (``gcs.vehicle_state.VehicleState``, what
    ``python -m gcs`` draws) made of the traffic on PX4's GCS link, in arrival order and
    at arrival time, looked at every ``period_s``: link, mode, armed, landed state, the
    companion's phase (what the model shows: the last of its periodic NAMED_VALUE_INT
    ``phase`` and its STATUSTEXT, both routed by the autopilot; ``phase_states`` counts
    the former), detections, captures."""
    state = VehicleState(DEFAULT_ORIGIN, system_id=system_id)
    views = []
    next_s = None
    phase_states = 0
    for entry in received:
        state.handle(entry.msg, wall_s=entry.wall_s)
        phase_states += wire.PhaseState.decode(entry.msg) is not None
        if next_s is None:
            next_s = entry.wall_s
        while entry.wall_s >= next_s:
            views.append(state.snapshot(now_wall_s=next_s))
            next_s += period_s
    seen = [v for v in views if v.last_heartbeat_wall_s is not None]
    if not seen:
        return {"views": len(views), "connected": 0, "after_first_heartbeat": 0}
    first = views.index(seen[0])
    last = views[-1]
    return {
        "views": len(views),
        "connected": sum(v.connected for v in views[first:]),
        "after_first_heartbeat": len(views) - first,
        "modes": sorted({v.mode for v in seen}),
        "armed_seen": any(v.armed for v in seen),
        "landed_states": sorted({v.landed_state for v in seen if v.landed_state is not None}),
        "phases": list(dict.fromkeys(v.companion_phase for v in seen if v.companion_phase)),
        "phase_states": phase_states,
        "final": {"mode": last.mode, "armed": last.armed, "landed_state": last.landed_state,
                  "phase": last.companion_phase},
        "detections": len(last.detections),
        "captures": len(last.captures),
    }


class CameraProcess:
    """``python -m sitl.autopilot_camera`` inside the namespace, its output in a file."""

    def __init__(self, netns: NetNamespace, workdir: Path, *, connect: str,
                 world: str = "scenario2", fps: float | None = None) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = workdir / "camera.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        self.argv = [sys.executable, "-m", "sitl.autopilot_camera", "--connect", connect,
                     "--world", world, "--camera-port", str(CAMERA_PORT),
                     "--home-height", f"{PAD_HEIGHT_M:g}"]
        if fps is not None:
            self.argv += ["--fps", f"{fps:g}"]
        self.process = netns.popen(self.argv, cwd=REPO, stdin=subprocess.DEVNULL,
                                   stdout=self._log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_first_frame(self, timeout_s: float = 90.0) -> None:
        """Until the camera has sent a frame (the autopilot's pose reached it): the
        companion waits only 10 s for one, and a loaded machine's PX4 starts its payload
        link later than that."""
        deadline = time.monotonic() + timeout_s
        while "first frame sent" not in self.output():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("the camera sent no frame:\n" + self.output()[-1000:])
            time.sleep(0.2)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
        self._log.close()


def hover_figures(result: FlightResult) -> dict:
    """The companion's hold at the hover point (INSPECT): the RMSE per axis (ENU, mm) of
    its estimate against its own reference and of the truth against the same point."""
    cols = result.telemetry
    if not cols or "phase" not in cols:
        return {}
    rows = cols["phase"] == INSPECT_PHASE
    if not rows.any():
        return {"inspect_rows": 0}
    t = cols["time_s"][rows]
    est = np.column_stack([cols[f"pos_{a}"][rows] for a in "xyz"])
    err = np.column_stack([cols[f"err_{a}"][rows] for a in "xyz"])
    point = est - err  # the reference the law held, as the estimate sees it
    true = result.truth.pos_at(t)
    return {
        "inspect_rows": int(rows.sum()),
        "inspect_s": float(t[-1] - t[0]),
        "hover_point_enu_m": point.mean(0).tolist(),
        "hover_est_rmse_mm": (1e3 * np.sqrt((err ** 2).mean(0))).tolist(),
        "hover_true_rmse_mm": (1e3 * np.sqrt(((true - point) ** 2).mean(0))).tolist(),
        "hover_true_less_offset_rmse_mm": truth_less_offset_rmse_mm(true - point, err),
    }


def _inspection(result: FlightResult) -> dict:
    return result.summary.get("inspection", {}) if result.summary else {}


def px4_scenario2(netns: NetNamespace, workdir: Path, *, own_hold: bool = True,
                  companion_timeout_s: float = 150.0) -> Outcome:
    """Scenario 2 by the companion on PX4 SIH with the camera, the GCS peer on PX4's GCS
    link (what the ground station's model makes of it: ``gcs_figures``); then (if PX4
    landed upright and disarmed) PX4's own position controller holding the hover point."""
    px4 = Px4Sih(netns, workdir / "px4", home=SCENARIO2_HOME)
    camera = None
    try:
        peer = netns.run_inside(lambda: AutopilotPeer.udp_listen(px4.ports.gcs_remote))
        with peer:
            peer.wait_autopilot(timeout_s=60)
            # PX4's onboard payload link (px4-rc.mavlink): 14280+N -> 14030+N.
            camera = CameraProcess(netns, workdir,
                                   connect=f"udpin:127.0.0.1:{14030 + px4.instance}")
            if not px4.wait_log("Ready for takeoff", 60):
                raise AssertionError("PX4 never ready:\n" + px4.log_text()[-2000:])
            assert peer.interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0) == 0
            assert peer.upload(scenario_items("scenario2")) == M.MAV_MISSION_ACCEPTED
            px4_inspection_limits(peer)
            peer.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            camera.wait_first_frame()
            argv = companion_argv(f"udpin://127.0.0.1:{px4.ports.offboard_remote}", workdir,
                                  "s2", "--camera", str(CAMERA_PORT), "--line-datum", "home",
                                  "--line-height", f"{LINE_ABOVE_HOME_M:g}",
                                  "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="PX4", runs=workdir,
                                   run_id="s2", timeout_s=companion_timeout_s)
            figures = {"companion": result.figures, "hover": hover_figures(result),
                       "camera": camera.output()[-400:],
                       "companion_exit": f"exit {result.returncode}, output (tail):\n"
                                         f"{result.output[-2000:]}"}
            deadline = time.monotonic() + 20
            while peer.armed() and time.monotonic() < deadline:
                time.sleep(0.2)
            armed_at_end = peer.armed()
            time.sleep(1.0)  # the GCS's view of the end (EXTENDED_SYS_STATE at 1 Hz or so)
            figures["gcs"] = gcs_figures(list(peer.log), system_id=peer.target[0])
            if armed_at_end:  # held (AUTO.LOITER): PX4 lands it, for its own hold below
                peer.cmd(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
                deadline = time.monotonic() + 40
                while peer.armed() and time.monotonic() < deadline:
                    time.sleep(0.2)
            upright = peer.truth("PX4").tilt_deg[-1] < 10
            hover = figures["hover"]
            if own_hold and not peer.armed() and upright and hover.get("inspect_rows"):
                point = np.array(hover["hover_point_enu_m"])
                duration_s = min(max(hover["inspect_s"], 2.0), OWN_HOLD_S)
                yaw = float(np.median(result.telemetry["sp_yaw"][
                    result.telemetry["phase"] == INSPECT_PHASE]))
                figures["px4_own_hold"] = px4_own_track(
                    peer, np.array([0.0, duration_s]), np.array([point, point]),
                    np.zeros((2, 3)), yaw_rad=yaw)
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, armed_at_end, figures)
    finally:
        if camera is not None:
            camera.stop()
        px4.stop()


# --- ArduCopter -------------------------------------------------------------------------

ARDUPILOT_GUIDED = 4
_POS_MASK = 0b110111111000  # position only


def ardupilot_own_hold(peer: AutopilotPeer, point_enu: np.ndarray, *, yaw_rad: float,
                       duration_s: float) -> dict:
    """ArduCopter's own position controller (GUIDED, NAV_TAKEOFF, then position targets)
    holding ``point_enu`` for ``duration_s`` of vehicle time after settling; RMSE per axis
    (ENU, mm) of the estimate and of the truth against the point."""
    since = peer.mark()
    assert peer.cmd(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    ARDUPILOT_GUIDED) == M.MAV_RESULT_ACCEPTED
    wait_until("ArduCopter to arm", lambda: peer.cmd(
        M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED or peer.armed(), 20.0,
        poll_s=1.0)
    armed_s = peer.vehicle_time_s()
    # ArduCopter holds the motors ARMING_DELAY_SEC (2 s) + MOT_SPOOL_TIME (0.5 s) after
    # arming; a take-off sent before is accepted and not flown (then it disarms).
    wait_until("the motors live", lambda: peer.vehicle_time_s() > armed_s + 3.0, 20.0)
    lpn = peer.latest("LOCAL_POSITION_NED")
    ground_z = -lpn.z
    assert peer.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0,
                    float(point_enu[2] - ground_z)) == M.MAV_RESULT_ACCEPTED

    def send() -> None:
        peer.send(M.MAVLink_set_position_target_local_ned_message(
            int(peer.vehicle_time_s() * 1e3) & 0xFFFFFFFF, *peer.target,
            M.MAV_FRAME_LOCAL_NED, _POS_MASK, float(point_enu[1]), float(point_enu[0]),
            float(-point_enu[2]), 0, 0, 0, 0, 0, 0, _ned_yaw(yaw_rad), 0))

    def stream(seconds: float) -> tuple[float, float]:
        t0 = peer.vehicle_time_s()
        while (now := peer.vehicle_time_s()) - t0 < seconds:
            send()
            time.sleep(0.05)
        return t0, now

    def near() -> bool:
        m = peer.latest("LOCAL_POSITION_NED")
        return m is not None and float(np.linalg.norm(
            np.array([m.y, m.x, -m.z]) - point_enu)) < 0.05

    def texts() -> str:
        return "; ".join(_text(e.msg.text) for e in list(peer.log)[since:]
                         if e.msg.get_type() == "STATUSTEXT")

    # Its take-off first (a position target while landed ends it on the ground, and it
    # disarms), the targets once airborne, as the companion does.
    wait_until("ArduCopter's take-off", lambda: -peer.latest("LOCAL_POSITION_NED").z -
               ground_z > 0.8 * (point_enu[2] - ground_z), 30.0)
    t0 = peer.vehicle_time_s()
    while not near():  # to the point (vehicle time)
        if peer.vehicle_time_s() - t0 > 20.0:
            raise AssertionError(f"ArduCopter's own controller never reached {point_enu}: "
                                 f"{peer.latest('LOCAL_POSITION_NED')}; {texts()}")
        stream(0.2)
    stream(3.0)  # settle
    a, b = stream(duration_s)
    assert peer.cmd(M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0) == M.MAV_RESULT_ACCEPTED
    truth = peer.truth("ArduPilot").window(a, b)
    est = np.array([(e.msg.y, e.msg.x, -e.msg.z) for e in list(peer.log)
                    if e.msg.get_type() == "LOCAL_POSITION_NED" and peer.from_autopilot(e.msg)
                    and a <= e.msg.time_boot_ms * 1e-3 <= b])
    return {
        "hold_true_rmse_mm": (1e3 * np.sqrt(((truth.pos_enu_m - point_enu) ** 2).mean(0))
                              ).tolist(),
        "hold_est_rmse_mm": (1e3 * np.sqrt(((est - point_enu) ** 2).mean(0))).tolist(),
        "samples": len(truth.time_s),
    }


def ardupilot_scenario2(netns: NetNamespace, workdir: Path, *, own_hold: bool = True,
                        companion_timeout_s: float = 120.0) -> Outcome:
    """Scenario 2 by the companion on a port of its own (SERIAL2, TCP 5763) with
    acceleration targets (GUID_OPTIONS 0, the kind that flies Scenario 1), the camera on
    SERIAL1, the GCS peer on SERIAL0; then ArduCopter's own position controller holding
    the hover point."""
    sitl = ArduCopterSitl(netns, workdir / "ardupilot", speedup=ARDUPILOT_CAMERA_SPEEDUP,
                          home=SCENARIO2_HOME)
    camera = None
    try:
        peer = _connect_tcp(netns, sitl.ports.serial0)
        with peer:
            peer.wait_autopilot(timeout_s=30)
            camera = CameraProcess(netns, workdir, connect=f"tcp:127.0.0.1:{sitl.ports.serial1}",
                                   fps=ARDUPILOT_CAMERA_FPS)
            peer.set_param("GUID_OPTIONS", 0.0)
            ardupilot_inspection_limits(peer)
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE,
                           M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                assert peer.interval(msg_id, 50.0) == M.MAV_RESULT_ACCEPTED
            # ArduPilot sends the landed state only when asked, per port (QGroundControl
            # asks; python -m gcs does not yet: issue 15's "landed stays ?").
            assert peer.interval(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0) == \
                M.MAV_RESULT_ACCEPTED
            assert peer.upload(scenario_items("scenario2", ardupilot_home=SCENARIO2_HOME)) == \
                M.MAV_MISSION_ACCEPTED
            camera.wait_first_frame()
            argv = companion_argv(f"tcp://127.0.0.1:{sitl.ports.serial2}", workdir, "s2",
                                  "--camera", str(CAMERA_PORT), "--line-datum", "home",
                                  "--line-height", f"{LINE_ABOVE_HOME_M:g}",
                                  "--timeout", "60")
            result = fly_scenario1(netns, peer, argv, autopilot="ArduPilot", runs=workdir,
                                   run_id="s2", timeout_s=companion_timeout_s,
                                   before_truth=lambda: peer.cmd(
                                       M.MAV_CMD_REQUEST_MESSAGE,
                                       M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
            figures = {"companion": result.figures, "hover": hover_figures(result),
                       "camera": camera.output()[-400:],
                       "companion_exit": f"exit {result.returncode}, output (tail):\n"
                                         f"{result.output[-2000:]}"}
            hover = figures["hover"]
            armed = peer.armed()
            time.sleep(1.0)  # the GCS's view of the end
            figures["gcs"] = gcs_figures(list(peer.log), system_id=peer.target[0])
            if own_hold and not armed and hover.get("inspect_rows"):
                yaw = float(np.median(result.telemetry["sp_yaw"][
                    result.telemetry["phase"] == INSPECT_PHASE]))
                figures["ardupilot_own_hold"] = ardupilot_own_hold(
                    peer, np.array(hover["hover_point_enu_m"]), yaw_rad=yaw,
                    duration_s=min(max(hover["inspect_s"], 2.0), OWN_HOLD_S))
            (workdir / "figures.json").write_text(json.dumps(figures, indent=2))
            return Outcome(result, armed, figures)
    finally:
        if camera is not None:
            camera.stop()
        sitl.stop()
