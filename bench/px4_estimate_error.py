"""How far PX4's EKF2 estimate (LOCAL_POSITION_NED) is from SIH's ground truth.

Starts PX4 SIH (PX4_SITL_DIR) inside a private network namespace, takes off with PX4's own
NAV_TAKEOFF, holds in AUTO.LOITER, then flies slow legs at 0.2 m/s with PX4's own position
controller (OFFBOARD position + velocity setpoints), and lands. It records, on the offboard
link, LOCAL_POSITION_NED and ATTITUDE_QUATERNION (EKF2) and HIL_STATE_QUATERNION, which
PX4 fills from the simulator's *_groundtruth topics, plus GPS_RAW_INT, and prints the
estimate error statistics (bench/estimate_stats.py).

    sudo PX4_SITL_DIR=/path/to/px4 .venv/bin/python -m bench.px4_estimate_error \
        --hover-s 90 --out runs/px4_estimate.npz

Needs root (network namespace). About 3 minutes of wall time (SIH runs in real time).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from bench.estimate_stats import analyse, format_report
from missions.wire.modes import Px4AutoSub, Px4Main, px4_main_sub
from tests.real_autopilot.autopilots import Px4Sih
from tests.real_autopilot.netns import NetNamespace

mav = mavutil.mavlink

PX4_MAIN_AUTO = Px4Main.AUTO
PX4_MAIN_OFFBOARD = Px4Main.OFFBOARD
PX4_AUTO_LOITER = Px4AutoSub.LOITER

STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 20.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
}


class Recorder:
    """One MAVLink link to PX4; records what arrives, streams offboard setpoints if set."""

    def __init__(self, link: mavutil.mavfile) -> None:
        self.link = link
        self.rows: dict[str, list[list[float]]] = {
            "lpn": [], "att": [], "truth": [], "gps": [], "ref": []}
        self.counts: dict[str, list[float]] = {}
        self.origin: tuple[float, float, float] | None = None
        self.acks: dict[int, int] = {}
        self.heartbeat: mavutil.mavlink.MAVLink_heartbeat_message | None = None
        self.landed_state = 0
        self.texts: list[str] = []
        self.setpoint = None  # (t_start, fn(t) -> (pos_ned, vel_ned))
        self._last_sp = 0.0
        self.yaw = 0.0

    def pump(self, duration_s: float, until=None) -> bool:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            msg = self.link.recv_match(blocking=True, timeout=0.01)
            now = time.monotonic()
            if msg is not None:
                self._record(msg, now)
            if self.setpoint is not None and now - self._last_sp >= 0.05:
                self._send_setpoint(now)
            if until is not None and until():
                return True
        return until is None

    def _record(self, msg, now: float) -> None:
        kind = msg.get_type()
        self.counts.setdefault(kind, []).append(now)
        if kind == "LOCAL_POSITION_NED":
            self.rows["lpn"].append([now, msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z,
                                     msg.vx, msg.vy, msg.vz])
        elif kind == "ATTITUDE_QUATERNION":
            self.rows["att"].append([now, msg.time_boot_ms * 1e-3, msg.q1, msg.q2, msg.q3,
                                     msg.q4])
            self.yaw = math.atan2(2 * (msg.q1 * msg.q4 + msg.q2 * msg.q3),
                                  1 - 2 * (msg.q3**2 + msg.q4**2))
        elif kind == "HIL_STATE_QUATERNION":
            q = msg.attitude_quaternion
            self.rows["truth"].append([now, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                                       msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2,
                                       q[0], q[1], q[2], q[3]])
        elif kind == "GPS_RAW_INT":
            self.rows["gps"].append([now, msg.time_usec * 1e-6, msg.lat * 1e-7,
                                     msg.lon * 1e-7, msg.alt * 1e-3, msg.fix_type,
                                     msg.satellites_visible])
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            self.texts.append(f"{now:.2f} {msg.text}")
            print("  PX4:", msg.text)

    def _send_setpoint(self, now: float) -> None:
        t0, fn = self.setpoint
        pos, vel = fn(now - t0)
        self.rows["ref"].append([now, *pos, *vel])
        # position + velocity feed-forward, yaw held: ignore accel (64|128|256), yaw rate.
        self.link.mav.set_position_target_local_ned_send(
            0, self.link.target_system, self.link.target_component, mav.MAV_FRAME_LOCAL_NED,
            0b100111000000, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], 0, 0, 0,
            self.yaw, 0)
        self._last_sp = now

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        self.acks.pop(cmd, None)
        p = [*params, *([0.0] * (7 - len(params)))]
        for _ in range(3):
            self.link.mav.command_long_send(self.link.target_system, self.link.target_component,
                                            cmd, 0, *p)
            if self.pump(timeout_s / 3, until=lambda: cmd in self.acks):
                return self.acks[cmd]
        return -1

    def px4_mode(self) -> tuple[int, int]:
        if self.heartbeat is None:
            return (0, 0)
        return px4_main_sub(self.heartbeat.custom_mode)

    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def last_lpn(self) -> np.ndarray:
        return np.array(self.rows["lpn"][-1][2:8])


def rate_hz(times: list[float], t0: float, t1: float) -> float:
    n = sum(1 for t in times if t0 <= t <= t1)
    return n / max(1e-9, t1 - t0)


def fly(args: argparse.Namespace, workdir: Path) -> dict:
    phases: dict[str, list[float]] = {}
    with NetNamespace() as ns:
        px4 = Px4Sih(ns, workdir)
        try:
            print(f"PX4 instance {px4.instance}, log {px4.log_path}")
            link = ns.run_inside(lambda: mavutil.mavlink_connection(
                f"udpin:127.0.0.1:{px4.ports.offboard_remote}", source_system=px4.system_id,
                source_component=191, dialect="common"))
            rec = Recorder(link)
            if not rec.pump(60, until=lambda: rec.heartbeat is not None):
                raise RuntimeError("no heartbeat from PX4")
            link.target_system, link.target_component = px4.system_id, 1
            # Telemetry the onboard link gives unasked, for the record.
            t0 = time.monotonic()
            rec.pump(3.0)
            default_rates = {k: rate_hz(v, t0, time.monotonic()) for k, v in rec.counts.items()}
            for msg_id, hz in STREAMS_HZ.items():
                ack = rec.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
                print(f"  interval {msg_id} at {hz} Hz: ack {ack}")
            if not px4.wait_log("Ready for takeoff", 60):
                raise RuntimeError("PX4 not ready for takeoff")
            # Requested only now: EKF2 sets its origin at its first GPS fix.
            rec.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            rec.pump(10, until=lambda: rec.origin is not None)
            t = time.monotonic()
            rec.pump(args.ground_s)
            phases["ground"] = [t, time.monotonic()]
            ack = rec.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            print("arm ack", ack)
            ack = rec.command(mav.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan,
                              math.nan, math.nan)
            print("takeoff ack", ack)
            t = time.monotonic()
            # Climbed: in air (EXTENDED_SYS_STATE), 0.2 m from the 2.5 m default, loitering.
            rec.pump(40, until=lambda: rec.landed_state == mav.MAV_LANDED_STATE_IN_AIR
                     and rec.last_lpn()[2] < -2.3
                     and rec.px4_mode() == (PX4_MAIN_AUTO, PX4_AUTO_LOITER))
            phases["takeoff"] = [t, time.monotonic()]
            rec.pump(3.0)  # settle after the climb
            t = time.monotonic()
            rec.pump(args.hover_s)
            phases["loiter"] = [t, time.monotonic()]
            # OFFBOARD: PX4's position controller on the same estimate, slow legs.
            hold = rec.last_lpn()[:3].copy()
            rec.setpoint = (time.monotonic(), lambda s: (hold, np.zeros(3)))
            rec.pump(1.5)
            ack = rec.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              PX4_MAIN_OFFBOARD)
            print("offboard ack", ack)
            rec.pump(3.0)
            speed = args.leg_speed_m_s
            for name, axis in (("leg_north", np.array([1.0, 0, 0])),
                               ("leg_east", np.array([0, 1.0, 0]))):
                start = hold.copy()
                length = args.leg_m

                def ref(s: float, start=start, axis=axis, length=length):
                    d = min(max(s, 0.0) * speed, length)
                    v = axis * speed if 0.0 <= s * speed < length else np.zeros(3)
                    return start + axis * d, v

                t = time.monotonic()
                rec.setpoint = (t, ref)
                rec.pump(length / speed)
                phases[name] = [t, time.monotonic()]
                hold = start + axis * length
                rec.setpoint = (time.monotonic(), lambda s, hold=hold: (hold, np.zeros(3)))
                t = time.monotonic()
                rec.pump(args.settle_s)
                phases[name + "_hold"] = [t, time.monotonic()]
            ack = rec.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                              math.nan)
            rec.setpoint = None
            print("land ack", ack)
            t = time.monotonic()
            rec.pump(40, until=lambda: not rec.armed())
            phases["land"] = [t, time.monotonic()]
            end = time.monotonic()
            lpn_t = [r[0] for r in rec.rows["lpn"]]
            requested_rates = {k: rate_hz(v, phases["loiter"][0], phases["loiter"][1])
                               for k, v in rec.counts.items()}
            return {
                "rows": {k: np.array(v) for k, v in rec.rows.items()},
                "origin": rec.origin,
                "phases": phases,
                "default_rates_hz": default_rates,
                "requested_rates_hz": requested_rates,
                "requested_hz": {str(k): v for k, v in STREAMS_HZ.items()},
                "texts": rec.texts,
                "lpn_span_s": [lpn_t[0], end] if lpn_t else [],
            }
        finally:
            px4.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hover-s", type=float, default=90.0)
    parser.add_argument("--ground-s", type=float, default=20.0)
    parser.add_argument("--leg-m", type=float, default=5.0)
    parser.add_argument("--leg-speed-m-s", type=float, default=0.2)
    parser.add_argument("--settle-s", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=Path("runs/px4_estimate.npz"))
    parser.add_argument("--workdir", type=Path, help="keep PX4's log and ulog here")
    parser.add_argument("--analyse", type=Path, help="only analyse a saved .npz")
    args = parser.parse_args()
    if args.analyse:
        data = dict(np.load(args.analyse, allow_pickle=True))
        data = {k: (v.item() if v.dtype == object and v.shape == () else v)
                for k, v in data.items()}
    else:
        if args.workdir:
            data = fly(args, args.workdir)
        else:
            with tempfile.TemporaryDirectory(prefix="px4-est-") as tmp:
                data = fly(args, Path(tmp))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        flat = {f"rows_{k}": v for k, v in data["rows"].items()}
        np.savez(args.out, **flat, meta=json.dumps({k: v for k, v in data.items()
                                                     if k != "rows"}))
        print("saved", args.out)
        data = dict(np.load(args.out, allow_pickle=True))
    meta = json.loads(str(data["meta"]))
    rows = {k[5:]: data[k] for k in data if k.startswith("rows_")}
    print(format_report(analyse(rows, meta), meta))


if __name__ == "__main__":
    main()
