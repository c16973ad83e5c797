"""The ground station's web page against foreign pages and hostile uploads.

Real viser servers on loopback and real websocket clients (the ``websockets`` library,
as a browser would speak: viser's subprotocol, msgpack messages, an Origin header):
one in-process server with ``gcs.web_guard.WebGuard`` (so that the test sees viser's
upload buffers), and the ``python -m gcs`` process itself.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import replace

import msgspec.msgpack
import pytest
import viser
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from gcs.mission_client import MissionClient, UploadEnvelope
from gcs.web_guard import VISER_CHUNK_BYTES, WebGuard
from missions.mission import MissionError
from missions.plan_file import load_plan
from missions.scenarios import scenario_path
from tests.sitl_process import REPO, free_instance, stop_process, wait_until

SUBPROTOCOL = f"viser-v{viser.__version__}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wire(message: _messages.Message) -> bytes:
    return msgspec.msgpack.encode(message.as_serializable_dict())


class Page:
    """A websocket client as viser's page, from ``origin``."""

    def __init__(self, port: int, origin: str | None) -> None:
        self.ws = connect(f"ws://127.0.0.1:{port}", origin=origin,  # type: ignore[arg-type]
                          subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=10)
        # viser counts a page as connected from its first camera report, as a browser's
        self.send(_messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 5.0), fov=1.0, near=0.01,
            far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0)))

    def send(self, message: _messages.Message) -> None:
        with contextlib.suppress(ConnectionClosed):  # a refused page keeps trying
            self.ws.send(_wire(message))

    def closed_with(self, timeout_s: float = 10.0) -> int | None:
        """The close code once the server closes (None if it stays open timeout_s)."""
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline:
                self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
        except TimeoutError:
            return None
        except ConnectionClosed as exc:
            return exc.rcvd.code if exc.rcvd else None
        return None

    def close(self) -> None:
        self.ws.close()


@pytest.fixture
def guarded():
    port = _free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    guard = WebGuard(server)
    clicks: list[int] = []
    uploads: list[bytes] = []
    arm = server.gui.add_button("Arm")
    arm.on_click(lambda event: clicks.append(event.client_id))
    plan = server.gui.add_upload_button("Plan")
    plan.on_upload(lambda _event: uploads.append(plan.value.content))
    yield server, guard, port, arm, plan, clicks, uploads
    server.stop()


def _start(plan: viser.GuiUploadButtonHandle, size: int, parts: int) -> _messages.Message:
    return _messages.FileTransferStartUpload(
        source_component_uuid=plan._impl.uuid, transfer_uuid=str(uuid.uuid4()),
        filename="mission.plan", mime_type="application/json", part_count=parts,
        size_bytes=size)


def _part(plan: viser.GuiUploadButtonHandle, transfer: str, index: int,
          content: bytes) -> _messages.Message:
    return _messages.FileTransferPart(source_component_uuid=plan._impl.uuid,
                                      transfer_uuid=transfer, part_index=index,
                                      content=content)


def test_a_foreign_page_is_closed_before_any_of_its_messages_act(guarded):
    _server, guard, port, arm, plan, clicks, uploads = guarded
    foreign = Page(port, "http://attacker.example")
    foreign.send(_messages.GuiUpdateMessage(arm._impl.uuid, {"value": True}))  # "Arm"
    start = _start(plan, 5, 1)
    foreign.send(start)
    foreign.send(_part(plan, start.transfer_uuid, 0, b"hello"))
    assert foreign.closed_with() == 1008
    for origin in ("null", f"http://127.0.0.1:{port + 1}", f"http://evil.127.0.0.1:{port}"):
        page = Page(port, origin)
        assert page.closed_with() == 1008, origin
    own = Page(port, f"http://127.0.0.1:{port}")  # the page the GCS prints
    own.send(_messages.GuiUpdateMessage(arm._impl.uuid, {"value": True}))
    wait_until("the click of the GCS's own page", lambda: len(clicks) == 1, timeout_s=10)
    assert own.closed_with(timeout_s=0.5) is None  # stays open
    own.close()
    assert clicks and not uploads
    assert guard.refused["foreign origin"] == 4


def test_uploads_are_bounded_in_size_parts_and_unfinished_transfers(guarded):
    server, guard, port, _arm, plan, _clicks, uploads = guarded
    states = server.gui._current_file_upload_states
    page = Page(port, f"http://localhost:{port}")
    # declared absurd: refused at the start, its parts never buffered
    huge = _start(plan, 10**10, 20_000)
    page.send(huge)
    chunk = bytes(VISER_CHUNK_BYTES)
    for i in range(40):  # 20 MB that viser alone would keep
        page.send(_part(plan, huge.transfer_uuid, i, chunk))
    # lying about its size: the part beyond the declared bytes aborts the transfer
    liar = _start(plan, 10, 1)
    page.send(liar)
    page.send(_part(plan, liar.transfer_uuid, 0, chunk))
    # one unfinished transfer per page: a second is refused while the first is open
    first = _start(plan, VISER_CHUNK_BYTES + 1, 2)
    second = _start(plan, 3, 1)
    page.send(first)
    page.send(second)
    page.send(_part(plan, second.transfer_uuid, 0, b"abc"))
    wait_until("the refusals", lambda: sum(guard.refused.values()) >= 3, timeout_s=10)
    assert set(states) <= {first.transfer_uuid}
    assert sum(len(p) for s in states.values() for p in s["parts"].values()) == 0
    # a real file of two parts still arrives whole
    page.send(_part(plan, first.transfer_uuid, 0, chunk))
    page.send(_part(plan, first.transfer_uuid, 1, b"x"))
    wait_until("the upload", lambda: len(uploads) == 1, timeout_s=10)
    assert uploads == [chunk + b"x"] and not states
    page.close()
    assert guard.refused == {"upload: 10000000000 bytes > 1000000": 1,
                             "upload: parts beyond the declared size": 1,
                             "upload: too many unfinished uploads": 1}


def test_a_plan_is_held_to_fixed_limits_not_its_own():
    mission = load_plan(scenario_path("scenario1"))
    UploadEnvelope().check(mission)  # the bundled plans fit
    # the file may claim any limit for itself: 100 m/s does not let 3 m/s through
    claims = {**mission.extra, "powerline": {"axis_speed_limit_m_s": [100.0, 100.0, 100.0]}}
    sent: list[object] = []
    client = MissionClient(lambda m: sent.append(m) or True)
    waypoint = mission.items[2]
    for bad, field in (
            (replace(mission, items=[mission.items[0], replace(mission.items[1], param2=3.0),
                                     *mission.items[2:]], extra=claims), "param2"),
            (replace(mission, items=[*mission.items[:2], replace(waypoint, x=waypoint.x + 0.01),
                                     *mission.items[3:]]), "x"),  # 1.1 km north
            (replace(mission, items=[*mission.items[:2], replace(waypoint, z=1e30),
                                     *mission.items[3:]]), "z")):
        with pytest.raises(MissionError) as err:
            client.upload(bad)
        assert err.value.field == field
    assert not sent


def test_the_gcs_process_refuses_foreign_origins(tmp_path):
    port = _free_port()
    # its MAVLink listener on a free instance's GCS port (free_instance: worker-safe)
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "--instance", str(free_instance()),
                             "--port", str(port), "--camera", "off"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        wait_until("the GCS page", lambda: any("open http" in line for line in lines),
                   timeout_s=60)
        assert Page(port, "http://attacker.example").closed_with() == 1008
        own = Page(port, f"http://127.0.0.1:{port}")
        assert own.closed_with(timeout_s=1.0) is None
        own.close()
    finally:
        stop_process(proc)
    assert any("refused" in line for line in lines)


def test_a_stray_or_unsigned_datagram_does_not_take_the_gcs_udp_link():
    """The GCS listens on UDP and answers its sender: only after a verified message."""
    import os

    from pymavlink.dialects.v20 import common as mavlink2

    from gcs.link import Link
    from missions.signing import SigningState
    from missions.wire.urls import parse_url

    key = os.urandom(32)
    port = _free_udp_port()
    link = Link(parse_url(f"udpin://127.0.0.1:{port}"), signing=SigningState(key)).start()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for sock in (vehicle, attacker):
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
    try:
        codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        SigningState(key).install(codec, link_id=0)
        beat = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)

        def heard() -> bool:  # the link binds its port in its own thread: say it again
            vehicle.sendto(beat.pack(codec), ("127.0.0.1", port))
            return link.status.received >= 1
        wait_until("the vehicle heard", heard, timeout_s=10)
        unsigned = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(
            mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
        for data in (b"\xfd garbage", unsigned):
            attacker.sendto(data, ("127.0.0.1", port))
        wait_until("the attacker's datagrams read", lambda: link.unsigned >= 1, timeout_s=10)
        for sock in (vehicle, attacker):  # drain the GCS's own heartbeats so far
            with contextlib.suppress(TimeoutError):
                while sock.recv(65535):
                    pass
        assert link.send(mavlink2.MAVLink_command_long_message(
            1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
        vehicle.settimeout(5.0)
        assert vehicle.recv(65535)  # the command went to the vehicle
        with pytest.raises(TimeoutError):
            attacker.recv(65535)
    finally:
        link.stop()
        vehicle.close()
        attacker.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
