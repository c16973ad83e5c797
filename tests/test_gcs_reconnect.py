"""The ground station's link and state survive a vehicle restart (SITL killed, restarted).

Over both a UDP listener (the GCS's default) and a TCP client (which must reopen).
"""

from __future__ import annotations

import time

import pytest

from gcs.link import Link
from gcs.vehicle_state import VehicleState
from missions.frames import DEFAULT_ORIGIN
from missions.wire.urls import parse_url
from tests.sitl_process import SitlProcess, free_instance


def wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["udp", "tcp"])
def test_gcs_survives_a_vehicle_restart(kind: str) -> None:
    instance = free_instance()
    sitl = SitlProcess(instance, ["--speedup", "2"]).start()
    ports = sitl.ports
    url = f"udpin://127.0.0.1:{ports.gcs_remote}" if kind == "udp" else \
        f"tcp://127.0.0.1:{ports.tcp}"
    state = VehicleState(DEFAULT_ORIGIN)
    link = Link(parse_url(url))
    link.subscribe(state.handle)
    link.start()
    second = None
    try:
        wait(lambda: state.snapshot().sim_s is not None and
             state.snapshot().sim_s > 6.0, 30, "telemetry")  # > the 2 s restart rule
        sitl.stop()
        time.sleep(1.5)
        second = SitlProcess(instance, ["--speedup", "2"]).start()
        wait(lambda: state.snapshot().restarts == 1, 40, "the restart to be seen")
        wait(lambda: (state.snapshot().heartbeat_age_s or 99.0) < 2.0, 20, "heartbeats again")
        assert link.status.state == "open"
    finally:
        link.stop()
        sitl.stop()
        if second is not None:
            second.stop()
