"""What ArduCopter SITL does with the companion's setpoints, measured against SIM_STATE truth.

Inside a private network namespace (ARDUPILOT_SITL; root), GUIDED, the test peer sending
what companion.ardupilot sends:

1. thrust targets (GUID_OPTIONS 8), level, constant thrust from the arm on: when the
   vehicle first climbs and when EXTENDED_SYS_STATE leaves ON_GROUND, against
   ARMING_DELAY_SEC + MOT_SPOOL_TIME (``ArduPilot.motors_live``); the climb profile;
2. angle boost: vertical acceleration at the same thrust, level and at 20 deg of roll;
3. the rates of LOCAL_POSITION_NED and ATTITUDE_QUATERNION a second link gets through
   MAVProxy, with and without ``--streamrate=-1``.

    sudo ARDUPILOT_SITL=/path/to/arducopter .venv/bin/python -m bench.ardupilot_probe
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.ardupilot import GUIDED, LAND, ArduPilot
from missions.frames import quat_enu_flu_to_ned_frd, quat_from_euler
from tests.real_autopilot.autopilots import ArduCopterSitl, MavProxyRouter
from tests.real_autopilot.flight import AutopilotPeer
from tests.real_autopilot.netns import NetNamespace

M = mavlink2


def _connect(ns: NetNamespace, port: int) -> AutopilotPeer:
    deadline = time.monotonic() + 20
    while True:
        try:
            return ns.run_inside(lambda: AutopilotPeer.tcp(port))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _attitude(peer: AutopilotPeer, roll_deg: float, thrust: float):
    q = quat_enu_flu_to_ned_frd(quat_from_euler(math.radians(roll_deg), 0.0, math.pi / 2))
    return M.MAVLink_set_attitude_target_message(
        int(peer.vehicle_time_s() * 1e3), *peer.target, 7, [float(v) for v in q], 0, 0, 0,
        thrust)


def _stream(peer: AutopilotPeer, duration_s: float, roll_deg: float, thrust: float):
    t0 = peer.vehicle_time_s()
    while (now := peer.vehicle_time_s()) - t0 < duration_s:
        peer.send(_attitude(peer, roll_deg, thrust))
        time.sleep(0.01)
    return t0, now


def _arm(peer: AutopilotPeer) -> float:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        _stream(peer, 0.2, 0.0, 0.0)
        if peer.cmd(M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0:
            since = peer.mark()
            if peer.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                ack = next(i for i in range(since, len(peer.log))
                           if peer.log[i].msg.get_type() == "COMMAND_ACK")
                return max(e.msg.time_boot_ms for e in peer.log[:ack]
                           if hasattr(e.msg, "time_boot_ms") and peer.from_autopilot(e.msg)
                           ) * 1e-3
        time.sleep(0.5)
    raise RuntimeError("never armed")


def liftoff(ns: NetNamespace, workdir: Path, thrust: float) -> None:
    sitl = ArduCopterSitl(ns, workdir / f"liftoff-{thrust}", speedup=5.0)
    try:
        peer = _connect(ns, sitl.ports.serial0)
        with peer:
            peer.wait_autopilot()
            peer.set_param("GUID_OPTIONS", 8.0)
            for msg_id in (M.MAVLINK_MSG_ID_SIM_STATE, M.MAVLINK_MSG_ID_ATTITUDE,
                           M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
                peer.interval(msg_id, 50.0)
            armed_at = _arm(peer)
            _, end = _stream(peer, 5.0, 0.0, thrust)
            truth = peer.truth("ArduPilot").window(armed_at, end)
            states, t_boot = [], 0.0
            for e in list(peer.log):
                if hasattr(e.msg, "time_boot_ms") and peer.from_autopilot(e.msg):
                    t_boot = e.msg.time_boot_ms * 1e-3
                if e.msg.get_type() == "EXTENDED_SYS_STATE" and t_boot >= armed_at:
                    states.append((e.msg.landed_state, t_boot - armed_at))
            changes = [s for s, prev in zip(states[1:], states[:-1], strict=False)
                       if s[0] != prev[0]]
            rising = truth.time_s[truth.vel_enu_m_s[:, 2] > 0.05]
            d = ArduPilot()
            print(f"\n[thrust {thrust}] motors_live predicts {d.arming_delay_s + d.spool_time_s}"
                  f" s after the arm ack; first climb > 0.05 m/s at "
                  f"{rising[0] - armed_at:.2f} s; landed_state changes {changes}")
            print("  s after arm: height (m), vertical speed (m/s)")
            for k in range(0, len(truth.time_s), 5):
                s = truth.time_s[k] - armed_at
                if 2.3 <= s <= 5.0:
                    print(f"  {s:4.2f}: {truth.pos_enu_m[k, 2]:6.3f} "
                          f"{truth.vel_enu_m_s[k, 2]:6.3f}")
            if thrust >= 0.5:  # high enough by now: the angle boost
                accel = {}
                for label, roll in (("level", 0.0), ("roll 20", 20.0), ("level again", 0.0)):
                    _stream(peer, 1.0, roll, 0.37)
                    a, b = _stream(peer, 1.0, roll, 0.37)
                    w = peer.truth("ArduPilot").window(a + 0.2, b)
                    accel[label] = float(np.polyfit(w.time_s, w.vel_enu_m_s[:, 2], 1)[0])
                    print(f"  thrust 0.37 {label}: vertical acceleration {accel[label]:.3f} "
                          f"m/s2, tilt {w.tilt_deg.mean():.1f} deg")
                level = 0.5 * (accel["level"] + accel["level again"])
                print(f"  20 deg minus level: {accel['roll 20'] - level:+.3f} m/s2 (with a "
                      f"1/cos boost: 0; without: "
                      f"{-9.80665 * (1 - math.cos(math.radians(20))):+.3f})")
            peer.cmd(M.MAV_CMD_DO_SET_MODE, 1, LAND)
    finally:
        sitl.stop()


def router_rates(ns: NetNamespace, workdir: Path, streamrate: str | None) -> None:
    sitl = ArduCopterSitl(ns, workdir / f"router-{streamrate}", speedup=5.0)
    router = None
    try:
        time.sleep(0.5)
        outs = ["udp:127.0.0.1:14551"]
        router = MavProxyRouter(ns, workdir / f"mavproxy-{streamrate}",
                                master=f"tcp:127.0.0.1:{sitl.ports.serial0}", outs=outs,
                                python=sys.executable, streamrate=streamrate)
        peer = ns.run_inside(lambda: AutopilotPeer.udp_listen(14551))
        with peer:
            peer.wait_autopilot(timeout_s=30)
            # LOCAL_POSITION_NED exists once the EKF has GPS (about 40 s of vehicle time).
            while peer.vehicle_time_s() < 45.0:
                peer.interval(M.MAVLINK_MSG_ID_ATTITUDE, 10.0)
                time.sleep(0.5)
            for msg_id, hz in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
                               (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20.0)):
                peer.interval(msg_id, hz)
            t0 = peer.vehicle_time_s()
            while peer.vehicle_time_s() - t0 < 20.0:
                time.sleep(0.2)
            for kind in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"):
                times = [e.msg.time_boot_ms * 1e-3 for e in list(peer.log)
                         if e.msg.get_type() == kind and peer.from_autopilot(e.msg)]
                times = np.array(times)
                for a in (t0 + 1, t0 + 10):
                    n = ((times >= a) & (times < a + 8)).sum()
                    print(f"  MAVProxy {streamrate or 'default'}: {kind} {n / 8:.1f} Hz over "
                          f"vehicle {a - t0:.0f}-{a - t0 + 8:.0f} s after the request")
    finally:
        if router is not None:
            router.stop()
        sitl.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-router", action="store_true")
    args = parser.parse_args()
    with NetNamespace() as ns, tempfile.TemporaryDirectory(prefix="ap-probe-") as tmp:
        for thrust in (0.41, 0.55):
            liftoff(ns, Path(tmp), thrust)
        if not args.skip_router:
            print("\n[rates through MAVProxy, 50 / 20 Hz asked with SET_MESSAGE_INTERVAL]")
            for streamrate in (None, "-1"):
                router_rates(ns, Path(tmp), streamrate)


if __name__ == "__main__":
    main()
