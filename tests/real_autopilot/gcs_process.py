"""``python -m gcs`` beside a real autopilot, its page read as a browser reads it.

The ground station process connects to one of the autopilot's links (PX4: a MAVLink
instance of its own, started by ``px4-mavlink``; ArduCopter: a serial port or a MAVProxy
output), inside the test's network namespace. A websocket client speaks viser's protocol
to its page (the subprotocol, a camera report, zstd-compressed msgpack batches) and keeps
every version of the status table (``gcs.panels.status_markdown``): what an operator saw,
in order. ``figures()`` sums it up: the link, the modes, armed, the landed states and the
companion's phases.
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec.msgpack
import viser
import zstandard
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.real_autopilot.autopilots import _stop_group
from tests.real_autopilot.netns import NetNamespace

REPO = Path(__file__).resolve().parents[2]
STATUS_HEADER = "| | |\n|---|---|\n| Link |"  # gcs.panels.status_markdown's table
_ROW = re.compile(r"^\| (?P<key>[^|]+?) \| (?P<value>.*) \|$")
_PHASE = re.compile(r"phase \*\*(?P<phase>[^*]+)\*\*")


def status_rows(markdown: str) -> dict[str, str]:
    """The status table's rows, key -> value (markdown as sent)."""
    rows = {}
    for line in markdown.splitlines():
        match = _ROW.match(line)
        if match and match["key"].strip():
            rows[match["key"].strip()] = match["value"].strip()
    return rows


def _decode_batch(raw: bytes) -> list[dict]:
    """viser's wire format: [8 B inner size][8 B compressed size][zstd msgpack][buffers]."""
    inner_size = int.from_bytes(raw[:8], "little")
    compressed_size = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + compressed_size],
                                                    max_output_size=inner_size)
    batch = msgspec.msgpack.decode(inner)
    return [m for m in batch.get("messages", ()) if isinstance(m, dict)]


class StatusPage:
    """A websocket client on the GCS's page that records the status table's versions."""

    def __init__(self, port: int) -> None:
        origin = f"http://127.0.0.1:{port}"  # the page's own origin (gcs.web_guard)
        self._ws: ClientConnection = connect(
            f"ws://127.0.0.1:{port}", origin=origin,  # type: ignore[arg-type]
            subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10)
        # viser counts a page as connected from its first camera report, as a browser's
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 5.0), fov=1.0, near=0.01,
            far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0))
        self._ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        self.versions: list[tuple[float, dict[str, str]]] = []  # (monotonic s, rows)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, name="gcs-page", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while True:
                for message in _decode_batch(self._ws.recv()):
                    self._take(message)
        except (ConnectionClosed, OSError):
            return

    def _take(self, message: dict) -> None:
        # The status table is known by its content: it is created as "Starting...".
        if message.get("type") == "GuiMarkdownMessage":
            markdown = message.get("props", {}).get("_markdown")
        elif message.get("type") == "GuiUpdateMessage":
            markdown = message.get("updates", {}).get("_markdown")
        else:
            return
        if isinstance(markdown, str) and markdown.startswith(STATUS_HEADER):
            with self._lock:
                self.versions.append((time.monotonic(), status_rows(markdown)))

    def latest(self) -> dict[str, str]:
        with self._lock:
            return dict(self.versions[-1][1]) if self.versions else {}

    def figures(self) -> dict:
        """What the page showed, summed up (values as the page words them)."""
        with self._lock:
            views = [rows for _, rows in self.versions]
        heard = [v for v in views if not v.get("Link", "").startswith("**waiting")]
        phases = [m["phase"] for v in heard if (m := _PHASE.search(v.get("Companion", "")))]
        last = views[-1] if views else {}
        final_phase = _PHASE.search(last.get("Companion", ""))
        return {
            "versions": len(views),
            "after_first_heartbeat": len(heard),
            "connected": sum(v.get("Link", "").startswith("**connected**") for v in heard),
            "modes": sorted({v.get("Mode", "").strip("*") for v in heard}),
            "armed_seen": any(v.get("Armed") == "**ARMED**" for v in heard),
            "landed": list(dict.fromkeys(v.get("Landed", "?") for v in heard)),
            "phases": list(dict.fromkeys(phases)),
            "final": {"mode": last.get("Mode", "").strip("*"), "armed": last.get("Armed"),
                      "landed": last.get("Landed"),
                      "phase": final_phase["phase"] if final_phase else None},
        }

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=5)


def _free_port(netns: NetNamespace) -> int:
    def pick() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]
    return netns.run_inside(pick)


class GcsProcess:
    """``python -m gcs --connect URL`` inside ``netns``, with its page read."""

    def __init__(self, netns: NetNamespace, workdir: Path, *, connect: str,
                 timeout_s: float = 30.0) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.web_port = _free_port(netns)
        self.log_path = workdir / "gcs.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        self.argv = [sys.executable, "-m", "gcs", "--connect", connect,
                     "--port", str(self.web_port), "--camera", "off"]
        self.process = netns.popen(self.argv, cwd=REPO, stdin=subprocess.DEVNULL,
                                   stdout=self._log, stderr=subprocess.STDOUT,
                                   start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.page = netns.run_inside(lambda: StatusPage(self.web_port))
                break
            except OSError:
                if self.process.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    raise AssertionError("the GCS page never opened:\n" + self.log_text()) \
                        from None
                time.sleep(0.3)

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")[-3000:]

    def stop(self) -> None:
        page = getattr(self, "page", None)
        if page is not None:
            page.close()
        _stop_group(self.process)
        self._log.close()


def check_gcs_page(figures: dict, *, offboard_mode: str, completed: bool) -> None:
    """The station's page beside a real autopilot shows what tests/test_gcs*.py check
    against our SITL: the link up throughout, the offboard mode, armed, in the air and on
    the ground, the companion's phases; of a completed flight also its inspection and at
    the end: landed, disarmed, on the ground."""
    context = str(figures)
    assert figures["after_first_heartbeat"] > 0, context
    # one version may be drawn between two heartbeats of a loaded machine
    assert figures["connected"] >= figures["after_first_heartbeat"] - 2, context
    assert offboard_mode in figures["modes"] and figures["armed_seen"], context
    assert {"in air", "on ground"} <= set(figures["landed"]), context
    assert any(p != "(none yet)" for p in figures["phases"]), context
    if completed:
        assert {"inspect", "landed"} <= set(figures["phases"]), context
        final = figures["final"]
        assert final["phase"] == "landed" and final["armed"] == "disarmed", context
        assert final["landed"] == "on ground", context
