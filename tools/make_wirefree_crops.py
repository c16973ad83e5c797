"""Wire-free crops of masked photographs: a presence-label folder of images without a wire.

    python tools/make_wirefree_crops.py SOURCE_DIR OUT_DIR [--sample N --sample-width PX]

SOURCE_DIR is a masks folder as ``companion.vision.evaluate`` reads it (``images/`` and
``cable_masks/<stem>.png``: the TTPLA samples at 3840x2160). Every window of 16:9 and
``CROP_WIDTHS_PX`` wide, on a grid of ``GRID_STEP_PX`` (half a 960 px
window), that lies at least ``CLEARANCE_PX`` from every masked wire pixel is written
as ``OUT_DIR/images/<stem>_<width>_<x>_<y>.png`` at full resolution (PNG, lossless), and
listed in ``OUT_DIR/labels.csv`` with ``has_power_line`` 0. What is left in them is the
ground of an urban inspection flight: road markings, kerbs, roofs' parapets, poles,
cars, the wires' shadows whose casters are out of the crop: the false-alarm rate on them
is the detector's on big frames of such ground.

``--sample N``: keep only N crops, spread over the source images (round robin over the
images, non-overlapping windows first), downscaled to ``--sample-width`` (INTER_AREA)
and written as JPEG (quality 92): a copy small enough for the repository's tests.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

import cv2
import numpy as np

CROP_WIDTHS_PX = (1280, 960)
#: Distance (source pixels) a crop keeps from any masked wire pixel (the masks' polygons
#: are hand drawn: a wire's blurred edge can reach a few pixels beyond them).
CLEARANCE_PX = 20
#: Grid steps (x, y) of the windows' corners, in source pixels (half a 960 px window:
#: neighbours at a finer step share most of their pixels, and their verdicts).
GRID_STEP_PX = (480, 360)


def windows(width: int, height: int, crop_w: int) -> list[tuple[int, int]]:
    """Top-left corners of the crop_w x 9/16 crop_w windows on the GRID_STEP_PX grid."""
    crop_h = crop_w * 9 // 16
    sx, sy = GRID_STEP_PX
    return [(x, y) for y in range(0, height - crop_h + 1, sy)
            for x in range(0, width - crop_w + 1, sx)]


def wire_free_crops(img: np.ndarray, mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(width, x, y) of every window clear of the mask by CLEARANCE_PX."""
    h, w = img.shape[:2]
    if mask.shape != (h, w):
        mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST)
    k = 2 * CLEARANCE_PX + 1
    near = cv2.dilate((mask > 0).astype(np.uint8),
                      cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    integral = cv2.integral(near)
    out = []
    for cw in CROP_WIDTHS_PX:
        ch = cw * 9 // 16
        for x, y in windows(w, h, cw):
            s = (integral[y + ch, x + cw] - integral[y, x + cw] - integral[y + ch, x]
                 + integral[y, x])
            if s == 0:
                out.append((cw, x, y))
    return out


def spread(per_image: dict[str, list[tuple[int, int, int]]],
            n: int) -> list[tuple[str, int, int, int]]:
    """n crops, round robin over the images, each one overlapping none taken before it
    where possible."""
    taken: list[tuple[str, int, int, int]] = []

    def overlaps(stem: str, c: tuple[int, int, int]) -> bool:
        cw, x, y = c
        return any(s == stem and x < x2 + w2 and x2 < x + cw and y < y2 + w2 * 9 // 16
                   and y2 < y + cw * 9 // 16 for s, w2, x2, y2 in taken)

    for allow_overlap in (False, True):
        progress = True
        while len(taken) < n and progress:
            progress = False
            for stem in sorted(per_image):
                for c in per_image[stem]:
                    if (stem, *c) in taken or (not allow_overlap and overlaps(stem, c)):
                        continue
                    taken.append((stem, *c))
                    progress = True
                    break
                if len(taken) >= n:
                    break
    return taken


def crop_parser(doc: str) -> argparse.ArgumentParser:
    """The crop tools' command line: SOURCE_DIR OUT_DIR [--sample N --sample-width PX]."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("source", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--sample", type=int, default=0, help="keep only N crops (downscaled)")
    ap.add_argument("--sample-width", type=int, default=640)
    return ap


def copy_licence(source: Path, out: Path) -> None:
    """The source folder's LICENSE beside the crops (they are its work, changed)."""
    lic = source / "LICENSE"
    if lic.exists():
        shutil.copy(lic, out / "LICENSE")


def main(argv: list[str] | None = None) -> int:
    a = crop_parser(__doc__).parse_args(argv)
    (a.out / "images").mkdir(parents=True, exist_ok=True)
    images = {p.stem: p for p in sorted((a.source / "images").iterdir())
              if p.suffix.lower() in (".jpg", ".jpeg", ".png")}
    loaded: dict[str, np.ndarray] = {}
    per_image: dict[str, list[tuple[int, int, int]]] = {}
    for stem, path in images.items():
        mask_path = a.source / "cable_masks" / f"{stem}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if img is None or mask is None:
            raise SystemExit(f"{path}: image or mask {mask_path} unreadable")
        loaded[stem] = img
        per_image[stem] = wire_free_crops(img, mask)
    chosen = (spread(per_image, a.sample) if a.sample > 0
              else [(s, *c) for s in sorted(per_image) for c in per_image[s]])
    with (a.out / "labels.csv").open("w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["file", "has_power_line"])
        for stem, cw, x, y in chosen:
            crop = loaded[stem][y:y + cw * 9 // 16, x:x + cw]
            if a.sample > 0:
                sh = round(crop.shape[0] * a.sample_width / crop.shape[1])
                crop = cv2.resize(crop, (a.sample_width, sh), interpolation=cv2.INTER_AREA)
                name = f"{stem}_{cw}_{x}_{y}.jpg"
                cv2.imwrite(str(a.out / "images" / name), crop, [cv2.IMWRITE_JPEG_QUALITY, 92])
            else:
                name = f"{stem}_{cw}_{x}_{y}.png"
                cv2.imwrite(str(a.out / "images" / name), crop)
            wr.writerow([name, 0])
    copy_licence(a.source, a.out)
    print(f"{len(chosen)} wire-free crops of {len(images)} images in {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
