"""How wide and how flat the renderer's conductors look in ``make_render_frames``' frames.

    python tools/measure_render_widths.py [--frames 240 --seed 11]

Renders the same frames as ``tools/make_render_frames.py`` (same worlds, conditions and
poses for a seed) and measures each visible conductor's cross profile on the grey image
at 15 stations along its truth polyline (0.25 px steps, bilinear): the contrast against
the median of the profile beyond 1.5 widths + 2 px, its FWHM (the run around the centre
above half the peak contrast) and its core's flatness (standard deviation of the
contrast over the inner 60 % of the geometric width, over the peak: 0 is a flat top).
Medians per conductor (at least 5 stations with a peak of 8 grey levels or more). Prints
the geometric width f·d/z, the apparent width (FWHM) and the share of conductors wider
than 1.25 % of the image diagonal (``VisionParams.fine_trigger_width_frac``: what the
vision takes for a painted band or a pole), and the flatness.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import make_render_frames

from sitl.render import RenderedFrame, Renderer

STATIONS = 15
STEP_PX = 0.25
MIN_PEAK = 8.0


def _conductor_profile(grey: np.ndarray, poly: np.ndarray,
                       width_px: float) -> tuple[float, float] | None:
    """(FWHM px, flatness) of one conductor, medians over its stations; None if unmeasured."""
    h, w = grey.shape
    seg = np.diff(poly, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    ends = np.cumsum(lengths)
    if ends[-1] < 60.0:
        return None
    widths, flats = [], []
    off = np.arange(-3 * width_px - 4, 3 * width_px + 4 + 1e-9, STEP_PX)
    centre = len(off) // 2
    for s in np.linspace(0.15, 0.85, STATIONS) * ends[-1]:
        i = min(int(np.searchsorted(ends, s)), len(lengths) - 1)
        t = (s - (ends[i] - lengths[i])) / lengths[i]
        d = seg[i] / lengths[i]
        n = np.array([-d[1], d[0]])
        pts = (poly[i] + t * seg[i])[None] + off[:, None] * n[None]
        if (pts < 1).any() or (pts[:, 0] > w - 2).any() or (pts[:, 1] > h - 2).any():
            continue
        pts = pts.astype(np.float32)
        prof = cv2.remap(grey, pts[:, :1], pts[:, 1:], cv2.INTER_LINEAR)[:, 0]
        con = prof - np.median(prof[np.abs(off) > 1.5 * width_px + 2])
        core = np.abs(off) <= 0.5 * width_px
        con *= 1.0 if con[core].mean() >= 0 else -1.0
        peak = con[core].max()
        if peak < MIN_PEAK:
            continue
        above = con >= 0.5 * peak
        j = centre if above[centre] else int(np.flatnonzero(above)[
            np.argmin(np.abs(np.flatnonzero(above) - centre))])
        lo = hi = j
        while lo > 0 and above[lo - 1]:
            lo -= 1
        while hi < len(con) - 1 and above[hi + 1]:
            hi += 1
        widths.append((hi - lo + 1) * STEP_PX)
        flats.append(float(con[np.abs(off) <= 0.3 * width_px].std() / peak))
    if len(widths) < 5:
        return None
    return float(np.median(widths)), float(np.median(flats))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args(argv)
    frames: list[RenderedFrame] = []
    render = Renderer.render

    def keep(self: Renderer, *a: object, **k: object) -> RenderedFrame:
        fr = render(self, *a, **k)
        frames.append(fr)
        return fr

    Renderer.render = keep  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            make_render_frames.make(Path(tmp), args.frames, args.seed)
    finally:
        Renderer.render = render  # type: ignore[method-assign]
    geo, fwhm, flat = [], [], []
    diag = 0.0
    for fr in frames:
        grey = cv2.cvtColor(fr.image, cv2.COLOR_BGR2GRAY).astype(np.float32)
        diag = float(np.hypot(*grey.shape))
        for c in fr.truth.conductors if fr.truth else ():
            if c.visible and c.width_px and len(c.polyline_px) >= 2:
                m = _conductor_profile(grey, np.array(c.polyline_px), c.width_px)
                if m is not None:
                    geo.append(c.width_px)
                    fwhm.append(m[0])
                    flat.append(m[1])
    if not geo:
        print("no conductor measured", file=sys.stderr)
        return 1
    g, a, f = np.array(geo), np.array(fwhm), np.array(flat)
    cut = 0.0125 * diag
    print(f"{len(g)} conductors measured in {len(frames)} frames (seed {args.seed})")
    print(f"geometric width f*d/z: median {np.median(g):.2f} px; wider than {cut:.1f} px "
          f"(1.25 % of the diagonal) in {np.mean(g > cut):.0%}")
    print(f"apparent width (FWHM): median {np.median(a):.2f} px (p10 {np.percentile(a, 10):.2f}, "
          f"p90 {np.percentile(a, 90):.2f}); wider than {cut:.1f} px in {np.mean(a > cut):.0%}; "
          f"FWHM / geometric median {np.median(a / g):.2f}")
    print(f"core flatness (contrast std over the inner 60 % / peak; 0 = flat top): "
          f"median {np.median(f):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
