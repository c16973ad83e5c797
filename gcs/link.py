"""The MAVLink link thread: opens the transport, keeps it open, parses, dispatches.

The GCS speaks as system 255, component 190 (MAV_COMP_ID_MISSIONPLANNER), and sends a
HEARTBEAT as MAV_TYPE_GCS once a second. Every received message goes to each
subscriber, in this thread, in order; subscribers must be quick. ``tick`` callbacks run
on every pass (at least every 50 ms) for timers such as mission-protocol retries.

A TCP or serial link that breaks is reopened every second until it works; a UDP
listener stays bound, so a restarted vehicle is heard again as soon as it sends.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from gcs.transport import Transport, UdpListen, open_transport
from missions.mavlink_parse import start_datagram
from missions.signing import SigningState
from missions.wire.urls import Endpoint

M = mavlink2
log = logging.getLogger("gcs.link")
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = M.MAV_COMP_ID_MISSIONPLANNER  # 190
REOPEN_INTERVAL_S = 1.0

Subscriber = Callable[[mavlink2.MAVLink_message], None]


@dataclass(frozen=True)
class LinkStatus:
    state: str  # "opening", "open", "broken"
    description: str
    detail: str
    received: int
    sent: int
    bad: int
    reopened: int


class Link:
    """One MAVLink link in a background thread."""

    def __init__(self, endpoint: Endpoint, *, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = GCS_COMPONENT_ID, heartbeat_period_s: float = 1.0,
                 signing: SigningState | None = None) -> None:
        self.endpoint = endpoint
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signing = signing
        if signing is not None:  # link id 1: mavutil-style peers adopt a peer's id for 0
            signing.install(self.mav, link_id=1)
        self.unsigned = 0
        self.heartbeat_period_s = heartbeat_period_s
        self._subscribers: list[Subscriber] = []
        self._tickers: list[Callable[[], None]] = []
        self._transport: Transport | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-link", daemon=True)
        self._state = "opening"
        self._detail = ""
        self._received = 0
        self._sent = 0
        self._bad = 0
        self._reopened = 0

    def subscribe(self, callback: Subscriber) -> None:
        self._subscribers.append(callback)

    def on_tick(self, callback: Callable[[], None]) -> None:
        self._tickers.append(callback)

    def start(self) -> Link:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        if self.signing is not None:
            self.signing.save()
        with self._send_lock:
            if self._transport is not None:
                self._transport.close()
                self._transport = None

    @property
    def status(self) -> LinkStatus:
        description = self._transport.description if self._transport else self.endpoint.device
        return LinkStatus(self._state, description, self._detail, self._received, self._sent,
                          self._bad, self._reopened)

    def send(self, msg: mavlink2.MAVLink_message) -> bool:
        """Send one message (any thread); False when the link is down."""
        with self._send_lock:
            transport = self._transport
            if transport is None:
                return False
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            try:
                transport.send(buf)
            except OSError as exc:
                self._broken(f"send failed: {exc}")
                return False
            self._sent += 1
            return True

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                              M.MAV_STATE_ACTIVE, 3))

    # --- the thread -------------------------------------------------------------------

    def _broken(self, detail: str) -> None:
        """Called with the send lock held, or from the thread."""
        if self._transport is not None:
            with contextlib.suppress(OSError):
                self._transport.close()
            self._transport = None
        self._state = "broken"
        self._detail = detail
        log.warning("link %s: %s", self.endpoint.device, detail)

    def _open(self) -> None:
        try:
            transport = open_transport(self.endpoint)
        except (OSError, ValueError) as exc:
            self._state = "broken"
            self._detail = f"cannot open: {exc}"
            return
        with self._send_lock:
            self._transport = transport
        if self._state == "broken":
            self._reopened += 1
        self._state = "open"
        self._detail = ""
        log.info("link open: %s", transport.description)
        self.heartbeat()

    def _run(self) -> None:
        next_open = 0.0
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            transport = self._transport
            if transport is None:
                if now >= next_open:
                    next_open = now + REOPEN_INTERVAL_S
                    self._open()
                if self._transport is None:
                    self._stop.wait(0.05)
                    self._tick()
                    continue
                transport = self._transport
            if now >= next_heartbeat:
                next_heartbeat = now + self.heartbeat_period_s
                self.heartbeat()
            try:
                data = transport.recv(0.05)
            except OSError as exc:
                with self._send_lock:
                    if self._transport is transport:
                        self._broken(str(exc) or type(exc).__name__)
                next_open = time.monotonic() + REOPEN_INTERVAL_S
                continue
            if data and self._dispatch(data, datagram=isinstance(transport, UdpListen)):
                transport.accept_peer()
            self._tick()

    def _tick(self) -> None:
        for ticker in self._tickers:
            try:
                ticker()
            except Exception:  # a broken timer must not stop the link
                log.exception("tick callback failed")

    def _dispatch(self, data: bytes, *, datagram: bool = False) -> bool:
        """Parse and hand out; True if the data held a valid (with signing: verified)
        message."""
        if datagram:
            start_datagram(self.mav)
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # garbage on the wire: drop the buffer, keep listening
            self._bad += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return False
        valid = False
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self._bad += 1
                continue
            if self.signing is not None and not msg.get_signed():
                self.unsigned += 1  # the spec's unsigned exceptions: shown nowhere, acted on
                continue            # by nobody (a spoofed HEARTBEAT would be the vehicle's)
            self._received += 1
            valid = True
            for callback in self._subscribers:
                try:
                    callback(msg)
                except Exception:
                    log.exception("subscriber failed on %s", msg.get_type())
        return valid
