"""The namespace the real autopilots run in: only its own loopback, invisible from the host."""

from __future__ import annotations

import socket
import subprocess


def _udp_ports(argv: list[str]) -> str:
    return subprocess.run([*argv, "ss", "-Hunl"], capture_output=True, text=True,
                          check=True).stdout


def test_a_socket_on_all_interfaces_stays_inside(netns) -> None:
    sock = netns.run_inside(lambda: socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
    with sock:
        sock.bind(("0.0.0.0", 0))  # what PX4 and ArduPilot do
        port = sock.getsockname()[1]
        inside = _udp_ports(netns.command([]))
        outside = _udp_ports([])
        assert f":{port} " in inside
        assert f":{port} " not in outside
    links = subprocess.run(netns.command(["ip", "-o", "link"]), capture_output=True,
                           text=True, check=True).stdout.splitlines()
    assert len(links) == 1 and ": lo:" in links[0] and "UP" in links[0]
