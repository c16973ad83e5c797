"""An object on the conductor ends where the wire is seen again, whatever the ground.

Campaign seed 2026051 (``draw_specs(200, 200, 2026)[51]``, a 0.24 m bird nest) hovered
4.7 cm short of the nest: over the hover its box alternated between the nest (56 px) and
the nest with ~30 px of a lighter patch of grass below it, which the colour mask joined
to it (the patch is in the ground texture, the wire drawn over it). The box's centre is
the hover point. The wire runs visible through the patch, so that part is ground, not
the object: an on-line detection is kept to the rows over which the conductor is
hidden, and its blurred or narrow ends (``band_scan._components``,
``object_kernels.object_rows``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from companion.vision import detect, line_geometry, object_geometry
from companion.vision.object_kernels import hidden_run, object_rows
from lockstep.campaign import RunSpec, build_world
from missions.camera import CameraModel
from missions.frames import quat_from_euler
from sitl.render import Renderer

# Seed 2026051's object and image conditions (rounded).
NEST = RunSpec(seed=2026051, object_kind="bird_nest", object_size_m=0.2427,
               object_y_m=0.5578, brightness=0.772, noise_std=5.03, blur_px=0.199)
# The QVGA band pixel is 4 image pixels: the box's ends within 1.5 of them of the truth.
END_TOL_PX = 6.0


@functools.cache
def _renderer() -> Renderer:
    return Renderer(build_world(NEST), CameraModel())


# Level over the line at 1.5 m, around the hover point: frames in which the box took
# 23-31 px of the grass patch below the nest (centre 6-15 px off, 2.3-5.8 cm along).
@pytest.mark.parametrize(("y", "frame_id"), [(0.55, 1), (0.58, 1), (0.60, 0), (0.62, 0)])
def test_the_nest_box_ends_where_the_nest_ends(y: float, frame_id: int) -> None:
    pos, q = np.array([1.2, y, 1.5]), quat_from_euler(0.0, 0.0, math.pi / 2)
    r = _renderer()
    fr = r.render(pos, q, frame_id=frame_id)
    t = fr.truth.objects[0]
    assert t.visible and t.fully_in_image
    det = detect(fr.image)
    (d,) = det.objects
    assert d.on_line
    _, v0, _, v1 = t.silhouette_bbox_px
    # The line runs down the image (yaw 90 deg): along it is v.
    assert abs(d.y - 0.5 - v0) <= END_TOL_PX and abs(d.y + d.h - 0.5 - v1) <= END_TOL_PX, (
        f"box v {d.y - 0.5:.1f}..{d.y + d.h - 0.5:.1f}, truth {v0:.1f}..{v1:.1f}")
    assert d.centre_px[1] == pytest.approx(t.centre_px[1], abs=4.0)
    # Where the hover goes: the nest's position along the line.
    est = object_geometry(d, r.camera, pos, q, line=line_geometry(det.lines[0].line,
                                                                   r.camera, pos, q))
    assert est is not None and est.on_line
    assert est.position_enu[1] == pytest.approx(NEST.object_y_m, abs=0.02)


def _labels(widths: list[int], c_mid: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """One component (label 1) with the given width per row, centred on c_mid, and its
    box (bx, by, bw, bh, area)."""
    lab = np.zeros((len(widths), 2 * c_mid + 1), np.int32)
    for r, w in enumerate(widths):
        lab[r, c_mid - w // 2:c_mid - w // 2 + w] = 1
    rows = np.flatnonzero(lab.any(axis=1))
    cols = np.flatnonzero(lab.any(axis=0))
    box = np.array([cols[0], rows[0], cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1,
                    int(lab.sum())], np.int64)
    return lab, box


def test_object_rows_stop_where_the_outline_widens_again() -> None:
    # A nest (rows 2..12, hidden 3..11) and a patch of ground below it (13..19).
    widths = [0, 0, 5, 9, 11, 13, 13, 13, 13, 11, 9, 7, 5, 7, 11, 13, 13, 13, 11, 9]
    lab, box = _labels(widths)
    hidden = np.zeros(len(widths), np.bool_)
    hidden[3:12] = True
    hidden[7] = False  # a twig across the wire: a ridge of its own, bridged
    hidden[16] = True  # a dark tuft in the patch, away from the run
    assert hidden_run(hidden, 2, 19, 2) == (3, 11, 8)
    # One row past the run for the blurred edge (2 and 12), then 13 widens: ground.
    assert object_rows(lab, 1, box, 3, 11, 2) == (2, 12)


def test_object_rows_keep_a_narrow_end_and_a_flat_edge() -> None:
    # A kite's tip narrowing past the hidden run (the wire's ridge survives beside it)
    # at the top; a flat edge at the bottom (its blurred row is as wide as the object).
    widths = [3, 5, 7, 9, 11, 11, 11, 11, 11, 11]
    lab, box = _labels(widths)
    assert object_rows(lab, 1, box, 3, 8, 2) == (1, 9)
    # At most max_extra rows past the run.
    assert object_rows(lab, 1, box, 4, 8, 2) == (2, 9)
    assert object_rows(lab, 1, box, 4, 8, 3) == (1, 9)
