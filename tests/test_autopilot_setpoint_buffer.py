"""The autopilot refills the vehicle's setpoint only when it changed (sitl.autopilot,
Autopilot.tick): after every tick the buffer the vehicle flew holds exactly what a refill
would have written, bit for bit, whatever the offboard target did in between (the same
object for several ticks, changed in place, -0.0 after 0.0, another dtype, body rates)."""

from __future__ import annotations

import numpy as np

from missions.frames import DEFAULT_ORIGIN
from sitl.autopilot import AttitudeTarget, Autopilot, FlightMode
from sitl.params import ParamStore
from sitl.vehicle import attitude_setpoint_vector


def _expected(ap: Autopilot, target: AttitudeTarget) -> bytes:
    """What a refill writes for the target the tick flew (Autopilot._control's reading)."""
    thrust_n = min(max(target.thrust, 0.0), 1.0) * ap.vehicle.max_thrust_n
    if target.q_wxyz is None:
        return attitude_setpoint_vector(ap.attitude_sp_q, thrust_n, target.body_rate_rad_s,
                                        use_attitude=False).tobytes()
    return attitude_setpoint_vector(target.q_wxyz, thrust_n, target.body_rate_rad_s).tobytes()


def test_the_buffer_is_what_a_refill_writes_after_every_tick() -> None:
    ap = Autopilot(ParamStore({}), origin=DEFAULT_ORIGIN)
    level = ap.est.q_wxyz.copy()
    hover = ap.params["MPC_THR_HOVER"]
    for _ in range(5):  # PX4: setpoints stream before OFFBOARD
        ap.offboard_attitude(AttitudeTarget(level.copy(), 0.0))
        ap.tick()
    assert ap.set_mode(FlightMode.OFFBOARD).ok and ap.arm().ok
    tilted = np.array([0.9990482, 0.0436194, 0.0, 0.0])
    held = AttitudeTarget(level.copy(), 1.05 * hover)
    steps: list[AttitudeTarget | None] = [
        held, None, None, None,  # the same target flown for several ticks
        AttitudeTarget(tilted, 1.05 * hover), None,
        AttitudeTarget(level.copy(), 0.0), AttitudeTarget(level.copy(), -0.0),  # 0.0, -0.0
        AttitudeTarget(level.copy(), 0.0),
        AttitudeTarget(level.astype(np.float32), hover), None,  # another dtype: refilled
        AttitudeTarget(level.copy(), hover, np.array([0.0, 0.0, 0.3])), None,
        AttitudeTarget(None, hover, np.array([0.1, 0.0, 0.0])), None,
        AttitudeTarget(level.copy(), hover, np.array([0.0, 0.0, -0.0])),
        AttitudeTarget(level.copy(), hover), None,
    ]
    target = held
    changed_in_place = False
    for step in steps:
        if step is not None:
            target = step
            ap.offboard_attitude(target)
        elif not changed_in_place and target is held:  # the target's q changed in place
            held.q_wxyz[:] = tilted
            changed_in_place = True
        ap.tick()
        assert ap.mode == FlightMode.OFFBOARD and ap.armed
        assert ap._setpoint_buf.tobytes() == _expected(ap, target), (step, target)
    assert changed_in_place
