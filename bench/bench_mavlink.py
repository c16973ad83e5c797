"""MAVLink answer latency of the SITL, on the wall clock (ms): COMMAND_LONG -> COMMAND_ACK.

The tests check that every command is acknowledged within PX4's 0.5 s on the vehicle's
own clock (tests/test_mavlink_protocol.py); how fast that is on the wall clock depends
on the machine, so it is a figure here. A SITL at --speedup 1 on a free instance, a GCS
peer on its UDP port; each command that leaves a vehicle on the ground unchanged is sent
``--runs`` times. Baseline in the same run: the TIMESYNC round trip (the cheapest answer
the SITL gives). Target: the median ACK well under PX4's 500 ms deadline.

The camera stream's figure (``--camera``) was a test's too (tests/test_camera_stream.py
then asserted 25 of 30 frames in a 3 s wall window; it now waits for each frame): the
SITL's FrameStreamer renders Scenario 2 at 30 fps of wall time into a FrameReceiver on
loopback, the receiver polled at 1 kHz as the companion does. Figures: frames that
arrived of those sent, the newest frame's age when polled, render + send time per frame.
Target: every frame arrives on loopback.

    .venv/bin/python -m bench.bench_mavlink [--runs 20] [--camera SECONDS]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from tests.mavlink_peer import MavPeer, gcs_peer
from tests.sitl_process import SitlProcess, free_instance

M = mavlink2
DEADLINE_MS = 500.0  # PX4's command answer deadline (MAVSDK retries after it)

COMMANDS = {
    "REQUEST_MESSAGE(AUTOPILOT_VERSION)": (M.MAV_CMD_REQUEST_MESSAGE,
                                           (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
    "GET_HOME_POSITION": (M.MAV_CMD_GET_HOME_POSITION, ()),
    "GET_MESSAGE_INTERVAL(ATTITUDE)": (M.MAV_CMD_GET_MESSAGE_INTERVAL,
                                       (M.MAVLINK_MSG_ID_ATTITUDE,)),
    "DO_SET_MODE(HOLD)": (M.MAV_CMD_DO_SET_MODE, (1, 4, 3)),
    "USER_1 (unsupported)": (M.MAV_CMD_USER_1, ()),
}


def round_trip_ms(peer: MavPeer, send: Callable[[], None], kind: str,
                  where: Callable[[mavlink2.MAVLink_message], bool]) -> float:
    since = peer.mark()
    sent = time.monotonic()
    send()
    _, entry = peer.wait_entry(kind, since=since, where=where)
    return (entry.wall_s - sent) * 1e3


def camera_stream(seconds: float) -> None:
    """The camera stream at 30 fps of wall time on loopback (module docstring)."""
    import math

    import numpy as np

    from missions.camera_stream import FrameReceiver
    from missions.frames import quat_from_euler
    from missions.world import load_world, world_path
    from sitl.frame_streamer import FrameStreamer
    from sitl.render import Renderer

    q = quat_from_euler(0.0, 0.0, math.pi / 2)
    send_ms: list[float] = []
    seen: set[int] = set()
    with FrameReceiver(0, decode=True) as rx:
        streamer = FrameStreamer(Renderer(load_world(world_path("scenario2"))), port=rx.port,
                                 fps=30.0)
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < seconds:
            before = time.monotonic()
            if streamer.maybe_send(t, np.array([1.2, 0.2 + 0.1 * t, 1.5]), q):
                send_ms.append((time.monotonic() - before) * 1e3)
            frame = rx.poll()
            if frame is not None:
                seen.add(frame.frame_id)
            time.sleep(0.001)
        deadline = time.monotonic() + 1.0  # the last frames in flight
        while time.monotonic() < deadline:
            frame = rx.poll()
            if frame is not None:
                seen.add(frame.frame_id)
            time.sleep(0.001)
        stats, sent = rx.stats, streamer.stats.frames_sent
        streamer.close()
    print(f"\ncamera stream, {seconds:g} s at 30 fps of wall time on loopback\n")
    print("| frames sent | complete at the receiver | newest polled | render + send "
          "median ms | max ms |")
    print("| --- | --- | --- | --- | --- |")
    print(f"| {sent} | {stats.frames} | {len(seen)} | {statistics.median(send_ms):.1f} | "
          f"{max(send_ms):.1f} |")
    print(f"\n{'every frame arrived' if stats.frames == sent else 'FRAMES LOST'} "
          f"({stats.frames} of {sent}; poll() returns the newest, so a slow poller sees "
          f"{len(seen)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--camera", type=float, default=3.0, metavar="SECONDS",
                        help="camera stream figure over this many seconds (0: none)")
    args = parser.parse_args()
    sitl = SitlProcess(free_instance(), ["--speedup", "1"]).start()
    try:
        with gcs_peer(sitl.ports) as gcs:
            rows: dict[str, list[float]] = {"TIMESYNC (baseline)": []}
            for _ in range(args.runs):
                rows["TIMESYNC (baseline)"].append(round_trip_ms(
                    gcs, lambda: gcs.send(M.MAVLink_timesync_message(0, 42)), "TIMESYNC",
                    lambda m: gcs.from_autopilot(m) and m.ts1 == 42))
                for name, (command, params) in COMMANDS.items():
                    rows.setdefault(name, []).append(round_trip_ms(
                        gcs, lambda c=command, p=params: gcs.command_long(c, *p),
                        "COMMAND_ACK", lambda m, c=command: m.command == c))
    finally:
        sitl.stop()
    baseline = statistics.median(rows["TIMESYNC (baseline)"])
    print(f"SITL answer latency, wall clock, {args.runs} runs each (target: median "
          f"< {DEADLINE_MS:g} ms)\n")
    print("| request | median ms | max ms | x baseline |")
    print("| --- | --- | --- | --- |")
    worst = 0.0
    for name, samples in rows.items():
        median = statistics.median(samples)
        worst = max(worst, median)
        print(f"| {name} | {median:.1f} | {max(samples):.1f} | {median / baseline:.1f} |")
    print(f"\nworst median {worst:.1f} ms: {'within' if worst < DEADLINE_MS else 'OVER'} "
          f"the {DEADLINE_MS:g} ms deadline")
    if args.camera > 0:
        camera_stream(args.camera)


if __name__ == "__main__":
    main()
