"""Camera frame datagrams: round trip, rejection of bad input, UDP on loopback."""

from __future__ import annotations

import math
import struct
import time
import zlib

import cv2
import numpy as np
import pytest

from missions.camera_stream import (
    HEADER,
    HEADER_LEN,
    MAX_DATAGRAM_BYTES,
    FrameAssembler,
    FrameReceiver,
    FrameSender,
    encode_frame,
)
from missions.frames import quat_from_euler
from missions.world import load_world, world_path
from sitl.frame_streamer import FrameStreamer
from sitl.render import Renderer

POS = np.array([1.2, 0.75, 1.5])
Q = np.array([0.0, 1.0, 0.0, 0.0])


def _image(w: int = 320, h: int = 240, *, seed: int = 0, noise: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if noise:
        return rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    img = np.zeros((h, w, 3), np.uint8)
    cv2.circle(img, (w // 3, h // 2), h // 4, (40, 200, 90), -1)
    cv2.line(img, (w // 2, 0), (w // 2, h - 1), (180, 180, 180), 5)
    return img


def _header_fields(datagram: bytes) -> list:
    return list(HEADER.unpack_from(datagram))


def _repack(datagram: bytes, **changes: object) -> bytes:
    names = ["magic", "version", "flags", "header_len", "frame_id", "t_us", "px", "py", "pz",
             "qw", "qx", "qy", "qz", "w", "h", "index", "count", "payload_len", "total_len",
             "crc"]
    values = dict(zip(names, _header_fields(datagram), strict=True))
    values.update(changes)
    return HEADER.pack(*(values[n] for n in names)) + datagram[HEADER_LEN:]


def test_round_trip_header_and_image() -> None:
    img = _image()
    (dgram,) = encode_frame(img, frame_id=7, sim_time_us=12_345_678, camera_pos_enu=POS,
                            camera_q_wxyz=Q)
    assert len(dgram) <= MAX_DATAGRAM_BYTES
    asm = FrameAssembler()
    frame = asm.push(dgram)
    assert frame is not None
    h = frame.header
    assert (h.frame_id, h.sim_time_us, h.width_px, h.height_px) == (7, 12_345_678, 320, 240)
    assert h.pose_valid
    assert h.camera_pos_enu == pytest.approx(tuple(POS), abs=1e-6)  # f32 on the wire
    assert h.camera_q_wxyz == pytest.approx(tuple(Q), abs=1e-7)
    assert frame.sim_time_s == pytest.approx(12.345678)
    # The receiver decodes exactly the JPEG that was sent.
    sent_jpeg = dgram[HEADER_LEN:]
    assert frame.jpeg == sent_jpeg
    assert np.array_equal(frame.image, cv2.imdecode(np.frombuffer(sent_jpeg, np.uint8), 1))
    psnr = cv2.PSNR(frame.image, img)
    assert psnr > 30.0
    assert asm.stats.frames == 1 and asm.stats.rejected == 0


def test_no_pose_flag() -> None:
    (dgram,) = encode_frame(_image(), frame_id=1, sim_time_us=0)
    frame = FrameAssembler().push(dgram)
    assert frame is not None and not frame.header.pose_valid


def test_quality_steps_down_then_chunks() -> None:
    noisy = _image(640, 480, noise=True)  # incompressible: ~ 0.5 MB at quality 85
    dgrams = encode_frame(noisy, frame_id=3, sim_time_us=1, camera_pos_enu=POS,
                          camera_q_wxyz=Q)
    assert len(dgrams) > 1
    assert all(len(d) <= MAX_DATAGRAM_BYTES for d in dgrams)
    total = sum(len(d) - HEADER_LEN for d in dgrams)
    q40 = len(cv2.imencode(".jpg", noisy, [cv2.IMWRITE_JPEG_QUALITY, 40])[1])
    assert total == q40  # stepped down to the minimum quality before chunking
    # Chunks may arrive in any order.
    asm = FrameAssembler()
    order = np.random.default_rng(1).permutation(len(dgrams))
    out = [asm.push(dgrams[i]) for i in order]
    assert all(f is None for f in out[:-1]) and out[-1] is not None
    assert out[-1].image.shape == (480, 640, 3)
    # A mid-size image that fits at a lower quality is stepped down, not chunked.
    mid = cv2.GaussianBlur(_image(480, 360, noise=True, seed=2), (0, 0), 0.6)
    sizes = {q: len(cv2.imencode(".jpg", mid, [cv2.IMWRITE_JPEG_QUALITY, q])[1])
             for q in (85, 70, 55, 40)}
    fitting = [q for q in (85, 70, 55, 40) if sizes[q] <= MAX_DATAGRAM_BYTES - HEADER_LEN]
    dg = encode_frame(mid, frame_id=4, sim_time_us=1)
    if fitting:
        assert len(dg) == 1 and len(dg[0]) - HEADER_LEN == sizes[fitting[0]]


def _valid() -> bytes:
    return encode_frame(_image(), frame_id=10, sim_time_us=5, camera_pos_enu=POS,
                        camera_q_wxyz=Q)[0]


BAD = {
    "empty": (lambda d: b"", "truncated"),
    "short": (lambda d: d[:20], "truncated"),
    "bad magic": (lambda d: b"XXXX" + d[4:], "malformed"),
    "wrong version": (lambda d: d[:4] + bytes([9]) + d[5:], "wrong_version"),
    "truncated payload": (lambda d: d[:-100], "truncated"),
    "extra bytes": (lambda d: d + b"\0\0", "malformed"),
    "crc": (lambda d: d[:-1] + bytes([d[-1] ^ 0xFF]), "crc_errors"),
    "oversized": (lambda d: d + bytes(MAX_DATAGRAM_BYTES), "oversized"),
    "huge total": (lambda d: _repack(d, total_len=1 << 30), "oversized"),
    "chunk index": (lambda d: _repack(d, index=3, count=2), "malformed"),
    "zero chunks": (lambda d: _repack(d, count=0), "malformed"),
    "header_len": (lambda d: _repack(d, header_len=60), "malformed"),
    "nan pose": (lambda d: _repack(d, px=math.nan), "malformed"),
    "zero size": (lambda d: _repack(d, w=0), "malformed"),
    "not a jpeg": (lambda d: _repack(d[:HEADER_LEN] + b"x" * (len(d) - HEADER_LEN),
                                     crc=zlib.crc32(b"x" * (len(d) - HEADER_LEN))),
                   "decode_errors"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_datagram_is_rejected_and_counted(case: str) -> None:
    mutate, counter = BAD[case]
    asm = FrameAssembler()
    assert asm.push(mutate(_valid())) is None
    assert getattr(asm.stats, counter) == 1
    assert asm.stats.frames == 0
    # The assembler keeps working afterwards.
    assert asm.push(encode_frame(_image(), frame_id=11, sim_time_us=6)[0]) is not None


def test_stale_duplicate_and_restart() -> None:
    asm = FrameAssembler(decode=False)
    dg = {i: encode_frame(_image(64, 48), frame_id=i, sim_time_us=i)[0] for i in range(200)}
    assert asm.push(dg[150]) is not None
    assert asm.push(dg[150]) is None and asm.stats.duplicates == 1
    assert asm.push(dg[149]) is None and asm.stats.stale == 1
    assert asm.push(dg[151]) is not None
    # A sender that restarts from frame 0 is accepted after a run of stale datagrams.
    got = [asm.push(dg[i]) for i in range(100)]
    first = next(i for i, f in enumerate(got) if f is not None)
    assert 60 <= first <= 70
    assert all(f is not None for f in got[first:])


def test_incomplete_frame_is_dropped_when_a_newer_one_completes() -> None:
    asm = FrameAssembler()
    big = encode_frame(_image(640, 480, noise=True), frame_id=1, sim_time_us=1)
    assert len(big) > 1
    assert asm.push(big[0]) is None
    assert asm.push(encode_frame(_image(), frame_id=2, sim_time_us=2)[0]) is not None
    assert asm.stats.incomplete == 1
    assert asm.push(big[1]) is None and asm.stats.stale == 1


def test_fuzz_never_raises() -> None:
    rng = np.random.default_rng(123)
    valid = _valid()
    asm = FrameAssembler()
    for i in range(2000):
        if i % 2:
            data = bytes(rng.integers(0, 256, size=int(rng.integers(0, 200)), dtype=np.uint8))
        else:
            arr = np.frombuffer(valid, np.uint8).copy()
            pos = rng.integers(0, HEADER_LEN + 16, size=3)
            arr[pos] = rng.integers(0, 256, size=3, dtype=np.uint8)
            data = arr.tobytes()[: int(rng.integers(1, len(valid) + 1))]
        asm.push(data)
    s = asm.stats
    assert s.datagrams == 2000
    assert s.frames + s.rejected + s.decode_errors + s.incomplete >= 1990


def test_udp_round_trip_on_loopback() -> None:
    with FrameReceiver(0) as rx:
        sender = FrameSender(port=rx.port)
        try:
            img = _image()
            for fid in range(3):
                assert sender.send(encode_frame(img, frame_id=fid, sim_time_us=fid * 33_333,
                                                camera_pos_enu=POS, camera_q_wxyz=Q))
            sender.send([b"garbage, not a frame"])
            frames = []
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and rx.stats.datagrams < 4:
                f = rx.poll()
                if f is not None:
                    frames.append(f)
                time.sleep(0.005)
            assert rx.stats.datagrams == 4
            assert frames and frames[-1].frame_id == 2  # poll returns the newest
            assert frames[-1].header.camera_pos_enu == pytest.approx(tuple(POS), abs=1e-6)
            assert rx.stats.frames == 3 and rx.stats.malformed == 1
            assert rx.poll() is None  # nothing left: returns at once
        finally:
            sender.close()


def _wait_for_frame(rx: FrameReceiver, frame_id: int, *, timeout_s: float = 10.0):
    """Poll until frame ``frame_id`` is complete (loopback delivers at once; the timeout
    only bounds a failure)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = rx.poll()
        if frame is not None:
            assert frame.frame_id == frame_id, (frame.frame_id, frame_id)
            return frame
        time.sleep(0.001)
    raise AssertionError(f"frame {frame_id} never arrived ({rx.stats})")


def test_frame_streamer_follows_simulated_time() -> None:
    world = load_world(world_path("scenario2"))
    q = quat_from_euler(0.0, 0.0, math.pi / 2)
    with FrameReceiver(0, decode=True) as rx:
        streamer = FrameStreamer(Renderer(world), port=rx.port, fps=30.0)
        sent = 0
        received = []
        for step in range(1000):  # 1 s of simulated time at 1 kHz
            t = step * 1e-3
            if streamer.maybe_send(t, np.array([1.2, 0.2 + 0.2 * t, 1.5]), q):
                sent += 1
                # the simulation waits for each frame, as a lockstep consumer would: then
                # poll() (the newest frame only) sees every one of them
                frame = _wait_for_frame(rx, sent - 1)
                received.append(frame)
    assert sent == 30 and streamer.stats.frames_sent == 30
    ids = [f.frame_id for f in received]
    assert ids == list(range(30))
    assert rx.stats.frames == 30 and rx.stats.rejected == 0
    times = [f.sim_time_s for f in received]
    assert all(abs(t * 30 - round(t * 30)) < 0.031 for t in times)  # on the 1/30 s grid
    # A long step (the SITL was paused) sends one frame, not a burst.
    assert streamer.maybe_send(5.0, POS, q)
    assert not streamer.maybe_send(5.001, POS, q)
    assert streamer.stats.frames_skipped > 100
    # Bad input is counted, never raised.
    assert not streamer.maybe_send(math.nan, POS, q)
    assert not streamer.maybe_send(6.0, np.array([np.nan, 0.0, 1.0]), q)
    assert streamer.stats.bad_poses == 2
    # The simulated clock going back (a reset) restarts the schedule.
    assert streamer.maybe_send(0.0, POS, q)
    streamer.close()


def test_sender_counts_errors_without_raising() -> None:
    sender = FrameSender(port=9)  # discard port: nothing listens, UDP does not care
    sender.close()
    assert not sender.send([b"x"])
    assert sender.errors == 1


def test_encode_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        encode_frame(np.zeros((10, 10), np.float32), frame_id=0, sim_time_us=0)
    with pytest.raises(ValueError):
        encode_frame(_image(), frame_id=0, sim_time_us=0, camera_pos_enu=np.array([np.nan] * 3),
                     camera_q_wxyz=Q)
    assert struct.calcsize("<4sBBHIQ3f4fHHHHIII") == HEADER_LEN == 68
