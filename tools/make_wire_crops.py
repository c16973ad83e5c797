"""Crops of masked photographs that a wire crosses: a masks folder at other zooms.

    python tools/make_wire_crops.py SOURCE_DIR OUT_DIR [--sample N --sample-width PX]

SOURCE_DIR is a masks folder as ``companion.vision.evaluate`` reads it (``images/`` and
``cable_masks/<stem>.png``: the TTPLA samples at 3840x2160). Every 16:9 window
``CROP_WIDTHS_PX`` wide on the wire-free tool's grid (``make_wirefree_crops``) that the
masked wires cross (wire pixels in at least ``CROSSING_FRAC`` of its columns or of its
rows) is written as ``OUT_DIR/images/<stem>_<width>_<x>_<y>.png`` at full resolution
(PNG, lossless) with its mask cropped likewise (``OUT_DIR/cable_masks/``).

Why: the TTPLA samples' nine frames are one zoom (a 3840 px frame, seen by the tests at
960 px: wires 1-4 px wide). The same scenes cropped and scaled are frames of closer
flights or narrower lenses (wires 2-15 px wide at 640 px), and their clutter (kerbs,
parking stripes, poles, insulator strings) fills more of the frame; a detector tuned on
the nine full frames can be scored, and its judge trained, on them.

``--sample N``: keep only N crops, spread over the source images (round robin, windows
that overlap none taken before first), downscaled to ``--sample-width`` (INTER_AREA,
JPEG quality 92), each mask downscaled likewise (INTER_AREA) and thresholded at > 0
(a pixel is wire if any pixel it covers was): a copy small enough for the tests.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.make_wirefree_crops import copy_licence, crop_parser, spread, windows

CROP_WIDTHS_PX = (1920, 1280, 960)
#: A window is crossed by a wire when wire pixels lie in at least this fraction of its
#: columns or of its rows (a wire's end or a corner clipped is not a crossing).
CROSSING_FRAC = 0.6


def wire_crops(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(width, x, y) of every window the mask's wires cross, the widths taken in turn
    (so that a sample spreads over the zooms too)."""
    h, w = mask.shape[:2]
    wire = mask > 0
    per_width = []
    for cw in CROP_WIDTHS_PX:
        ch = cw * 9 // 16
        per_width.append([])
        for x, y in windows(w, h, cw):
            win = wire[y:y + ch, x:x + cw]
            if max(win.any(axis=0).mean(), win.any(axis=1).mean()) >= CROSSING_FRAC:
                per_width[-1].append((cw, x, y))
    longest = max(map(len, per_width))
    return [c[i] for i in range(longest) for c in per_width if i < len(c)]


def main(argv: list[str] | None = None) -> int:
    a = crop_parser(__doc__).parse_args(argv)
    for sub in ("images", "cable_masks"):
        (a.out / sub).mkdir(parents=True, exist_ok=True)
    loaded: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    per_image: dict[str, list[tuple[int, int, int]]] = {}
    for path in sorted((a.source / "images").iterdir()):
        if path.suffix.lower() not in (".jpg", ".jpeg", ".png"):
            continue
        mask_path = a.source / "cable_masks" / f"{path.stem}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if img is None or mask is None:
            raise SystemExit(f"{path}: image or mask {mask_path} unreadable")
        if mask.shape != img.shape[:2]:
            raise SystemExit(f"{mask_path}: {mask.shape} is not the image's {img.shape[:2]}")
        loaded[path.stem] = (img, mask)
        per_image[path.stem] = wire_crops(mask)
    chosen = (spread(per_image, a.sample) if a.sample > 0
              else [(s, *c) for s in sorted(per_image) for c in per_image[s]])
    for stem, cw, x, y in chosen:
        img, mask = loaded[stem]
        ch = cw * 9 // 16
        crop, m = img[y:y + ch, x:x + cw], mask[y:y + ch, x:x + cw]
        name = f"{stem}_{cw}_{x}_{y}"
        if a.sample > 0:
            size = (a.sample_width, round(ch * a.sample_width / cw))
            crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
            m = cv2.resize(m, size, interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(a.out / "images" / f"{name}.jpg"), crop,
                        [cv2.IMWRITE_JPEG_QUALITY, 92])
        else:
            cv2.imwrite(str(a.out / "images" / f"{name}.png"), crop)
        cv2.imwrite(str(a.out / "cable_masks" / f"{name}.png"),
                    np.where(m > 0, 255, 0).astype(np.uint8))
    copy_licence(a.source, a.out)
    print(f"{len(chosen)} crops that a wire crosses, of {len(loaded)} images, in {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
