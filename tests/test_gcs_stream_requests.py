"""The ground station asks an autopilot for what it shows but the autopilot does not
stream (ArduCopter: EXTENDED_SYS_STATE, the landed state), and stops once it arrives."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from gcs.stream_requests import StreamRequests

M = mavlink2


def from_system(msg: mavlink2.MAVLink_message, system: int, component: int):
    """The message as it arrives from (system, component): packed and parsed back."""
    data = msg.pack(M.MAVLink(None, srcSystem=system, srcComponent=component))
    return M.MAVLink(None).parse_buffer(data)[0]


def _heartbeat(autopilot: int, mav_type: int = M.MAV_TYPE_QUADROTOR):
    return M.MAVLink_heartbeat_message(mav_type, autopilot, 0, 0, M.MAV_STATE_STANDBY, 3)


def _interval_requests(sent) -> list[tuple[int, int, float, float]]:
    return [(m.target_system, m.target_component, m.param1, m.param2) for m in sent
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]


def test_an_autopilot_without_the_landed_state_is_asked_for_it_until_it_comes() -> None:
    now = [0.0]
    sent: list = []
    streams = StreamRequests(lambda m: sent.append(m) or True, clock=lambda: now[0])
    streams.handle(from_system(_heartbeat(M.MAV_AUTOPILOT_INVALID, M.MAV_TYPE_GCS), 255, 190))
    streams.handle(from_system(_heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA), 1, 1))
    for t in (1.0, 2.9):  # within the grace period: nothing asked
        now[0] = t
        streams.tick()
    assert sent == []
    now[0] = 3.1
    streams.tick()
    assert _interval_requests(sent) == [(1, 1, float(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
                                         1e6)]
    now[0] = 6.2
    streams.tick()  # not there yet: asked again
    assert len(_interval_requests(sent)) == 2
    streams.handle(from_system(M.MAVLink_extended_sys_state_message(
        0, M.MAV_LANDED_STATE_ON_GROUND), 1, 1))
    for t in (9.3, 12.4, 30.0):
        now[0] = t
        streams.tick()
    assert len(_interval_requests(sent)) == 2


def test_an_autopilot_that_streams_it_is_never_asked_and_a_silent_one_only_so_often() -> None:
    now = [0.0]
    sent: list = []
    streams = StreamRequests(lambda m: sent.append(m) or True, clock=lambda: now[0])
    streams.handle(from_system(_heartbeat(M.MAV_AUTOPILOT_PX4), 1, 1))
    streams.handle(from_system(M.MAVLink_extended_sys_state_message(
        0, M.MAV_LANDED_STATE_ON_GROUND), 1, 1))
    now[0] = 100.0
    streams.tick()
    assert sent == []
    silent = StreamRequests(lambda m: sent.append(m) or True, clock=lambda: now[0])
    silent.handle(from_system(_heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA), 1, 1))
    for i in range(100):
        now[0] = 100.0 + i
        silent.tick()
    assert len(_interval_requests(sent)) == silent.tries
