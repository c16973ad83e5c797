"""MAVProxy (1.8.75, ardupilotmega dialect) against the SITL's TCP server, headless.

MAVProxy runs as a subprocess in its ordinary interactive mode, driven through stdin
(its prompt reads lines with input(), which works on a pipe; no wx, no console, no
map), with --state-basedir in a temporary directory and no --out. What the vehicle
holds is checked independently, with pymavlink on the GCS UDP port.

Two MAVProxy/pymavlink quirks with PX4 shape the commands used here:
- ``param fetch`` first tries ArduPilot's MAVLink-FTP parameter file, which PX4 (and
  this SITL) do not serve; ``set param_ftp 0`` makes it use PARAM_REQUEST_LIST at
  once instead of after the FTP timeout.
- ``mode LOITER`` (any PX4 mode by name) fails inside MAVProxy before anything is sent:
  pymavlink's px4_map gives a (base_mode, main, sub) tuple that ``set_mode_px4``
  passes on as param1 ("required argument is not a float"). The mode is switched
  with ``long DO_SET_MODE 1 MAIN SUB``, which is what that code meant to send.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.params import ParamStore
from tests.mavlink_peer import MavPeer, gcs_peer
from tests.sitl_process import SitlProcess, free_instance

M = mavlink2
pytestmark = pytest.mark.integration

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
if not MAVPROXY.exists():
    found = shutil.which("mavproxy.py")
    MAVPROXY = Path(found) if found else MAVPROXY


def f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


class MavProxy:
    """A MAVProxy subprocess: commands on stdin, every output line recorded."""

    def __init__(self, tcp_port: int, workdir: Path) -> None:
        cmd = [sys.executable, str(MAVPROXY), "--master", f"tcp:127.0.0.1:{tcp_port}",
               "--state-basedir", str(workdir), "--cmd", "set param_ftp 0"]
        self.proc = subprocess.Popen(cmd, cwd=workdir, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.lines)

    def send(self, command: str) -> int:
        """Type a command; returns the output mark from before it."""
        since = self.mark()
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return since

    def expect(self, pattern: str, *, since: int = 0, timeout_s: float = 30.0) -> re.Match:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        index = since
        with self._cond:
            while True:
                while index < len(self.lines):
                    match = regex.search(self.lines[index])
                    index += 1
                    if match:
                        return match
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.proc.poll() is not None:
                    break
                self._cond.wait(min(remaining, 0.5))
        tail = "\n".join(self.lines[-40:])
        raise AssertionError(f"MAVProxy printed no /{pattern}/ within {timeout_s} s:\n{tail}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            try:
                self.proc.stdin.close()  # EOF on its prompt: MAVProxy shuts down
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


@pytest.fixture(scope="module")
def sitl() -> Iterator[SitlProcess]:
    """One SITL for the module: each test starts its own MAVProxy on a new TCP connection
    and leaves the vehicle's parameters and mode as it found them."""
    proc = SitlProcess(free_instance(), ["--speedup", "4"]).start()
    yield proc
    proc.stop()


@pytest.fixture
def gcs(sitl) -> Iterator[MavPeer]:
    with gcs_peer(sitl.ports) as peer:
        yield peer


@pytest.fixture
def mavproxy(sitl, tmp_path) -> Iterator[MavProxy]:
    if not MAVPROXY.exists():
        pytest.skip("mavproxy.py not installed")
    proxy = MavProxy(sitl.ports.tcp, tmp_path)
    try:
        proxy.expect(r"online system 1", timeout_s=60)
        yield proxy
    finally:
        proxy.stop()


def test_fetches_every_parameter_with_its_value(mavproxy, gcs, tmp_path):
    expected = {spec.name: value for _, spec, value in ParamStore()}
    count = int(mavproxy.expect(r"Received (\d+) parameters", timeout_s=60).group(1))
    assert count == len(expected)
    since = mavproxy.send("param fetch")
    mavproxy.expect(r"Received (\d+) parameters", since=since, timeout_s=60)
    saved = tmp_path / "all.parm"
    since = mavproxy.send(f"param save {saved}")
    saved_line = rf"Saved (\d+) parameters to {re.escape(str(saved))}"
    assert int(mavproxy.expect(saved_line, since=since).group(1)) == count
    values = {}
    for line in saved.read_text().splitlines():
        name, value = line.split()
        values[name] = float(value)
    assert set(values) == set(expected)
    for name, value in expected.items():  # the file has 6 decimals
        assert values[name] == pytest.approx(value, rel=1e-6, abs=1e-6), name

    # a float and a (bytewise) int parameter set from MAVProxy, read back by pymavlink
    try:
        since = gcs.mark()
        mavproxy.send("param set MIS_TAKEOFF_ALT 2.5")
        assert gcs.wait_param("MIS_TAKEOFF_ALT", since=since).param_value == 2.5
        since = gcs.mark()
        mavproxy.send("param set COM_OBL_ACT 2")
        answer = gcs.wait_param("COM_OBL_ACT", since=since)
        assert answer.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", answer.param_value))[0] == 2
        show_until(mavproxy, "COM_OBL_ACT", r"2\s*$")
        show_until(mavproxy, "MIS_TAKEOFF_ALT", r"2\.5")
    finally:  # the SITL is shared: both back to their defaults
        for name in ("MIS_TAKEOFF_ALT", "COM_OBL_ACT"):
            since = gcs.mark()
            mavproxy.send(f"param set {name} {expected[name]:g}")
            restored = gcs.wait_param(name, since=since)
            if restored.param_type == M.MAV_PARAM_TYPE_INT32:
                assert struct.unpack("<i", struct.pack("<f", restored.param_value))[0] == \
                    expected[name], name
            else:
                assert restored.param_value == pytest.approx(expected[name]), name


def show_until(mavproxy: MavProxy, name: str, value_pattern: str) -> None:
    """``param show`` until MAVProxy's own copy has caught up (it updates asynchronously)."""
    for _ in range(20):
        since = mavproxy.send(f"param show {name}")
        line = mavproxy.expect(rf"\b{name}\s+(\S+)", since=since).string
        if re.search(rf"\b{name}\s+{value_pattern}", line):
            return
        time.sleep(0.25)
    raise AssertionError(f"MAVProxy still shows {line!r}")


# QGC WPL 110: seq current frame command p1 p2 p3 p4 lat lon alt autocontinue (PX4: item 0
# is a real item, not home)
WPL = [
    (0, 1, 3, 22, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545594, 1.5, 1),
    (1, 0, 3, 16, 0.0, 0.05, 0.0, 0.0, 47.397752, 8.545594, 1.5, 1),
    (2, 0, 3, 16, 2.0, 0.05, 0.0, 90.0, 47.397752, 8.545614, 1.5, 1),
    (3, 0, 3, 19, 3.0, 0.0, 0.0, 0.0, 47.397742, 8.545614, 1.2, 1),
    (4, 0, 3, 21, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545614, 0.0, 1),
]


def _write_wpl(path: Path) -> None:
    lines = ["QGC WPL 110"]
    lines += ["\t".join(str(v) for v in row) for row in WPL]
    path.write_text("\n".join(lines) + "\n")


def _check_items(items: list, what: str) -> None:
    assert len(items) == len(WPL), what
    for row, item in zip(WPL, items, strict=True):
        seq, current, frame, command, p1, p2, p3, p4, lat, lon, alt, auto = row
        assert (item.seq, item.current, item.command, item.autocontinue) == \
            (seq, current, command, auto), (what, row)
        # MAVProxy sends frame 3 as given (MISSION_ITEM_INT with a float frame)
        assert item.frame == frame, (what, row)
        assert (item.param1, item.param2, item.param3, item.param4) == \
            (f32(p1), f32(p2), f32(p3), f32(p4)), (what, row)
        # MAVProxy truncates lat * 1e7 to int: one unit (1e-7 deg, 1 cm) of slack
        assert abs(item.x - lat * 1e7) <= 1.0 and abs(item.y - lon * 1e7) <= 1.0, (what, row)
        assert item.z == f32(alt), (what, row)
        assert item.mission_type == M.MAV_MISSION_TYPE_MISSION


def test_wp_load_sends_a_wpl_file_the_vehicle_then_holds(mavproxy, gcs, tmp_path):
    try:
        path = tmp_path / "mission.txt"
        _write_wpl(path)
        since = mavproxy.send(f"wp load {path}")
        mavproxy.expect(rf"Loaded {len(WPL)} waypoints from", since=since)
        mavproxy.expect(rf"Sent all {len(WPL)} waypoints", since=since)
        mavproxy.expect(r"MISSION_ACK.*ACCEPTED", since=since)

        held = gcs.download_mission()
        _check_items(held, "downloaded by pymavlink")

        since = mavproxy.send("wp list")
        mavproxy.expect(rf"Requesting {len(WPL)} waypoints", since=since)
        back = tmp_path / "back.txt"
        mavproxy.expect(r"Saved \d+ waypoints", since=since)
        since = mavproxy.send(f"wp save {back}")
        mavproxy.expect(rf"Saved {len(WPL)} waypoints to {re.escape(str(back))}", since=since)
        rows = back.read_text().splitlines()
        assert rows[0] == "QGC WPL 110"
        assert len(rows) == len(WPL) + 1
        for row, line in zip(WPL, rows[1:], strict=True):
            values = [float(v) for v in line.split()]
            assert values[:4] == list(row[:4])
            assert values[4:8] == pytest.approx([f32(v) for v in row[4:8]], abs=1e-6)
            assert values[8:10] == pytest.approx(row[8:10], abs=2e-7)
            assert values[10:] == pytest.approx(row[10:], abs=1e-6)
    finally:  # the SITL is shared: its mission cleared again
        since = gcs.mark()
        gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_MISSION))
        assert gcs.wait("MISSION_ACK", since=since, where=gcs.from_autopilot).type == \
            M.MAV_MISSION_ACCEPTED


def test_mode_switches_show_in_the_heartbeat(mavproxy, gcs):
    # the SITL idles in LOITER (AUTO.LOITER), so LOITER comes last
    for name, main, sub in (("POSCTL", 3, 0), ("RTL", 4, 5), ("LOITER", 4, 3)):
        custom_mode = main << 16 | sub << 24
        since_hb = gcs.mark()
        since = mavproxy.send(f"long DO_SET_MODE 1 {main} {sub}")
        mavproxy.expect(r"DO_SET_MODE: ACCEPTED", since=since)
        mavproxy.expect(rf"Mode {name}\b", since=since)
        gcs.heartbeat_of_autopilot(since=since_hb, where=lambda m, c=custom_mode:
                                   m.custom_mode == c, what=f"in {name}")
        since = mavproxy.send("status HEARTBEAT")
        status = mavproxy.expect(r"HEARTBEAT \{.*custom_mode : (\d+)", since=since)
        assert int(status.group(1)) == custom_mode, name
