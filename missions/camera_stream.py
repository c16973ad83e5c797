"""Camera frame datagrams: SITL -> companion (UDP 5600), companion -> GCS (UDP 5601).

One frame is one JPEG image sent in one UDP datagram (or a few chunks when a large
image does not fit even at the lowest quality). Every datagram starts with this
68-byte little-endian header (version 1):

    offset size type    field
         0    4 bytes   magic b"PLCF" (power-line camera frame)
         4    1 u8      version = 1
         5    1 u8      flags: bit 0 POSE_VALID (the pose fields mean something)
         6    2 u16     header_len = 68 (payload starts here; later versions may grow)
         8    4 u32     frame_id (wraps)
        12    8 u64     sim_time_us: simulated time of the exposure, microseconds
        20   12 3 x f32 camera optical centre, world ENU, m
        32   16 4 x f32 camera orientation [w, x, y, z]: camera frame (OpenCV: x right,
                        y down, z forward) -> ENU
        48    2 u16     width_px
        50    2 u16     height_px
        52    2 u16     chunk_index (0-based)
        54    2 u16     chunk_count (>= 1)
        56    4 u32     payload_len: JPEG bytes in this datagram
        60    4 u32     total_len: JPEG bytes of the whole frame
        64    4 u32     crc32 of this datagram's payload (zlib.crc32)
        68    -         payload: bytes [chunk_index * chunk_size, ...) of the JPEG

Receivers reject and count, never raise on: datagrams shorter than the header
(truncated), a wrong magic or inconsistent fields (malformed), another version
(wrong_version), datagrams over 65 000 bytes or frames over 4 MiB (oversized), payloads
shorter than announced (truncated), CRC mismatches, frames older than the newest one
assembled (stale: a frame id within 1024 behind it; farther behind, or more than 64
stale datagrams in a row, is taken as a sender restart), and JPEG data that does not
decode.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import zlib
from dataclasses import dataclass, field

import cv2
import numpy as np

MAGIC = b"PLCF"
VERSION = 1
FLAG_POSE_VALID = 0x01
HEADER = struct.Struct("<4sBBHIQ3f4fHHHHIII")
HEADER_LEN = HEADER.size  # 68
MAX_DATAGRAM_BYTES = 65_000
MAX_FRAME_BYTES = 4 * 1024 * 1024
MAX_CHUNKS = 256
QUALITY_STEPS = (85, 70, 55, 40)
_STALE_WINDOW = 1024
_MAX_PENDING = 4
_RESTART_AFTER = 64  # consecutive stale datagrams taken as a restarted sender


class StreamError(ValueError):
    """A datagram that is not a valid camera frame datagram (receivers count these)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class FrameHeader:
    frame_id: int
    sim_time_us: int
    pose_valid: bool
    camera_pos_enu: tuple[float, float, float]
    camera_q_wxyz: tuple[float, float, float, float]
    width_px: int
    height_px: int
    chunk_index: int
    chunk_count: int
    payload_len: int
    total_len: int
    crc32: int


@dataclass(frozen=True)
class Frame:
    """A complete received frame: header fields, the JPEG bytes, the decoded image."""

    header: FrameHeader
    jpeg: bytes
    image: np.ndarray | None  # BGR uint8, None when decoding was not asked for

    @property
    def frame_id(self) -> int:
        return self.header.frame_id

    @property
    def sim_time_s(self) -> float:
        return self.header.sim_time_us * 1e-6


@dataclass
class StreamStats:
    """Counters of a receiving side; every datagram lands in exactly one outcome."""

    datagrams: int = 0
    frames: int = 0
    malformed: int = 0
    truncated: int = 0
    oversized: int = 0
    wrong_version: int = 0
    crc_errors: int = 0
    stale: int = 0
    duplicates: int = 0
    incomplete: int = 0  # frames dropped before all their chunks arrived
    decode_errors: int = 0

    @property
    def rejected(self) -> int:
        return (self.malformed + self.truncated + self.oversized + self.wrong_version
                + self.crc_errors + self.stale + self.duplicates)


def encode_frame(image_bgr: np.ndarray, *, frame_id: int, sim_time_us: int,
                 camera_pos_enu: np.ndarray | None = None,
                 camera_q_wxyz: np.ndarray | None = None,
                 quality: int = QUALITY_STEPS[0], min_quality: int = QUALITY_STEPS[-1],
                 max_datagram_bytes: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """Datagrams carrying one frame.

    JPEG quality steps down from ``quality`` (85, 70, 55, 40, ...) until the frame fits
    one datagram; if it still does not fit at ``min_quality`` it is split into chunks.
    """
    if image_bgr.ndim not in (2, 3) or image_bgr.dtype != np.uint8:
        raise ValueError("image must be uint8 HxW or HxWx3")
    h, w = image_bgr.shape[:2]
    if not (0 < w < 65536 and 0 < h < 65536):
        raise ValueError(f"image size {w}x{h} does not fit the header")
    pose_valid = camera_pos_enu is not None and camera_q_wxyz is not None
    pos = tuple(float(v) for v in camera_pos_enu) if pose_valid else (0.0, 0.0, 0.0)
    q = tuple(float(v) for v in camera_q_wxyz) if pose_valid else (1.0, 0.0, 0.0, 0.0)
    if not all(map(math.isfinite, pos + q)):
        raise ValueError("camera pose must be finite")
    room = max_datagram_bytes - HEADER_LEN
    if room <= 0:
        raise ValueError("max_datagram_bytes smaller than the header")
    steps = [quality] + [s for s in QUALITY_STEPS if min_quality <= s < quality]
    if steps[-1] != min_quality and min_quality < quality:
        steps.append(min_quality)
    jpeg = b""
    for step in steps:
        ok, buf = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(step)])
        if not ok:
            raise ValueError("JPEG encoding failed")
        jpeg = buf.tobytes()
        if len(jpeg) <= room:
            break
    if len(jpeg) > MAX_FRAME_BYTES:
        raise ValueError(f"frame of {len(jpeg)} bytes exceeds {MAX_FRAME_BYTES}")
    count = max(1, math.ceil(len(jpeg) / room))
    if count > MAX_CHUNKS:
        raise ValueError(f"frame needs {count} chunks (max {MAX_CHUNKS})")
    flags = FLAG_POSE_VALID if pose_valid else 0
    out = []
    for i in range(count):
        payload = jpeg[i * room:(i + 1) * room]
        out.append(HEADER.pack(MAGIC, VERSION, flags, HEADER_LEN, frame_id & 0xFFFFFFFF,
                               int(sim_time_us) & 0xFFFFFFFFFFFFFFFF, *pos, *q, w, h, i,
                               count, len(payload), len(jpeg), zlib.crc32(payload))
                   + payload)
    return out


def decode_datagram(data: bytes) -> tuple[FrameHeader, bytes]:
    """Header and payload of one datagram; raises StreamError(kind, message)."""
    if len(data) > MAX_DATAGRAM_BYTES:
        raise StreamError("oversized", f"datagram of {len(data)} bytes")
    if len(data) < 8:
        raise StreamError("truncated", f"datagram of {len(data)} bytes, shorter than a header")
    if data[:4] != MAGIC:
        raise StreamError("malformed", "bad magic")
    if data[4] != VERSION:
        raise StreamError("wrong_version", f"version {data[4]}, expected {VERSION}")
    if len(data) < HEADER_LEN:
        raise StreamError("truncated", f"datagram of {len(data)} bytes, header is {HEADER_LEN}")
    (_, _, flags, header_len, frame_id, t_us, px, py, pz, qw, qx, qy, qz, w, h, index, count,
     payload_len, total_len, crc) = HEADER.unpack_from(data)
    if header_len != HEADER_LEN:
        raise StreamError("malformed", f"header_len {header_len}, expected {HEADER_LEN}")
    if total_len > MAX_FRAME_BYTES:
        raise StreamError("oversized", f"frame of {total_len} bytes")
    if count == 0 or count > MAX_CHUNKS or index >= count:
        raise StreamError("malformed", f"chunk {index} of {count}")
    if w == 0 or h == 0 or payload_len == 0 or payload_len > total_len:
        raise StreamError("malformed", f"size {w}x{h}, payload {payload_len}/{total_len}")
    if len(data) < header_len + payload_len:
        raise StreamError("truncated", f"payload of {len(data) - header_len} bytes, "
                                       f"announced {payload_len}")
    if len(data) > header_len + payload_len:
        raise StreamError("malformed", "bytes after the payload")
    payload = data[header_len:]
    if zlib.crc32(payload) != crc:
        raise StreamError("crc_errors", "payload CRC mismatch")
    pose_valid = bool(flags & FLAG_POSE_VALID)
    if pose_valid and not all(map(math.isfinite, (px, py, pz, qw, qx, qy, qz))):
        raise StreamError("malformed", "non-finite pose")
    header = FrameHeader(frame_id=frame_id, sim_time_us=t_us, pose_valid=pose_valid,
                         camera_pos_enu=(px, py, pz), camera_q_wxyz=(qw, qx, qy, qz),
                         width_px=w, height_px=h, chunk_index=index, chunk_count=count,
                         payload_len=payload_len, total_len=total_len, crc32=crc)
    return header, payload


@dataclass
class _Pending:
    first: FrameHeader
    chunks: dict[int, bytes] = field(default_factory=dict)


def _behind(newest: int, frame_id: int) -> int:
    """How many frames ``frame_id`` is behind ``newest`` (u32 wrap-around)."""
    return (newest - frame_id) & 0xFFFFFFFF


class FrameAssembler:
    """Turns datagrams into complete frames; counts everything it rejects, never raises."""

    def __init__(self, *, decode: bool = True) -> None:
        self.decode = decode
        self.stats = StreamStats()
        self._pending: dict[int, _Pending] = {}
        self._newest: int | None = None  # newest frame id completed
        self._stale_run = 0

    def push(self, data: bytes) -> Frame | None:
        """Feed one datagram; returns the frame it completes, if any."""
        self.stats.datagrams += 1
        try:
            header, payload = decode_datagram(bytes(data))
        except StreamError as exc:
            setattr(self.stats, exc.kind, getattr(self.stats, exc.kind) + 1)
            return None
        fid = header.frame_id
        if self._newest is not None:
            behind = _behind(self._newest, fid)
            if behind == 0:
                self.stats.duplicates += 1
                return None
            if behind < _STALE_WINDOW:
                self._stale_run += 1
                if self._stale_run <= _RESTART_AFTER:
                    self.stats.stale += 1
                    return None
                self._newest = None  # a long run of "old" frames: the sender restarted
        self._stale_run = 0
        pending = self._pending.get(fid)
        if pending is None:
            pending = _Pending(header)
            self._pending[fid] = pending
            while len(self._pending) > _MAX_PENDING:
                del self._pending[next(iter(self._pending))]  # the first one started
                self.stats.incomplete += 1
        first = pending.first
        if (header.chunk_count, header.total_len, header.width_px, header.height_px) != (
                first.chunk_count, first.total_len, first.width_px, first.height_px):
            self.stats.malformed += 1
            return None
        if header.chunk_index in pending.chunks:
            self.stats.duplicates += 1
            return None
        pending.chunks[header.chunk_index] = payload
        if len(pending.chunks) < first.chunk_count:
            return None
        del self._pending[fid]
        jpeg = b"".join(pending.chunks[i] for i in range(first.chunk_count))
        if len(jpeg) != first.total_len:
            self.stats.malformed += 1
            return None
        # Frames that were still incomplete and are older than this one are abandoned.
        for k in [k for k in self._pending if _behind(fid, k) < _STALE_WINDOW]:
            del self._pending[k]
            self.stats.incomplete += 1
        self._newest = fid
        image = None
        if self.decode:
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            if image is None or image.shape[:2] != (first.height_px, first.width_px):
                self.stats.decode_errors += 1
                return None
        self.stats.frames += 1
        return Frame(header=first, jpeg=jpeg, image=image)


class FrameReceiver:
    """UDP receiver bound to host:port (127.0.0.1 by default); ``poll()`` never blocks.

    ``port=0`` binds a free port (see ``.port``).
    """

    def __init__(self, port: int, *, host: str = "127.0.0.1", decode: bool = True,
                 max_datagrams_per_poll: int = 512) -> None:
        self.assembler = FrameAssembler(decode=decode)
        self.max_datagrams_per_poll = max_datagrams_per_poll
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):  # the kernel may cap it; the default works too
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self._buf = bytearray(65_536)
        self.os_errors = 0

    @property
    def port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def stats(self) -> StreamStats:
        return self.assembler.stats

    def poll(self) -> Frame | None:
        """Drain what has arrived; return the newest complete frame, or None."""
        newest = None
        for _ in range(self.max_datagrams_per_poll):
            try:
                n = self._sock.recv_into(self._buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.os_errors += 1
                break
            frame = self.assembler.push(self._buf[:n])
            if frame is not None:
                newest = frame
        return newest

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> FrameReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FrameSender:
    """Non-blocking UDP sender of frame datagrams; counts what it could not send."""

    def __init__(self, *, host: str = "127.0.0.1", port: int = 5600) -> None:
        self.address = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.frames_sent = 0
        self.datagrams_sent = 0
        self.errors = 0

    def send(self, datagrams: list[bytes]) -> bool:
        """Send one frame's datagrams; False (and counted) if any could not be sent."""
        for d in datagrams:
            try:
                self._sock.sendto(d, self.address)
            except OSError:  # includes BlockingIOError: full buffer, the frame is dropped
                self.errors += 1
                return False
            self.datagrams_sent += 1
        self.frames_sent += 1
        return True

    def close(self) -> None:
        self._sock.close()
