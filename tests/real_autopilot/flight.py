"""One Scenario 1 flight of the companion on a real autopilot, and what is checked.

The pieces: a GCS-like test peer (uploads the mission as a ground station would, sets
the parameters docs/real-autopilot.md asks for, records the simulator's ground truth),
the companion started with the documented command line, and the checks of issue 15:
completed, landed upright, disarmed, exit 0, the true speed never above the axis limit,
the true tilt within --max-tilt, and the tracking on the inspection leg.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.run_log import read_telemetry
from missions.plan_file import load_plan
from missions.scenarios import PATH, scenario_path
from tests.mavlink_peer import MavPeer, _text
from tests.real_autopilot.truth import Truth, truth_from_log

M = mavlink2
REPO = Path(__file__).resolve().parents[2]
MAX_TILT_DEG = 30.0  # the companion's --max-tilt default
UPRIGHT_DEG = 10.0  # a vehicle standing on its legs


class AutopilotPeer(MavPeer):
    """A ground-station peer addressed to one autopilot (system id from its heartbeat)."""

    def __init__(self, sock: socket.socket, remote: tuple[str, int] | None, *,
                 system_id: int = 255, component_id: int = 190,
                 learn_remote: bool = False) -> None:
        self._learn = learn_remote  # set before the reader thread starts
        self.target = (1, 1)
        super().__init__(sock, remote, system_id=system_id, component_id=component_id)

    @classmethod
    def udp_listen(cls, bind_port: int, *, system_id: int = 255,
                   component_id: int = 190) -> AutopilotPeer:
        """Listen on bind_port; answer whoever sends there (PX4's GCS link, a router)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", bind_port))
        sock.settimeout(0.2)
        return cls(sock, None, system_id=system_id, component_id=component_id,
                   learn_remote=True)

    def _reader(self) -> None:
        if not self._learn:
            super()._reader()
            return
        while not self._closed:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.remote = addr
            self._take(data)

    def _write(self, data: bytes) -> None:
        if self._learn:
            if self.remote is not None:
                self.sock.sendto(data, self.remote)
            return
        super()._write(data)

    def wait_autopilot(self, timeout_s: float = 60.0) -> mavlink2.MAVLink_message:
        """The first autopilot heartbeat; targets its system from then on."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.heartbeat()
            for entry in self.log:
                m = entry.msg
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and \
                        m.autopilot != M.MAV_AUTOPILOT_INVALID:
                    self.target = (m.get_srcSystem(), 1)
                    return m
            time.sleep(0.2)
        raise AssertionError("no autopilot heartbeat")

    def from_autopilot(self, msg: mavlink2.MAVLink_message) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.target

    def cmd(self, command: int, *params: float, timeout_s: float = 5.0) -> int:
        for _ in range(3):
            try:
                return self.command(command, *params, target=self.target,
                                    timeout_s=timeout_s / 3).result
            except AssertionError:
                continue
        return -1

    def interval(self, msg_id: int, rate_hz: float) -> int:
        return self.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def set_param(self, name: str, value: float,
                  param_type: int = M.MAV_PARAM_TYPE_REAL32) -> float:
        """PARAM_SET, confirmed by the PARAM_VALUE it answers with."""
        for _ in range(5):
            since = self.mark()
            self.send(M.MAVLink_param_set_message(*self.target, name.encode(), value,
                                                  param_type))
            try:
                msg = self.wait("PARAM_VALUE", since=since, timeout_s=2.0,
                                where=lambda m: _text(m.param_id) == name)
            except AssertionError:
                continue
            if abs(msg.param_value - value) < 1e-6 * max(1.0, abs(value)):
                return msg.param_value
        raise AssertionError(f"{name} could not be set to {value}")

    def upload(self, items: list[mavlink2.MAVLink_mission_item_int_message],
               timeout_s: float = 30.0) -> int:
        """Upload as a GCS does, retrying while the autopilot says it is not ready yet
        (ArduPilot answers MAV_MISSION_NO_SPACE / ERROR during boot)."""
        deadline = time.monotonic() + timeout_s
        result = -1
        while time.monotonic() < deadline:
            since = self.mark()
            self.send(M.MAVLink_mission_count_message(*self.target, len(items), 0))
            index = since
            try:
                while True:
                    found, entry = self.wait_entry(
                        ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), since=index,
                        timeout_s=3.0, where=self.from_autopilot)
                    index = found + 1
                    msg = entry.msg
                    if msg.get_type() == "MISSION_ACK":
                        result = msg.type
                        break
                    item = items[msg.seq]
                    item.target_system, item.target_component = self.target
                    self.send(item)
            except AssertionError:
                result = -1
            if result == M.MAV_MISSION_ACCEPTED:
                return result
            time.sleep(1.0)
        return result

    def latest(self, kind: str):
        for entry in reversed(self.log):
            if entry.msg.get_type() == kind and self.from_autopilot(entry.msg):
                return entry.msg
        return None

    def armed(self) -> bool:
        hb = self.latest("HEARTBEAT")
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def vehicle_time_s(self) -> float:
        for entry in reversed(self.log):
            m = entry.msg
            if self.from_autopilot(m) and hasattr(m, "time_boot_ms"):
                return m.time_boot_ms * 1e-3
        return 0.0

    def truth(self, autopilot: str) -> Truth:
        return truth_from_log((e.msg for e in list(self.log)), system_id=self.target[0],
                              autopilot=autopilot)


def scenario1_items(*, ardupilot_home: tuple[float, float, float] | None = None,
                    ) -> list[mavlink2.MAVLink_mission_item_int_message]:
    """Scenario 1 as a GCS uploads it (``scenario_items``)."""
    return scenario_items("scenario1", ardupilot_home=ardupilot_home)


def scenario_items(name: str, *, ardupilot_home: tuple[float, float, float] | None = None,
                   ) -> list[mavlink2.MAVLink_mission_item_int_message]:
    """A bundled scenario's plan as a GCS uploads it. For ArduPilot, as QGroundControl
    and MAVProxy do, a home item first (seq 0, frame 0, AMSL): ArduPilot keeps seq 0 as
    home and would otherwise overwrite the take-off with it."""
    wire = load_plan(scenario_path(name)).to_wire()
    msgs = []
    if ardupilot_home is not None:
        lat, lon, alt = ardupilot_home
        msgs.append(M.MAVLink_mission_item_int_message(
            1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
            round(lat * 1e7), round(lon * 1e7), alt, 0))
    for w in wire:
        msgs.append(M.MAVLink_mission_item_int_message(1, 1, *w))
    for seq, m in enumerate(msgs):
        m.seq = seq
        m.current = int(seq == 0)
    return msgs


def companion_argv(connect: str, runs: Path, run_id: str, *extra: str) -> list[str]:
    """The command line of docs/real-autopilot.md (plus where the run folder goes)."""
    return [sys.executable, "-m", "companion", "--connect", connect, "--start", "--arm",
            "--runs", str(runs), "--run-id", run_id, *extra]


@dataclass
class FlightResult:
    returncode: int
    output: str
    run_dir: Path
    summary: dict
    telemetry: dict[str, np.ndarray]
    truth: Truth
    figures: dict = field(default_factory=dict)


def run_companion(netns, argv: list[str], *, timeout_s: float,
                  log_path: Path) -> tuple[int, str]:
    with open(log_path, "w") as log:
        proc = netns.popen(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                           stdin=subprocess.DEVNULL)
        try:
            code = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
            code = -999
    return code, log_path.read_text(errors="replace")


def truth_less_offset_rmse_mm(true_err_m: np.ndarray, est_err_m: np.ndarray) -> list[float]:
    """Per axis, the RMSE (mm) of the true tracking error with the estimate's steady offset
    on the leg taken out: sqrt(var(true error) + mean(estimate's error)^2). EKF2's
    position is off the truth by a slowly wandering 0.1-0.25 m (GPS-grade), which neither
    controller sees and which differs between the two flights of a test more than their
    own errors do (a 245 mm offset on x in one companion flight, its true RMSE 256 mm
    against PX4's own 138 mm on the next): what is left is what the controller did."""
    return (1e3 * np.sqrt(true_err_m.var(0) + est_err_m.mean(0) ** 2)).tolist()


def behind_px4_own(ours: dict, own: dict) -> list[str]:
    """Where the companion's leg was flown worse than PX4's own controller's on the same
    leg (issue 15): against the estimate on every axis, against the truth less EKF2's
    steady offset horizontally (``truth_less_offset_rmse_mm``); empty: nowhere."""
    worse = [f"{a} against the estimate" for i, a in enumerate("xyz")
             if ours["leg_est_rmse_mm"][i] > own["leg_est_rmse_mm"][i]]
    return worse + [f"{a} against the truth" for i, a in enumerate("xy")
                    if ours["leg_true_less_offset_rmse_mm"][i] >
                    own["leg_true_less_offset_rmse_mm"][i]]


def flight_figures(result: FlightResult) -> dict:
    """What issue 15 checks, measured: true speed and tilt over the companion's flight,
    touchdown tilt, tracking RMSE on the leg (estimate and truth against the reference)."""
    cols = result.telemetry
    t = cols["time_s"]
    armed = cols["armed"] > 0.5
    fig: dict = {"rows": len(t)}
    if not len(t):
        return fig
    t0, t1 = float(t[0]), float(t[-1])
    flown = result.truth.window(t0, t1 + 1.0)
    fig["true_speed_max_m_s"] = np.abs(flown.vel_enu_m_s).max(0).tolist() \
        if len(flown.time_s) else None
    # the companion's own part: until its last setpoint (then, after a hold, the
    # autopilot's own hold mode flies: its speed is in the figure above)
    own = result.truth.window(t0, t1)
    fig["true_speed_max_companion_m_s"] = np.abs(own.vel_enu_m_s).max(0).tolist() \
        if len(own.time_s) else None
    fig["true_tilt_max_deg"] = float(flown.tilt_deg.max()) if len(flown.time_s) else None
    after = result.truth.window(t1, math.inf)
    fig["final_tilt_deg"] = float(result.truth.tilt_deg[-1])
    fig["tilt_after_deg"] = float(after.tilt_deg.max()) if len(after.time_s) else None
    leg = cols["phase"] == "inspect"
    if leg.any():
        ref = np.column_stack([cols[f"ref_{a}"][leg] for a in "xyz"])
        est = np.column_stack([cols[f"pos_{a}"][leg] for a in "xyz"])
        true = result.truth.pos_at(t[leg])
        fig["leg_est_rmse_mm"] = (1e3 * np.sqrt(((est - ref) ** 2).mean(0))).tolist()
        fig["leg_true_rmse_mm"] = (1e3 * np.sqrt(((true - ref) ** 2).mean(0))).tolist()
        fig["leg_est_minus_true_mm"] = (1e3 * (est - true).mean(0)).tolist()
        fig["leg_true_less_offset_rmse_mm"] = truth_less_offset_rmse_mm(true - ref, est - ref)
        fig["leg_samples"] = int(leg.sum())
    fig["armed_rows"] = int(armed.sum())
    return fig


def fly_scenario1(netns, peer: AutopilotPeer, argv: list[str], *, autopilot: str,
                  runs: Path, run_id: str, timeout_s: float,
                  before_truth=None) -> FlightResult:
    code, output = run_companion(netns, argv, timeout_s=timeout_s,
                                 log_path=runs / f"{run_id}.out")
    run_dir = runs / run_id
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    telemetry_path = run_dir / "telemetry.csv"
    telemetry = read_telemetry(telemetry_path) if telemetry_path.exists() else {}
    if before_truth is not None:
        before_truth()  # e.g. ask for the estimator's origin, set once it had GPS
    # Let the truth cover a second of vehicle time after the companion's last row.
    if telemetry and len(telemetry["time_s"]):
        last_s = float(telemetry["time_s"][-1])
        # (if the autopilot stopped talking, the truth ends where it ends)
        with contextlib.suppress(AssertionError):
            wait_until("truth after the flight",
                       lambda: peer.vehicle_time_s() >= last_s + 1.0, timeout_s=10.0)
    result = FlightResult(code, output, run_dir, summary, telemetry, peer.truth(autopilot))
    if telemetry:
        result.figures = flight_figures(result)
    (runs / f"{run_id}.figures.json").write_text(json.dumps(result.figures, indent=2))
    result.truth.write_csv(runs / f"{run_id}.truth.csv")  # beside the companion's telemetry
    return result


def check_safe(result: FlightResult, *, max_tilt_deg: float = MAX_TILT_DEG,
               speed_slack_m_s: float = 0.0, companion_only: bool = False) -> None:
    """The true speed never above the axis limit (plus ``speed_slack_m_s``: what the
    estimate's own velocity error allows no controller to see), the true tilt within the
    companion's limit, upright at the end: what must hold whether or not it completed.
    ``companion_only``: the speed while the companion flew (a held flight: in the second
    after the hand-back the autopilot's own hold flies, at its own limits)."""
    fig = result.figures
    context = f"\nfigures {json.dumps(fig)}\ncompanion output (tail):\n{result.output[-3000:]}"
    assert fig.get("final_tilt_deg", 0.0) < UPRIGHT_DEG, "not upright" + context
    limit = [m + speed_slack_m_s for m in PATH.axis_speed_limit_m_s]
    speed = fig["true_speed_max_companion_m_s" if companion_only else "true_speed_max_m_s"]
    for i, axis in enumerate("xyz"):
        assert speed[i] <= limit[i], f"true speed on {axis} above {limit[i]} m/s{context}"
    assert fig["true_tilt_max_deg"] <= max_tilt_deg, "tilt beyond its limit" + context


def held_safely(result: FlightResult, *, slack_m_s: float = 0.0) -> bool:
    """The companion held and handed back (its supervision, a safe outcome), the
    autopilot holding the vehicle, nothing unsafe on the way."""
    if result.summary.get("completed") or "holds" not in result.output:
        return False
    try:
        check_safe(result, speed_slack_m_s=slack_m_s, companion_only=True)
    except AssertionError:
        return False
    return True


def check_safe_and_complete(result: FlightResult, *, armed_at_end: bool,
                            max_tilt_deg: float = MAX_TILT_DEG,
                            speed_slack_m_s: float = 0.0) -> None:
    """Completes, lands upright, disarms, exit 0, completed true, the true speed never
    above the axis limit (plus ``speed_slack_m_s``), the true tilt within its limit."""
    fig = result.figures
    context = f"\nfigures {json.dumps(fig)}\ncompanion output (tail):\n{result.output[-3000:]}"
    assert result.returncode == 0, f"exit {result.returncode}{context}"
    s = result.summary
    assert s.get("completed") and s.get("landed") and s.get("disarmed"), context
    assert not armed_at_end, "the autopilot still reports armed" + context
    assert fig["final_tilt_deg"] < UPRIGHT_DEG, "not upright after landing" + context
    limit = [m + speed_slack_m_s for m in PATH.axis_speed_limit_m_s]
    for i, axis in enumerate("xyz"):
        assert fig["true_speed_max_m_s"][i] <= limit[i], \
            f"true speed on {axis} above {limit[i]} m/s{context}"
    assert fig["true_tilt_max_deg"] <= max_tilt_deg, "tilt beyond its limit" + context


def wait_until(what: str, cond, timeout_s: float, poll_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(poll_s)


# --- PX4's own position controller on the same leg ------------------------------------------

PX4_OFFBOARD = 6
_POS_VEL_MASK = 0b100111000000  # position + velocity; ignore acceleration and yaw rate


def px4_reference_leg(peer: AutopilotPeer, telemetry: dict[str, np.ndarray], *,
                      yaw_rad: float, hold_s: float = 3.0) -> dict:
    """Fly the companion's inspection leg again with PX4's own position controller
    (OFFBOARD position + velocity setpoints) on the same estimate, in the same run;
    returns the true and estimated tracking RMSE per axis (ENU, mm) on the leg."""
    leg = telemetry["phase"] == "inspect"
    t_ref = telemetry["time_s"][leg] - telemetry["time_s"][leg][0]
    ref = np.column_stack([telemetry[f"ref_{a}"][leg] for a in "xyz"])
    vref = np.column_stack([telemetry[f"ref_v{a}"][leg] for a in "xyz"])
    return px4_own_track(peer, t_ref, ref, vref, yaw_rad=yaw_rad, hold_s=hold_s)


def px4_own_track(peer: AutopilotPeer, t_ref: np.ndarray, ref: np.ndarray, vref: np.ndarray,
                  *, yaw_rad: float, hold_s: float = 3.0) -> dict:
    """PX4's own position controller (OFFBOARD position + velocity setpoints) from the
    ground: climb to ``ref[0]``, hold ``hold_s``, track ``ref``/``vref`` (ENU, against
    ``t_ref`` from 0 s), land; the true and estimated RMSE per axis (ENU, mm) while
    tracking."""
    start = ref[0]

    def send(pos_enu: np.ndarray, vel_enu: np.ndarray) -> None:
        peer.send(M.MAVLink_set_position_target_local_ned_message(
            int(peer.vehicle_time_s() * 1e3) & 0xFFFFFFFF, *peer.target,
            M.MAV_FRAME_LOCAL_NED, _POS_VEL_MASK,
            float(pos_enu[1]), float(pos_enu[0]), float(-pos_enu[2]),
            float(vel_enu[1]), float(vel_enu[0]), float(-vel_enu[2]), 0, 0, 0,
            _ned_yaw(yaw_rad), 0))

    def stream(duration_s: float, fn) -> tuple[float, float]:
        t0 = peer.vehicle_time_s()
        while (now := peer.vehicle_time_s()) - t0 < duration_s:
            send(*fn(now - t0))
            time.sleep(0.05)
        return t0, now

    lpn = peer.latest("LOCAL_POSITION_NED")
    ground = np.array([lpn.y, lpn.x, -lpn.z])
    zero = np.zeros(3)
    stream(1.0, lambda s: (ground, zero))
    assert peer.cmd(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert peer.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    stream(6.0, lambda s: (start, zero))  # climb to the leg's start and settle
    stream(hold_s, lambda s: (start, zero))

    def on_leg(s: float):
        return (np.array([np.interp(s, t_ref, ref[:, i]) for i in range(3)]),
                np.array([np.interp(s, t_ref, vref[:, i]) for i in range(3)]))

    a, b = stream(float(t_ref[-1]), on_leg)
    stream(1.0, lambda s: (ref[-1], zero))
    assert peer.cmd(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                    math.nan) == M.MAV_RESULT_ACCEPTED
    wait_until("PX4 to land and disarm", lambda: not peer.armed(), 40.0)
    truth = peer.truth("PX4").window(a, b)
    ref_true = np.column_stack([np.interp(truth.time_s - a, t_ref, ref[:, i]) for i in range(3)])
    est_rows = [(e.msg.time_boot_ms * 1e-3, e.msg.y, e.msg.x, -e.msg.z) for e in list(peer.log)
                if e.msg.get_type() == "LOCAL_POSITION_NED" and peer.from_autopilot(e.msg)
                and a <= e.msg.time_boot_ms * 1e-3 <= b]
    est = np.array(est_rows)
    ref_est = np.column_stack([np.interp(est[:, 0] - a, t_ref, ref[:, i]) for i in range(3)])
    return {
        "leg_true_rmse_mm": (1e3 * np.sqrt(((truth.pos_enu_m - ref_true) ** 2).mean(0))).tolist(),
        "leg_est_rmse_mm": (1e3 * np.sqrt(((est[:, 1:4] - ref_est) ** 2).mean(0))).tolist(),
        "leg_true_less_offset_rmse_mm": truth_less_offset_rmse_mm(truth.pos_enu_m - ref_true,
                                                                  est[:, 1:4] - ref_est),
        "true_speed_max_m_s": np.abs(truth.vel_enu_m_s).max(0).tolist(),
        "true_tilt_max_deg": float(truth.tilt_deg.max()),
        "samples": len(truth.time_s),
    }


def _ned_yaw(yaw_enu_rad: float) -> float:
    """ENU yaw (from east, counter-clockwise) as NED yaw (from north, clockwise)."""
    return math.atan2(math.cos(yaw_enu_rad), math.sin(yaw_enu_rad))
