"""``python -m companion.vision.check_paint DIR``: leave-one-image-out check of the
painted-band and edge-rim thresholds on a folder with wire masks (``evaluate``'s format).

The plateau test's lower threshold (``VisionParams.marking_plateau_lo``) must sit above
every real bright wire's plateau ratio. For each image in turn, the threshold is
chosen from the OTHER images alone (the highest plateau ratio of their bright
candidates that are hits on the mask, measured with the test off, plus 0.1; the upper
one 0.4 above it) and the left-out image is scored with it. The sums over the images
are figures of a threshold never fitted to the image it scores: compare them with
``evaluate``'s at the default thresholds.

The edge-rim test's lower threshold (``VisionParams.rim_lo``) likewise: from the other
images alone, the highest edge rim (``lines.edge_rim``, on the image at the working
width) of their lines reported with the test off that are hits, times ``RIM_MARGIN``; the upper
one ``rim_hi - rim_lo`` above it.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from companion.vision.evaluate import (
    HIT_TOL_DIAG_FRAC,
    Sample,
    evaluate,
    is_hit,
    load_folder,
    mask_distance,
)
from companion.vision.lines import edge_rim, grey_f32
from companion.vision.paint import band_width_frac, measuring_image, plateau_ratios
from companion.vision.params import VisionParams
from companion.vision.pipeline import detect


def wire_ratios(sample: Sample, params: VisionParams) -> list[float]:
    """Plateau ratios of the bright candidates (confidence at least half min_confidence,
    the test off) that are hits on the sample's mask, where the test would measure."""
    img = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{sample.path}: cannot read image")
    h, w = img.shape[:2]
    off = replace(params, objects=False, marking_penalty=0.0)
    det = detect(img, off)
    dist = mask_distance(sample, (h, w))
    tol = HIT_TOL_DIAG_FRAC * math.hypot(w, h)
    grey, k = measuring_image(img, params)
    out = []
    for c in det.candidates:
        if (c.polarity > 0 and c.confidence >= 0.5 * params.min_confidence
                and is_hit(c.fit.segment, dist, tol)):
            r, fwhm = plateau_ratios(grey, np.array([c.fit.segment]) * k,
                                     half_range_px=params.marking_half_range_px)[0]
            if math.isfinite(r) and band_width_frac(fwhm, grey.shape[1], c.width_px,
                                                    w) <= params.marking_max_fwhm_frac:
                out.append(float(r))
    return out


#: The rim threshold chosen from the other images: this times their wires' highest rim.
RIM_MARGIN = 3.0


def wire_rims(sample: Sample, params: VisionParams) -> list[float]:
    """Edge rims of the lines reported with the rim test off that are hits on the
    sample's mask, measured as the test would: on the image at the working width
    (``max_width_px``)."""
    img = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{sample.path}: cannot read image")
    h, w = img.shape[:2]
    det = detect(img, replace(params, objects=False, rim_penalty=0.0))
    dist = mask_distance(sample, (h, w))
    tol = HIT_TOL_DIAG_FRAC * math.hypot(w, h)
    k = min(1.0, params.max_width_px / w)
    small = cv2.resize(img, (round(w * k), round(h * k)), interpolation=cv2.INTER_AREA)
    grey = grey_f32(small)
    out = []
    for c in det.lines:
        if is_hit(c.fit.segment, dist, tol):
            fit = replace(c.fit, segment=tuple(k * v for v in c.fit.segment),
                          width_px=k * c.fit.width_px)
            out.append(edge_rim(grey, fit))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m companion.vision.check_paint",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, metavar="DIR")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    params = VisionParams()
    try:
        samples = [s for s in load_folder(args.folder) if s.mask_path is not None and s.has_wire]
        if len(samples) < 2:
            raise ValueError(f"{args.folder}: needs at least two images with a wire mask")
        ratios = {s.path.name: wire_ratios(s, params) for s in samples}
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    top1 = hits = lines = 0
    for s in samples:
        others = [r for n, rs in ratios.items() if n != s.path.name for r in rs]
        lo = (max(others) if others else params.marking_plateau_lo - 0.1) + 0.1
        p = replace(params, marking_plateau_lo=lo, marking_plateau_hi=lo + 0.4)
        sc = evaluate([s], ("ours",), params=p)["ours"]
        top1, hits, lines = top1 + sc.top1_hits, hits + sc.hits, lines + sc.lines_on_masked
        print(f"{s.path.name}: lo {lo:.2f} (default {params.marking_plateau_lo}), top-1 hit "
              f"{sc.top1_hits}, hits {sc.hits} of {sc.lines_on_masked} lines")
    print(f"leave-one-image-out: top-1 {top1}/{len(samples)} = {top1 / len(samples):.2f}, "
          f"precision {hits}/{lines} = {hits / max(lines, 1):.2f}")
    rims = {s.path.name: wire_rims(s, params) for s in samples}
    span = params.rim_hi - params.rim_lo
    top1 = hits = lines = 0
    for s in samples:
        others = [r for n, rs in rims.items() if n != s.path.name for r in rs]
        lo = RIM_MARGIN * max(others) if others else params.rim_lo
        p = replace(params, rim_lo=lo, rim_hi=lo + span)
        sc = evaluate([s], ("ours",), params=p)["ours"]
        top1, hits, lines = top1 + sc.top1_hits, hits + sc.hits, lines + sc.lines_on_masked
        own = max(rims[s.path.name], default=0.0)
        print(f"{s.path.name}: rim_lo {lo:.2f} (default {params.rim_lo}; its wires' highest "
              f"rim {own:.2f}), top-1 hit {sc.top1_hits}, hits {sc.hits} of "
              f"{sc.lines_on_masked} lines")
    print(f"edge rim leave-one-image-out: top-1 {top1}/{len(samples)} = "
          f"{top1 / len(samples):.2f}, precision {hits}/{lines} = {hits / max(lines, 1):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
