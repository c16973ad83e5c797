"""MAVLink 2 signing, the same for the SITL, the companion and the ground station.

One place for:

- the key file: exactly 32 bytes, raw or as 64 hex digits; its content never appears
  in a message, a log or an exception (only its path and length);
- the timestamp rules. A frame is accepted only if its signature verifies, and only
  then may it move any timestamp. Per stream (the sender's link id, system and
  component) the timestamp must increase; a stream not seen before must be at most one
  minute behind our own timestamp (the MAVLink signing spec). pymavlink stores a
  frame's timestamp before it checks the signature, so one forged frame with a
  far-future timestamp locked the real sender out; ``SigningState.verify`` replaces
  its check on every codec it is installed on;
- one state per process, shared by all its links, so a frame captured on one link and
  replayed on another (or after a TCP reconnection) is refused as a replay;
- persistence: the streams' last timestamps and our own are written to a state file
  (at most once a second while they change, and on close), and read back at start, so
  a replay is refused across a restart too;
- our own timestamp: 10 us units since 2015-01-01 (as pymavlink), never behind the wall
  clock, never decreasing, at least the last verified timestamp received;
- unsigned frames: only HEARTBEAT and RADIO_STATUS pass the parser (the exceptions the
  spec allows, for radios that cannot sign); they are marked unsigned
  (``msg.get_signed()`` False) and the processes act on none of them.

Link ids: each process numbers its own links 0, 1, 2, ... (``link_id`` of
``install``). The receiver keys streams by (link id, system, component), so processes
with different system or component ids never collide.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import logging
import os
import stat
import struct
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
log = logging.getLogger("missions.signing")
KEY_BYTES = 32
EPOCH_2015_S = 1420070400
TICKS_PER_S = 100_000  # signing timestamps count 10 us
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS})
SAVE_INTERVAL_S = 1.0
_MAX_KEY_FILE_BYTES = 256


class SigningError(ValueError):
    """A key file or state file that cannot be used (never quotes the key)."""


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path``: raw bytes, or 64 hex digits (whitespace ignored)."""
    path = Path(path)
    try:
        info = path.stat()
        if info.st_size > _MAX_KEY_FILE_BYTES:
            raise SigningError(f"{path}: {info.st_size} bytes, not a MAVLink signing key "
                               f"({KEY_BYTES} bytes, or {2 * KEY_BYTES} hex digits)")
        data = path.read_bytes()
    except OSError as exc:
        raise SigningError(f"{path}: cannot read the signing key ({exc.strerror})") from None
    if info.st_mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("%s: the signing key is readable by other users (chmod 600)", path)
    if len(data) == KEY_BYTES:
        return data
    text = bytes(data).strip()
    if len(text) == 2 * KEY_BYTES:
        with contextlib.suppress(ValueError):
            return bytes.fromhex(text.decode("ascii"))
    raise SigningError(f"{path}: {len(data)} bytes, not a MAVLink signing key "
                       f"({KEY_BYTES} bytes, or {2 * KEY_BYTES} hex digits)")


def key_from_passphrase(text: str) -> bytes:
    """SHA-256 of a passphrase, as MAVProxy's ``signing setup TEXT``."""
    return hashlib.sha256(text.encode()).digest()


def state_path_for(key_path: str | os.PathLike[str], role: str) -> Path:
    """Where a process keeps its timestamps: beside the key, one file per role."""
    key_path = Path(key_path)
    return key_path.with_name(f"{key_path.name}.{role}.timestamps.json")


def wall_ticks(now_s: float | None = None) -> int:
    return int((max(time.time() if now_s is None else now_s, EPOCH_2015_S) - EPOCH_2015_S)
               * TICKS_PER_S)


class SigningState:
    """Key, our timestamp and every stream's last timestamp, for all links of a process."""

    def __init__(self, key: bytes, *, state_path: Path | None = None) -> None:
        if len(key) != KEY_BYTES:
            raise SigningError(f"a MAVLink signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.state_path = state_path
        self.streams: dict[tuple[int, int, int], int] = {}
        self._timestamp = wall_ticks()
        self._lock = threading.Lock()  # the GCS sends from several threads
        self._dirty = False
        self._saved_at = 0.0
        self._save_failed = False
        self.counts = {"verified": 0, "bad_signature": 0, "replayed": 0, "stale_stream": 0,
                       "unsigned_passed": 0, "unsigned_refused": 0}
        if state_path is not None:
            self._load(state_path)

    def __repr__(self) -> str:  # never the key
        return f"SigningState(streams={len(self.streams)}, state_path={self.state_path})"

    # --- our timestamp ------------------------------------------------------------------

    @property
    def timestamp(self) -> int:
        with self._lock:
            self._timestamp = max(self._timestamp, wall_ticks())
            return self._timestamp

    def advance(self, at_least: int) -> None:
        with self._lock:
            if at_least > self._timestamp:
                self._timestamp = at_least
                self._dirty = True

    # --- verification -------------------------------------------------------------------

    def verify(self, msgbuf: bytes | bytearray, src_system: int, src_component: int) -> bool:
        """True if a signed frame may be accepted; only then is any timestamp moved."""
        buf = bytes(msgbuf)
        if len(buf) < 13 + 12:
            self.counts["bad_signature"] += 1
            return False
        expected = hashlib.sha256(self.key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, buf[-6:]):
            self.counts["bad_signature"] += 1
            return False
        link_id = buf[-13]
        low, high = struct.unpack("<IH", buf[-12:-6])
        stamp = low | high << 32
        stream = (link_id, src_system, src_component)
        own = self.timestamp
        with self._lock:
            last = self.streams.get(stream)
            if last is not None and stamp <= last:
                self.counts["replayed"] += 1
                return False
            if last is None and stamp + NEW_STREAM_WINDOW_TICKS < own:
                self.counts["stale_stream"] += 1
                return False
            self.streams[stream] = stamp
            self._timestamp = max(self._timestamp, stamp)
            self._dirty = True
            self.counts["verified"] += 1
        self.maybe_save()
        return True

    def allow_unsigned(self, _mav: object, msg_id: int) -> bool:
        """pymavlink's allow_unsigned_callback: the spec's exceptions only."""
        if msg_id in UNSIGNED_ALLOWED:
            self.counts["unsigned_passed"] += 1
            return True
        self.counts["unsigned_refused"] += 1
        return False

    # --- codecs ---------------------------------------------------------------------------

    def install(self, mav: mavlink2.MAVLink, link_id: int) -> None:
        """Sign everything ``mav`` sends (as ``link_id``) and check what it parses with
        this state instead of pymavlink's own check."""
        if not 0 <= link_id <= 255:
            raise ValueError(f"link id {link_id} outside 0..255")
        mav.signing = _SharedSigning(self, link_id)
        mav.check_signature = self.verify  # decode() calls self.check_signature(...)

    # --- persistence ---------------------------------------------------------------------

    def _load(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            raise SigningError(f"{path}: unreadable signing state ({exc})") from None
        try:
            streams = {tuple(int(v) for v in key.split(",")): int(stamp)
                       for key, stamp in doc["streams"].items()}
            own = int(doc["timestamp"])
        except (KeyError, TypeError, ValueError, AttributeError):
            raise SigningError(f"{path}: not a signing state file") from None
        if any(len(k) != 3 for k in streams):
            raise SigningError(f"{path}: not a signing state file")
        self.streams.update(streams)  # type: ignore[arg-type]
        self._timestamp = max(self._timestamp, own + 1)

    def maybe_save(self) -> None:
        if self._dirty and time.monotonic() - self._saved_at >= SAVE_INTERVAL_S:
            self.save()

    def save(self) -> None:
        """Write the state atomically (a crash leaves the old file or the new one)."""
        if self.state_path is None:
            return
        with self._lock:
            doc = {"timestamp": self._timestamp,
                   "streams": {",".join(map(str, k)): v for k, v in self.streams.items()}}
            self._dirty = False
            self._saved_at = time.monotonic()
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        try:
            tmp.write_text(json.dumps(doc))
            os.replace(tmp, self.state_path)
        except OSError as exc:
            if not self._save_failed:  # once: this runs every second while frames arrive
                log.error("cannot save the signing state to %s: %s (replays after a "
                          "restart will not be recognised)", self.state_path, exc)
            self._save_failed = True


class _SharedSigning(M.MAVLinkSigning):
    """pymavlink's per-codec signing record, with the timestamp kept by the shared state
    (sign_packet reads it, then adds one: the setter only ever moves it forward)."""

    def __init__(self, state: SigningState, link_id: int) -> None:
        super().__init__()
        self._state = state
        self.secret_key = state.key
        self.link_id = link_id
        self.sign_outgoing = True
        self.allow_unsigned_callback = state.allow_unsigned

    @property  # type: ignore[override]
    def timestamp(self) -> int:
        return self._state.timestamp

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        if hasattr(self, "_state"):  # MAVLinkSigning.__init__ assigns 0 before we exist
            self._state.advance(value)

    def __repr__(self) -> str:  # never the key
        return f"_SharedSigning(link_id={self.link_id})"
