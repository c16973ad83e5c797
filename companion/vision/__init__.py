"""Companion vision: the conductor and foreign objects in the downward camera's frames.

Pure functions and frozen results (tracker issue 5, "Vision"); no import of ``sitl``,
``gcs`` or ``lockstep``. The pipeline follows the paper's section 4.4:

    det = detect(image_bgr)                       # any resolution, no intrinsics
    det.lines[0]                                  # best conductor: x1, y1, x2, y2,
                                                  # rho_px, theta_rad, confidence
    det.objects                                   # x, y, w, h, on_line, confidence

    est = line_geometry(det.lines[0].line, camera, pos_enu, q_wxyz, line_height_m=0.6)
    est.lateral_offset_m, est.heading_error_rad   # signed, see geometry.py
    obj = object_geometry(det.objects[0], camera, pos_enu, q_wxyz, line=est)

    tracker = LineTracker()                       # temporal filter, "lost" after N
    track = tracker.update(detect(image, prior=tracker.prior,   # its polarity too
                                  prior_polarity=tracker.prior_polarity))
    debouncer = ObjectDebouncer()                 # confirmed after K of N frames
    confirmed = debouncer.update([obj, ...])

Modules: ``imageline`` (normal form, clipping), ``params`` (VisionParams), ``lines``
(Hough candidates, scoring, ranking), ``profiles`` (cross-profile ridge test and line
fit), ``objects`` (foreign objects in a band along the line), ``pipeline``
(``detect``), ``line_kernels`` and ``object_kernels`` (the compiled inner loops of the
cross-profile fit and of the object band; numba, cached in missions.numba_cache's
directory), ``components`` (compiled morphology and labelling, OpenCV's results),
``band_scan`` (one compiled scan of the object band), ``geometry`` (world quantities
from a pose), ``tracking`` (LineTracker, ObjectDebouncer), ``overlay`` (annotated
frames), ``sources`` (SITL stream and cv2.VideoCapture frame sources), ``__main__``
(CLI). Scoring against the renderer's truth needs the SITL, so it lives outside:
``lockstep.vision_score``.
"""

# ruff: noqa: E402 (the cache directory is set before the imports that load kernels)
from missions.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()  # see missions.numba_cache

from companion.vision.geometry import (
    DEFAULT_LINE_HEIGHT_M,
    LineEstimate,
    ObjectEstimate,
    line_geometry,
    object_geometry,
)
from companion.vision.imageline import ImageLine
from companion.vision.lines import DetectedLine
from companion.vision.objects import DetectedObject
from companion.vision.params import VisionParams
from companion.vision.pipeline import FrameDetections, detect
from companion.vision.tracking import (
    DebounceParams,
    LineTrack,
    LineTracker,
    ObjectDebouncer,
    ObjectTrack,
    TrackerParams,
    debounce_step,
    update_line_track,
)

__all__ = [
    "DEFAULT_LINE_HEIGHT_M",
    "DebounceParams",
    "DetectedLine",
    "DetectedObject",
    "FrameDetections",
    "ImageLine",
    "LineEstimate",
    "LineTrack",
    "LineTracker",
    "ObjectDebouncer",
    "ObjectEstimate",
    "ObjectTrack",
    "TrackerParams",
    "VisionParams",
    "debounce_step",
    "detect",
    "line_geometry",
    "object_geometry",
    "update_line_track",
]
