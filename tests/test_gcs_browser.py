"""The ground station in a real browser (Debian's chromium, headless, software WebGL)
against a live SITL, a GCS process and the companion, all on free loopback ports.

Flow: open the page; upload a bad .plan (refused in the page, nothing sent), then the
Scenario 2 .plan through the file input; press "Upload to vehicle"; a second MAVLink
peer on the SITL's TCP port checks that the vehicle holds exactly that mission; start
the companion; press Arm (confirm) and Start inspection; watch the trail grow through
the page's status table; a second tab sees the same state; download the mission back.
Screenshots go to test-artifacts/.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from missions.mission_io import load_mission
from missions.scenarios import scenario_path
from tests.mavlink_peer import MavPeer, item_fields
from tests.sitl_process import REPO, stop_process, wait_until

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = REPO / "test-artifacts"
VIEWPORT = {"width": 1280, "height": 800}  # software WebGL: fewer pixels, faster page
TRAIL_GROWS_WITHIN_SIM_S = 5.0
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's /usr/bin/chromium"),
]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Process:
    """A child process whose output is kept (and drained, so it never blocks)."""

    def __init__(self, *args: str) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.lines: list[str] = []
        self._seen = threading.Condition()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._seen:
                self.lines.append(line.rstrip())
                self._seen.notify_all()

    def wait_line(self, pattern: str, timeout_s: float = 30.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        with self._seen:
            while True:
                for line in self.lines:
                    if m := re.search(pattern, line):
                        return m
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise AssertionError(f"no {pattern!r} in output:\n" + "\n".join(self.lines))
                self._seen.wait(0.2)

    def stop(self) -> None:
        stop_process(self.proc)


@pytest.fixture
def processes() -> Iterator[list[Process]]:
    started: list[Process] = []
    yield started
    for p in reversed(started):
        p.stop()


def status_value(page, row: str) -> str:
    """Text of a row of the page's Vehicle status table ("" while it is not shown)."""
    text = page.inner_text("body", timeout=30000)  # two software-WebGL pages on 2 cores
    m = re.search(rf"^{row}\t(.*?)(?=\n[^\n\t]+\t|\Z)", text, re.MULTILINE | re.DOTALL)
    return m.group(1) if m else ""


def trail_points(page) -> int:
    m = re.match(r"(\d+) points", status_value(page, "Trail"))
    return int(m.group(1)) if m else -1


def close_notices(page) -> None:
    """Close the expected "software WebGL" notice, so that screenshots show the scene."""
    for button in page.locator(".mantine-Notification-closeButton").all():
        button.dispatch_event("click")


def as_float32(fields: tuple) -> tuple:
    """Fields as MAVLink carries them: floats in single precision."""
    return tuple(float(np.float32(v)) if isinstance(v, float) else v for v in fields)


def press(page, locator, timeout_s: float = 30.0) -> None:
    """Click with the mouse where the element is. Playwright's own click waits for
    animation frames, which software WebGL makes very slow."""
    locator.wait_for(timeout=timeout_s * 1000)
    locator.scroll_into_view_if_needed(timeout=timeout_s * 1000)  # a long tab scrolls
    box = locator.bounding_box(timeout=timeout_s * 1000)
    assert box is not None
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def button(page, name: str):
    return page.get_by_role("button", name=name, exact=True)


def open_file(page, path: Path) -> None:
    with page.expect_file_chooser(timeout=60000) as chooser:
        press(page, button(page, "Open .plan / .waypoints file"))
    chooser.value.set_files(str(path))


# Real time, two software-WebGL pages, and on a clean clone the vision's first compile
# (vision_compiled): more than the suite's default 300 s on a slow 2-core machine.
@pytest.mark.timeout(600)
def test_operator_flies_scenario2_from_the_page(start_sitl, processes, tmp_path,
                                                vision_compiled) -> None:
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    # Real time: the page, the vision and the SITL share two cores in CI, and at 2x a
    # starved companion trips the offboard failsafe. COM_DISARM_PRFLT 60 s: on a loaded
    # machine the operator's clicks from Arm to Start took 8 s, and PX4's 10 s preflight
    # auto-disarm then disarmed the vehicle as the companion took off (not completed).
    sitl = start_sitl("--world", "scenario2", "--param", "COM_DISARM_PRFLT=60")
    ports = sitl.ports
    gcs = Process("-m", "gcs", "--instance", str(sitl.instance), "--world", "scenario2",
                  "--port", str(free_tcp_port()))
    processes.append(gcs)
    url = gcs.wait_line(r"gcs: open (http://127\.0\.0\.1:\d+)").group(1)
    plan = scenario_path("scenario2")
    expected = load_mission(plan).to_wire()
    bad = tmp_path / "broken.plan"
    doc = json.loads(plan.read_text())
    doc["mission"]["version"] = 3
    bad.write_text(json.dumps(doc))

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=BROWSER_ARGS)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(url)
        wait_until("the vehicle link", lambda: "connected" in status_value(page, "Link"),
                   timeout_s=30, poll_s=0.5)
        close_notices(page)

        press(page, page.get_by_role("tab", name="Mission"))
        open_file(page, bad)
        page.get_by_text(re.compile(r"Refused broken\.plan: .*mission\.version")).wait_for(
            timeout=15000)
        press(page, button(page, "Upload to vehicle"))
        page.get_by_text("Nothing to upload").wait_for(timeout=10000)
        with MavPeer.tcp(ports.tcp) as peer:
            assert peer.download_mission() == []  # nothing reached the vehicle

        open_file(page, plan)
        page.get_by_text("Loaded scenario2.plan: 6 items.").wait_for(timeout=15000)
        press(page, button(page, "Upload to vehicle"))
        page.get_by_text(re.compile("Upload done: vehicle answered MAV_MISSION_ACCEPTED")
                         ).wait_for(timeout=20000)
        with MavPeer.tcp(ports.tcp) as peer:
            held = peer.download_mission()
        assert [item_fields(m) for m in held] == [as_float32(item_fields(w)) for w in expected]
        page.screenshot(path=str(ARTIFACTS / "gcs_mission_uploaded.png"))
        press(page, page.get_by_role("tab", name="Flight"))

        companion = Process("-W", "ignore::RuntimeWarning", "-m", "companion", "--connect",
                            f"udpin://127.0.0.1:{ports.offboard_remote}", "--arm",
                            "--camera", str(ports.camera),
                            "--annotated", str(ports.annotated_camera),
                            "--runs", str(tmp_path / "runs"))
        processes.append(companion)
        wait_until("the companion to be ready",
                   lambda: "waiting for start" in status_value(page, "Companion"),
                   timeout_s=60, poll_s=0.5)
        press(page, button(page, "Arm"))
        press(page, button(page, "Yes, arm"))
        page.get_by_text(re.compile(r"Arm: MAV_RESULT_ACCEPTED")).wait_for(timeout=15000)
        press(page, button(page, "Start inspection"))
        page.get_by_text("Start inspection: MAV_RESULT_ACCEPTED").wait_for(timeout=15000)

        # 13 s of flight to the leg since the take-off ramp and the slanted climb from the
        # pad beside the line (8 s before): 60 s of wall time ran out once on a loaded run
        wait_until("the inspection leg", lambda: "inspect" in status_value(page, "Companion")
                   and trail_points(page) > 20, timeout_s=120, poll_s=0.2)
        first = trail_points(page)
        with MavPeer.tcp(ports.tcp) as peer:  # the trail grows while flying: on the
            t0 = peer.sim_time_s()  # vehicle's clock, which a loaded machine slows down
            while trail_points(page) <= first:
                assert peer.sim_time_s() < t0 + TRAIL_GROWS_WITHIN_SIM_S, \
                    f"the trail stayed at {first} points for {TRAIL_GROWS_WITHIN_SIM_S} s"
        close_notices(page)
        page.screenshot(path=str(ARTIFACTS / "gcs_scenario2_inspect.png"))

        # the companion's vision finds the object on the line: a labelled marker
        page.get_by_text(re.compile(r"obj\d+.*on line")).first.wait_for(timeout=60000)
        close_notices(page)
        page.screenshot(path=str(ARTIFACTS / "gcs_scenario2_detection.png"))

        wait_until("touchdown", lambda: "landed" in status_value(page, "Companion"),
                   timeout_s=150, poll_s=0.5)
        landed_trail = trail_points(page)
        assert landed_trail > 100
        page.screenshot(path=str(ARTIFACTS / "gcs_scenario2_landed.png"))

        # A second tab (its own browser context) sees the same state, and the first,
        # opened again afterwards, still does. (The first page is parked meanwhile: two
        # software-WebGL scenes at once starve a 2-core machine.)
        mode = status_value(page, "Mode")
        page.goto("about:blank")
        other = browser.new_context(viewport=VIEWPORT).new_page()
        other.goto(url)
        other.locator("td", has_text=re.compile("^Trail$")).wait_for(timeout=60000)
        assert trail_points(other) == landed_trail and status_value(other, "Mode") == mode
        other.close()
        page.goto(url)
        page.locator("td", has_text=re.compile("^Trail$")).wait_for(timeout=60000)
        assert trail_points(page) == landed_trail and status_value(page, "Mode") == mode

        press(page, page.get_by_role("tab", name="Mission"))
        press(page, button(page, "Download from vehicle"))
        page.get_by_text(re.compile(r"Download done: MAV_MISSION_ACCEPTED, 6 items")).wait_for(
            timeout=20000)
        browser.close()


CORRIDOR_PLAN = REPO / "tests" / "data" / "peer_missions" / "constructed" / "corridor_scan.plan"


@pytest.mark.timeout(300)
def test_page_shows_and_edits_a_corridor_scan(processes) -> None:
    """A QGC corridor-scan plan opened in the page: its corridor is drawn and described,
    its width edited (waypoints regenerated), then "Plan along this line" over the
    Scenario 2 conductor. No vehicle is needed for planning."""
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    gcs = Process("-m", "gcs", "--instance", "0", "--world", "scenario2", "--camera", "off",
                  "--connect", f"udpin://127.0.0.1:{free_udp_port()}",
                  "--port", str(free_tcp_port()))
    processes.append(gcs)
    url = gcs.wait_line(r"gcs: open (http://127\.0\.0\.1:\d+)").group(1)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=BROWSER_ARGS)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(url)
        press(page, page.get_by_role("tab", name="Mission"))
        open_file(page, CORRIDOR_PLAN)
        page.get_by_text("Loaded corridor_scan.plan: 8 items.").wait_for(timeout=30000)
        page.get_by_text(re.compile(r"Corridor scan 0: width 10 m, 3 vertices, 5 items")
                         ).wait_for(timeout=30000)
        close_notices(page)
        page.screenshot(path=str(ARTIFACTS / "gcs_corridor_loaded.png"))
        width = page.get_by_label("Corridor width (m)")
        width.fill("45")
        width.press("Enter")
        press(page, button(page, "Apply width"))
        page.get_by_text(re.compile(r"Corridor 0: width 45 m, 3 vertices, 15 items "
                                    "regenerated")).wait_for(timeout=30000)
        press(page, button(page, "Plan along this line"))
        page.get_by_text("Planned a corridor scan along the conductor: 7 items."
                         ).wait_for(timeout=30000)
        page.get_by_text(re.compile(r"Corridor scan 0: width 0 m, 2 vertices, 4 items")
                         ).wait_for(timeout=30000)
        close_notices(page)
        page.screenshot(path=str(ARTIFACTS / "gcs_corridor_planned.png"))
        browser.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
