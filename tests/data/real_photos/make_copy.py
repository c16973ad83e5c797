"""How this folder was made from the two licensed sets (run once, by hand):

    python tests/data/real_photos/make_copy.py SOURCE_DIR

SOURCE_DIR holds ``ttpla-samples/`` (images/, cable_masks/, LICENSE) and
``yetgin-gerek-powerline-vl/`` (images/, labels.csv, LICENSE.txt) as distributed.
"""

from __future__ import annotations

import csv
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
TTPLA_WIDTH_PX = 960
YETGIN_PER_CLASS = 50


def main(src: Path) -> None:
    t_src, t_dst = src / "ttpla-samples", HERE / "ttpla"
    for sub in ("images", "cable_masks"):
        (t_dst / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(t_src / "LICENSE", t_dst / "LICENSE")
    for img_path in sorted((t_src / "images").glob("*.jpg")):
        img = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        mask = cv2.imread(str(t_src / "cable_masks" / f"{img_path.stem}.png"),
                          cv2.IMREAD_GRAYSCALE)
        h = round(img.shape[0] * TTPLA_WIDTH_PX / img.shape[1])
        small = cv2.resize(img, (TTPLA_WIDTH_PX, h), interpolation=cv2.INTER_AREA)
        # A downscaled pixel is wire if any of the pixels it covers was.
        m = cv2.resize(mask, (TTPLA_WIDTH_PX, h), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(t_dst / "images" / img_path.name), small,
                    [cv2.IMWRITE_JPEG_QUALITY, 92])
        cv2.imwrite(str(t_dst / "cable_masks" / f"{img_path.stem}.png"),
                    np.where(m > 0, 255, 0).astype(np.uint8))
    y_src, y_dst = src / "yetgin-gerek-powerline-vl", HERE / "yetgin_gerek"
    (y_dst / "images").mkdir(parents=True, exist_ok=True)
    shutil.copy(y_src / "LICENSE.txt", y_dst / "LICENSE.txt")
    rows = list(csv.DictReader((y_src / "labels.csv").open(newline="")))
    keep = ([r for r in rows if r["has_power_line"] == "1"][:YETGIN_PER_CLASS]
            + [r for r in rows if r["has_power_line"] == "0"][:YETGIN_PER_CLASS])
    with (y_dst / "labels.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "has_power_line"])
        for r in keep:
            shutil.copy(y_src / "images" / r["file"], y_dst / "images" / r["file"])
            w.writerow([r["file"], r["has_power_line"]])


if __name__ == "__main__":
    main(Path(sys.argv[1]))
