"""A minimal MAVLink 2 (common dialect) peer for integration tests, over UDP or TCP.

It is deliberately not ``mavutil``: tests need their own codec (sequence numbers,
source ids), raw byte injection, and a complete record of everything received, with
arrival time, so that they can assert on exact answers ("one COMMAND_ACK, nothing
else") and on simulated time (telemetry timestamps) rather than on the wall clock.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
Predicate = Callable[[mavlink2.MAVLink_message], bool]
_TELEMETRY = ("ATTITUDE", "GLOBAL_POSITION_INT")  # stamped with the SITL's time_boot_ms


@dataclass(frozen=True)
class Received:
    wall_s: float  # time.monotonic() at arrival
    msg: mavlink2.MAVLink_message


def _text(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    return raw.split("\x00", 1)[0]


class MavPeer:
    """One MAVLink endpoint talking to the SITL; records every message it receives."""

    def __init__(self, sock: socket.socket, remote: tuple[str, int] | None, *,
                 system_id: int, component_id: int) -> None:
        self.sock = sock
        self.remote = remote  # None for TCP
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.system_id = system_id
        self.component_id = component_id
        self.log: list[Received] = []
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._reader, daemon=True)
        self._thread.start()

    # --- construction -----------------------------------------------------------------

    @classmethod
    def udp(cls, *, bind_port: int, sitl_port: int, system_id: int = 255,
            component_id: int = 190) -> MavPeer:
        """Listen where the SITL sends (bind_port), send to the SITL's own port."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", bind_port))
        sock.settimeout(0.2)
        return cls(sock, ("127.0.0.1", sitl_port), system_id=system_id,
                   component_id=component_id)

    @classmethod
    def tcp(cls, port: int, *, system_id: int = 255, component_id: int = 190,
            timeout_s: float = 10.0) -> MavPeer:
        sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        sock.settimeout(0.2)
        return cls(sock, None, system_id=system_id, component_id=component_id)

    def close(self) -> None:
        self._closed = True
        self._thread.join(timeout=2)
        self.sock.close()

    def __enter__(self) -> MavPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- I/O --------------------------------------------------------------------------

    def _reader(self) -> None:
        while not self._closed:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            self._take(data)

    def _take(self, data: bytes) -> None:
        """Parse what arrived and log it (a test peer must survive whatever is sent)."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return
        now = time.monotonic()
        with self._cond:
            self.log.extend(Received(now, m) for m in msgs if m.get_type() != "BAD_DATA")
            self._cond.notify_all()

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        with self._send_lock:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self._write(buf)

    def send_raw(self, data: bytes) -> None:
        with self._send_lock:
            self._write(data)

    def _write(self, data: bytes) -> None:
        if self.remote is None:
            self.sock.sendall(data)
        else:
            self.sock.sendto(data, self.remote)

    # --- looking at what arrived ---------------------------------------------------------

    def mark(self) -> int:
        """An index into the log: 'messages from now on' for the other queries."""
        with self._cond:
            return len(self.log)

    def received(self, kind: str | Iterable[str] | None = None, *, since: int = 0,
                 until: int | None = None, where: Predicate | None = None,
                 ) -> list[mavlink2.MAVLink_message]:
        """Messages logged in [since, until) (indices from mark() or wait_entry())."""
        kinds = {kind} if isinstance(kind, str) else (set(kind) if kind else None)
        with self._cond:
            entries = self.log[since:until]
        return [e.msg for e in entries
                if (kinds is None or e.msg.get_type() in kinds) and (where is None or where(e.msg))]

    def wait(self, kind: str | Iterable[str], *, since: int | None = None,
             where: Predicate | None = None, timeout_s: float = 10.0,
             what: str = "") -> mavlink2.MAVLink_message:
        """The first matching message at or after ``since`` (default: now); else fail."""
        return self.wait_entry(kind, since=since, where=where, timeout_s=timeout_s,
                               what=what)[1].msg

    def wait_entry(self, kind: str | Iterable[str], *, since: int | None = None,
                   where: Predicate | None = None, timeout_s: float = 10.0,
                   what: str = "") -> tuple[int, Received]:
        """(log index, entry) of the first matching message at or after ``since``."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        start = self.mark() if since is None else since
        deadline = time.monotonic() + timeout_s
        index = start
        with self._cond:
            while True:
                while index < len(self.log):
                    entry = self.log[index]
                    index += 1
                    if entry.msg.get_type() in kinds and (where is None or where(entry.msg)):
                        return index - 1, entry
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
        seen = sorted({e.msg.get_type() for e in self.log[start:]})
        raise AssertionError(f"no {'/'.join(sorted(kinds))} {what} within {timeout_s} s "
                             f"(received meanwhile: {', '.join(seen) or 'nothing'}; "
                             f"texts: {self.texts(since=start)})")

    def texts(self, *, since: int = 0) -> list[str]:
        return [_text(m.text) for m in self.received("STATUSTEXT", since=since)]

    def wait_text(self, fragment: str, *, since: int | None = None,
                  timeout_s: float = 10.0) -> str:
        msg = self.wait("STATUSTEXT", since=since, timeout_s=timeout_s,
                        where=lambda m: fragment.lower() in _text(m.text).lower(),
                        what=f"containing {fragment!r}")
        return _text(msg.text)

    def from_autopilot(self, msg: mavlink2.MAVLink_message) -> bool:
        return msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1

    # --- simulated time --------------------------------------------------------------------

    def sim_time_s(self, *, timeout_s: float = 10.0) -> float:
        """Simulated time of the newest telemetry (ATTITUDE or GLOBAL_POSITION_INT)."""
        return self.wait(_TELEMETRY, where=self.from_autopilot,
                         timeout_s=timeout_s).time_boot_ms / 1e3

    def latest_sim_s(self, *, before: int | None = None) -> float | None:
        """Simulated time of the newest telemetry logged (before index ``before``), at once;
        None while none has arrived."""
        with self._cond:
            index = len(self.log) if before is None else min(before, len(self.log))
            while index > 0:
                index -= 1
                msg = self.log[index].msg
                if msg.get_type() in _TELEMETRY and self.from_autopilot(msg):
                    return msg.time_boot_ms / 1e3
        return None

    def wait_within_sim(self, kind: str, *, since: int, within_s: float,
                        where: Predicate | None = None, timeout_s: float = 10.0,
                        what: str = "") -> tuple[int, Received]:
        """(log index, entry) of the first matching message at or after ``since``, which
        must arrive before the SITL's clock passes ``within_s`` beyond the newest telemetry
        logged before ``since``: a deadline in simulated time (AssertionError if missed)."""
        t0 = self.latest_sim_s(before=since)
        if t0 is None:
            t0 = self.sim_time_s()

        def wanted(m: mavlink2.MAVLink_message) -> bool:
            return m.get_type() == kind and (where is None or where(m))

        def late(m: mavlink2.MAVLink_message) -> bool:
            return m.get_type() in _TELEMETRY and self.from_autopilot(m) and \
                m.time_boot_ms / 1e3 >= t0 + within_s

        index, entry = self.wait_entry({kind, *_TELEMETRY}, since=since, timeout_s=timeout_s,
                                       where=lambda m: wanted(m) or late(m), what=what)
        if not wanted(entry.msg):
            raise AssertionError(f"no {' '.join(filter(None, (kind, what)))} within {within_s} s "
                                 f"of simulated time "
                                 f"(from {t0:.3f} s; texts: {self.texts(since=since)})")
        return index, entry

    def wait_sim(self, duration_s: float, *, timeout_s: float | None = None) -> float:
        """Wait until the SITL's clock has advanced by duration_s; returns the new time."""
        t0 = self.sim_time_s()
        deadline = timeout_s if timeout_s is not None else 30.0 + 5.0 * duration_s
        msg = self.wait(_TELEMETRY, timeout_s=deadline,
                        where=lambda m: self.from_autopilot(m) and
                        m.time_boot_ms / 1e3 >= t0 + duration_s,
                        what=f"at simulated time >= {t0 + duration_s:.2f} s")
        return msg.time_boot_ms / 1e3

    # --- conveniences ----------------------------------------------------------------------

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                              M.MAV_STATE_ACTIVE, 3))

    def command_long(self, command: int, *params: float, target: tuple[int, int] = (1, 1),
                     confirmation: int = 0) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.send(M.MAVLink_command_long_message(*target, command, confirmation, *p))

    def command_int(self, command: int, *, frame: int = M.MAV_FRAME_GLOBAL, params: tuple = (),
                    x: int = 0, y: int = 0, z: float = 0.0,
                    target: tuple[int, int] = (1, 1)) -> None:
        p = [*params, *[0.0] * (4 - len(params))]
        self.send(M.MAVLink_command_int_message(*target, frame, command, 0, 0, *p, x, y, z))

    def command(self, command: int, *params: float, timeout_s: float = 10.0,
                target: tuple[int, int] = (1, 1)) -> mavlink2.MAVLink_message:
        """COMMAND_LONG and its COMMAND_ACK from the target."""
        since = self.mark()
        self.command_long(command, *params, target=target)
        return self.wait("COMMAND_ACK", since=since, timeout_s=timeout_s,
                         where=lambda m: m.command == command and
                         (m.get_srcSystem(), m.get_srcComponent()) == target,
                         what=f"for command {command}")

    def set_mode(self, main: int, sub: int = 0) -> mavlink2.MAVLink_message:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main,
                            sub)

    def heartbeat_of_autopilot(self, *, since: int | None = None,
                               where: Predicate | None = None,
                               timeout_s: float = 10.0, what: str = "") -> mavlink2.MAVLink_message:
        def match(m: mavlink2.MAVLink_message) -> bool:
            return self.from_autopilot(m) and (where is None or where(m))
        return self.wait("HEARTBEAT", since=since, where=match, timeout_s=timeout_s, what=what)

    def param_set(self, name: str, value: float, param_type: int = M.MAV_PARAM_TYPE_REAL32,
                  ) -> None:
        self.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, param_type))

    def param_read(self, name: str) -> None:
        self.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))

    def wait_param(self, name: str, *, since: int | None = None,
                   timeout_s: float = 10.0) -> mavlink2.MAVLink_message:
        return self.wait("PARAM_VALUE", since=since, timeout_s=timeout_s,
                         where=lambda m: _text(m.param_id) == name, what=f"for {name}")

    # --- the mission protocol, client side -------------------------------------------------

    def upload_mission(self, items: list[mavlink2.MAVLink_mission_item_int_message], *,
                       mission_type: int = M.MAV_MISSION_TYPE_MISSION,
                       timeout_s: float = 10.0) -> int:
        """Run a full upload; returns the MISSION_ACK type."""
        since = self.mark()
        self.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
        index = since
        deadline = time.monotonic() + timeout_s
        while True:
            found, entry = self.wait_entry(
                ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), since=index,
                timeout_s=max(deadline - time.monotonic(), 0.1), where=self.from_autopilot)
            index = found + 1
            msg = entry.msg
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            self.send(items[msg.seq])

    def download_mission(self, *, mission_type: int = M.MAV_MISSION_TYPE_MISSION,
                         timeout_s: float = 10.0) -> list[mavlink2.MAVLink_message]:
        since = self.mark()
        self.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
        count = self.wait("MISSION_COUNT", since=since, where=self.from_autopilot,
                          timeout_s=timeout_s).count
        items = []
        for seq in range(count):
            since = self.mark()
            self.send(M.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
            items.append(self.wait("MISSION_ITEM_INT", since=since, timeout_s=timeout_s,
                                   where=lambda m, seq=seq: m.seq == seq))
        self.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
        return items


@contextlib.contextmanager
def gcs_peer(ports, *, timeout_s: float = 30.0) -> Iterator[MavPeer]:
    """A GCS on a SITL's UDP GCS port (``ports``: missions.wire.ports.Ports), heard by
    the vehicle."""
    with MavPeer.udp(bind_port=ports.gcs_remote, sitl_port=ports.gcs_local) as peer:
        peer.heartbeat()
        peer.heartbeat_of_autopilot(timeout_s=timeout_s)
        yield peer


def mission_item(seq: int, lat_deg: float, lon_deg: float, rel_alt_m: float, *,
                 command: int = M.MAV_CMD_NAV_WAYPOINT, frame: int =
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params: tuple[float, ...] = (0, 0, 0,
                                                                                   math.nan),
                 ) -> mavlink2.MAVLink_mission_item_int_message:
    """A MISSION_ITEM_INT addressed to the vehicle (1/1)."""
    return M.MAVLink_mission_item_int_message(
        1, 1, seq, frame, command, int(seq == 0), 1, *params, round(lat_deg * 1e7),
        round(lon_deg * 1e7), rel_alt_m, M.MAV_MISSION_TYPE_MISSION)


ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
               "param3", "param4", "x", "y", "z", "mission_type")


def item_fields(msg: object) -> tuple:
    """Every field of a mission item, NaN replaced by a marker so that tuples compare."""
    return tuple("NaN" if isinstance(v, float) and math.isnan(v) else v
                 for v in (getattr(msg, f) for f in ITEM_FIELDS))
