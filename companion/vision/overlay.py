"""Annotated frames: detected lines with their confidence, object boxes with labels.

Reported lines are drawn in green (rank 1) and yellow (others), rejected candidates
(shadows, edges) thin in grey with their confidence; objects in red (on the line) or
orange (off the line); the tracked line, when given, in cyan. Sizes scale with the
image.
"""

from __future__ import annotations

import cv2
import numpy as np

from companion.vision.imageline import ImageLine
from companion.vision.pipeline import FrameDetections

_GREEN, _YELLOW, _GREY = (60, 220, 60), (0, 220, 255), (170, 170, 170)
_RED, _ORANGE, _CYAN = (40, 40, 230), (0, 140, 255), (255, 220, 0)


def _pt(x: float, y: float, shift: int = 4) -> tuple[int, int]:
    return round(x * (1 << shift)), round(y * (1 << shift))


def _text(img: np.ndarray, s: str, org: tuple[int, int], colour: tuple[int, int, int],
          scale: float) -> None:
    thick = max(1, round(scale * 2))
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2,
                cv2.LINE_AA)
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def _draw_line(img: np.ndarray, ln: ImageLine, colour: tuple[int, int, int],
               thickness: int) -> None:
    cv2.line(img, _pt(ln.x1, ln.y1), _pt(ln.x2, ln.y2), colour, thickness, cv2.LINE_AA, 4)


def draw_overlay(image_bgr: np.ndarray, det: FrameDetections, *,
                 track_line: ImageLine | None = None, candidates: bool = True) -> np.ndarray:
    """A copy of the frame with the detections drawn on it."""
    img = image_bgr.copy() if image_bgr.ndim == 3 else cv2.cvtColor(image_bgr,
                                                                      cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    scale = max(0.3, w / 900.0)
    thick = max(1, round(w / 320))
    reported = {id(d) for d in det.lines}
    if candidates:
        for d in det.candidates:
            if id(d) in reported:
                continue
            _draw_line(img, d.line, _GREY, 1)
            mx, my = 0.5 * (d.x1 + d.x2), 0.5 * (d.y1 + d.y2)
            tag = f"{d.confidence:.2f}" + (" shadow" if d.shadow_score > 0.5 else "")
            _text(img, tag, (int(mx) + 3, int(my) + 12), _GREY, 0.8 * scale)
    if track_line is not None:
        _draw_line(img, track_line, _CYAN, thick + 2)
    for rank, d in enumerate(det.lines, start=1):
        colour = _GREEN if rank == 1 else _YELLOW
        _draw_line(img, d.line, colour, thick)
        # Label near the upper end, inside the image.
        x = int(min(max(d.x1 + 4, 2), w - 60 * scale))
        y = int(min(max(d.y1 + 14 * scale + 4, 12), h - 4))
        _text(img, f"#{rank} {d.confidence:.2f}", (x, y), colour, scale)
    for o in det.objects:
        colour = _RED if o.on_line else _ORANGE
        cv2.rectangle(img, (o.x, o.y), (o.x + o.w - 1, o.y + o.h - 1), colour, thick)
        label = f"{'on' if o.on_line else 'off'} line {o.confidence:.2f}"
        _text(img, label, (o.x, max(10, o.y - 3)), colour, scale)
    return img
