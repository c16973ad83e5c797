"""Streams rendered camera frames over UDP on the simulated clock.

The SITL main loop calls ``maybe_send(sim_time_s, pos_enu, q_wxyz)`` every physics step;
a frame is rendered and sent whenever the next 1/fps of SIMULATED time is due, so the
stream follows ``--speedup`` (30 fps of sim time is 300 frames per wall second at 10x).
Frame k is due at k/fps after the first call. A step that skips several due times sends
one frame (the current pose) and moves on, rather than a burst. Nothing here blocks or
raises into the caller: bad poses, render failures and send failures are counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from missions.camera import camera_pose_enu, camera_q_wxyz
from missions.camera_stream import FrameSender, encode_frame
from sitl.render import RenderedFrame, Renderer


@dataclass
class StreamerStats:
    frames_sent: int = 0
    frames_skipped: int = 0  # due times passed over within one (long) step
    bad_poses: int = 0
    render_errors: int = 0
    send_errors: int = 0


class FrameStreamer:
    """Renders and sends frames at ``fps`` of simulated time to host:port."""

    def __init__(self, renderer: Renderer, *, host: str = "127.0.0.1", port: int = 5600,
                 fps: float | None = None) -> None:
        self.renderer = renderer
        self.fps = float(fps if fps is not None else renderer.camera.fps)
        if not (math.isfinite(self.fps) and self.fps > 0.0):
            raise ValueError(f"fps must be > 0, got {fps}")
        # Frames are rendered in the caller's loop (the SITL's physics loop): its kernels
        # compile now, not at the first frame with a wire in view (Renderer.warm_up).
        renderer.warm_up()
        self.sender = FrameSender(host=host, port=port)
        self.stats = StreamerStats()
        self.last_frame: RenderedFrame | None = None
        self._t0: float | None = None
        self._next_k = 0
        self._frame_id = 0

    def maybe_send(self, sim_time_s: float, pos_enu: np.ndarray, q_wxyz: np.ndarray) -> bool:
        """Render and send a frame if one is due at ``sim_time_s``; True if one was sent."""
        if not math.isfinite(sim_time_s):
            self.stats.bad_poses += 1
            return False
        if self._t0 is None or sim_time_s < self._t0 + (self._next_k - 1) / self.fps:
            # First call, or the clock went back (a SITL reset): restart the schedule.
            self._t0, self._next_k = sim_time_s, 0
        due = self._t0 + self._next_k / self.fps
        if sim_time_s + 1e-9 < due:
            return False
        k_now = math.floor((sim_time_s - self._t0) * self.fps + 1e-9)
        self.stats.frames_skipped += max(0, k_now - self._next_k)
        self._next_k = k_now + 1
        return self._send(sim_time_s, pos_enu, q_wxyz)

    def _send(self, sim_time_s: float, pos_enu: np.ndarray, q_wxyz: np.ndarray) -> bool:
        try:
            frame = self.renderer.render(pos_enu, q_wxyz, frame_id=self._frame_id,
                                         time_s=sim_time_s, with_truth=False)
        except ValueError:
            self.stats.bad_poses += 1
            return False
        except Exception:  # a camera fault must never stop the vehicle
            self.stats.render_errors += 1
            return False
        truth = frame.truth
        if truth is not None:
            cam_pos, cam_q = np.array(truth.camera_pos_enu), np.array(truth.camera_q_wxyz)
        else:
            cam_pos, _ = camera_pose_enu(pos_enu, q_wxyz, self.renderer.camera)
            cam_q = camera_q_wxyz(q_wxyz, self.renderer.camera)
        try:
            datagrams = encode_frame(frame.image, frame_id=self._frame_id,
                                     sim_time_us=round(sim_time_s * 1e6),
                                     camera_pos_enu=cam_pos, camera_q_wxyz=cam_q)
        except ValueError:
            self.stats.render_errors += 1
            return False
        self._frame_id = (self._frame_id + 1) & 0xFFFFFFFF
        self.last_frame = frame
        if not self.sender.send(datagrams):
            self.stats.send_errors += 1
            return False
        self.stats.frames_sent += 1
        return True

    def close(self) -> None:
        self.sender.close()
