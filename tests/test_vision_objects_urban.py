"""Objects on the conductor over the street world (scenario2_urban), rendered in the test.

The campaign over the street (``python -m lockstep.campaign --world scenario2_urban``)
missed small dark-brown debris on the bright wire: over the asphalt photograph its
colour is the ground's (a brown stain, dark asphalt), so the colour blobs beside the
wire either merged it with the stain into a weak, long blob (2026026) or saw only the
wire's own column change, a one-column line the opening removes (2026047). What gives
it away is on the wire itself: over its length the conductor is hidden and its core
is not the wire's colour (``object_kernels.wire_interruptions``). The dashed road
marking beside the line stays what it is: ground off the line.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from companion.vision import detect
from lockstep.campaign import RunSpec, build_world
from lockstep.vision_score import iou
from missions.camera import CameraModel
from missions.frames import quat_from_euler
from sitl.render import Renderer

# Campaign seeds (draw_specs(50, 50, 2026, "scenario2_urban")) the object scan missed:
# kind, size m, y m, brightness, noise, blur px.
MISSED = {
    2026026: ("debris", 0.1000, 0.6909, 1.1932, 0.97, 0.17),  # on a brown stain
    2026047: ("debris", 0.1173, 0.9153, 0.8612, 5.78, 0.13),  # the asphalt's colour
}
CLEAN = {2026050: (1.1021, 1.55, 1.26), 2026051: (0.3610, 2.98, 1.26)}  # brightness, noise, blur


@functools.cache
def _renderer(seed: int) -> Renderer:
    if seed in MISSED:
        kind, size, y, brightness, noise, blur = MISSED[seed]
        spec = RunSpec(seed=seed, object_kind=kind, object_size_m=size, object_y_m=y,
                       brightness=brightness, noise_std=noise, blur_px=blur,
                       world="scenario2_urban")
    else:
        brightness, noise, blur = CLEAN[seed]
        spec = RunSpec(seed=seed, object_kind=None, brightness=brightness, noise_std=noise,
                       blur_px=blur, world="scenario2_urban")
    return Renderer(build_world(spec), CameraModel())


def _level(y: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([1.2, y, 1.5]), quat_from_euler(0.0, 0.0, math.pi / 2)


@pytest.mark.parametrize("ahead_m", [0.3, 0.2])
@pytest.mark.parametrize("seed", list(MISSED))
def test_small_dark_debris_on_the_wire_over_asphalt_is_found_on_the_line(
        seed: int, ahead_m: float) -> None:
    """From where the protocol must confirm it (0.2-0.3 m ahead): one object on the line,
    where the truth is."""
    fr = _renderer(seed).render(*_level(MISSED[seed][2] - ahead_m), frame_id=3)
    o = fr.truth.objects[0]
    assert o.visible and o.fully_in_image
    det = detect(fr.image)
    on = [d for d in det.objects if d.on_line]
    assert len(on) == 1, det.objects
    d = on[0]
    box = (d.x - 0.5, d.y - 0.5, d.x + d.w - 0.5, d.y + d.h - 0.5)
    # The box is where the wire is interrupted: the debris's part that hangs beside the
    # 5 px conductor (drawn at its true width since the renderer's cylinders, 7-8 px of
    # flat band before) does not hide it and is outside the box (2026047 at 0.3 m: 0.39).
    assert iou(box, o.silhouette_bbox_px) >= 0.35, (box, o.silhouette_bbox_px)
    x0, y0, x1, y1 = o.silhouette_bbox_px
    assert x0 <= d.centre_px[0] <= x1 and y0 <= d.centre_px[1] <= y1


@pytest.mark.parametrize("seed", list(CLEAN))
def test_dashes_beside_the_line_are_never_objects_on_it(seed: int) -> None:
    """Along the inspected segment of a clean street: the dashed marking 0.4 m beside the
    wire (and the stains the wire crosses) give no object on the line."""
    renderer = _renderer(seed)
    seen_off = 0
    for i, y in enumerate(np.arange(0.0, 1.51, 0.25)):
        fr = renderer.render(*_level(float(y)), frame_id=i)
        det = detect(fr.image)
        assert det.objects_checked
        assert not [d for d in det.objects if d.on_line], (y, det.objects)
        seen_off += len(det.objects)
    # The dashes are there and seen (as ground off the line): the test sees what it claims.
    assert seen_off > 0
