"""Are two versions of the vision the same? For speed work that must change no output.

Renders 1500 frames (Scenario 2's inspection leg, clean, as bundled, low light, all
adverse; and a random sweep of poses over the whole leg), runs the tracked path
(``detect`` with the tracker's prior) and the full-frame ``detect`` on them, and writes
the repr of every result (every field of every line, object and candidate, and the
tracker's prior) to a JSON file. Run it in two checkouts and compare:

    cd old && .venv/bin/python tools/vision_equivalence.py save /tmp/old.json
    cd new && .venv/bin/python tools/vision_equivalence.py compare /tmp/old.json

``compare`` prints "identical (N outputs)" or the first differences, and exits 1 on any.
Renderer changes show up here too (the frames are rendered by the checkout running it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.common import condition_worlds, poses  # noqa: E402
from companion.vision import LineTracker, VisionParams, detect  # noqa: E402
from missions.frames import quat_from_euler  # noqa: E402
from sitl.render import Renderer  # noqa: E402


def frame_sets() -> dict[str, list[np.ndarray]]:
    worlds = condition_worlds()
    sets = {}
    for name, world in worlds.items():
        r = Renderer(world)
        sets[name] = [r.render(p, q, frame_id=i, with_truth=False).image
                      for i, (p, q) in enumerate(poses(300))]
    rng = np.random.default_rng(5)
    r = Renderer(worlds["scenario2"])
    sweep = []
    for i in range(300):
        pos = np.array([1.2 + rng.uniform(-0.3, 0.3), -0.5 + 8.0 * i / 299,
                        rng.uniform(1.0, 2.5)])
        q = quat_from_euler(rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08),
                            math.pi / 2 + rng.uniform(-0.3, 0.3))
        sweep.append(r.render(pos, q, frame_id=i, with_truth=False).image)
    sets["sweep"] = sweep
    return sets


def outputs() -> dict[str, list[str]]:
    params = VisionParams()
    out = {}
    for name, images in frame_sets().items():
        tracker = LineTracker()
        tracked = []
        for image in images:
            det = detect(image, params, prior=tracker.prior)
            tracker.update(det)
            tracked += [repr(det), repr(tracker.prior)]
        out[f"{name}/tracked"] = tracked
        out[f"{name}/full"] = [repr(detect(image, params)) for image in images[::3]]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=("save", "compare"))
    parser.add_argument("path", type=Path)
    args = parser.parse_args()
    new = outputs()
    if args.command == "save":
        args.path.write_text(json.dumps(new))
        print(f"saved {sum(map(len, new.values()))} outputs to {args.path}")
        return 0
    ref = json.loads(args.path.read_text())
    if ref.keys() != new.keys():
        print(f"different frame sets: {sorted(ref)} vs {sorted(new)}")
        return 1
    differ = [(key, i, a, b) for key in ref
              for i, (a, b) in enumerate(zip(ref[key], new[key], strict=True)) if a != b]
    for key, i, a, b in differ[:3]:
        print(f"{key} #{i}:\n  was {a[:300]}\n  now {b[:300]}")
    n = sum(map(len, ref.values()))
    print(f"{len(differ)} of {n} outputs differ" if differ else f"identical ({n} outputs)")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
