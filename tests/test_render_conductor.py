"""Conductors drawn as lit cylinders: projected width, exact area coverage, shaded profile.

The coverage of every pixel is measured, not assumed: the same conductor is drawn on a
black and on a grey image, and ``out = c·wire + (1 - c)·background`` gives
``c = 1 - (out_grey - out_black) / grey``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import load_world, world_path
from sitl import render_conductor as rc
from sitl.render import Renderer

CAMERA = CameraModel()
F_PX = CAMERA.focal_px
CX, CY = CAMERA.principal_point_px
W, H = CAMERA.width_px, CAMERA.height_px
GREY = 200.0
IDENTITY = np.arange(256, dtype=np.uint8)
COLOUR_BGR = np.array([182.0, 178.0, 176.0])  # the bundled worlds' conductor
DIAMETER_M = 0.02
NORTH = quat_from_euler(0.0, 0.0, math.pi / 2)


def _segment(depth_m: float, angle_rad: float, half_len_px: float = 110.0) -> np.ndarray:
    """An image segment of a conductor at a constant depth through the image centre (a
    little off the pixel grid), ``angle_rad`` from the image's v axis."""
    du, dv = math.sin(angle_rad) * half_len_px, math.cos(angle_rad) * half_len_px
    u, v = CX + 0.37, CY + 0.21
    iz = 1.0 / depth_m
    return np.array([[u - du, v - dv, u + du, v + dv, iz, iz]])


def _draw(segs: np.ndarray, background: float, *, specular: float = rc.SPECULAR_REFLECTANCE,
          sun_c: np.ndarray | None = None, up_c: np.ndarray | None = None) -> np.ndarray:
    img = np.full((H, W, 3), background, np.uint8)
    # Seen straight down (camera z = down, x = east, y = south), the sun in the south-west.
    sun = rc.sun_vector(math.radians(225.0), math.radians(55.0))
    sun_c = np.array([sun[0], -sun[1], -sun[2]]) if sun_c is None else sun_c
    up_c = np.array([0.0, 0.0, -1.0]) if up_c is None else up_c
    rc.draw_cylinder(img, segs, F_PX, CX, CY, DIAMETER_M, COLOUR_BGR, IDENTITY, sun_c, up_c,
                     0.35, specular, rc.SPECULAR_EXPONENT, rc.GROUND_BOUNCE)
    return img.astype(float)


def _coverage(segs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel coverage, and the wire's own value where it is drawn (on black)."""
    black, grey = _draw(segs, 0.0), _draw(segs, GREY)
    return 1.0 - (grey[..., 1] - black[..., 1]) / GREY, black


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0, 70.0])
@pytest.mark.parametrize("depth_m", [2.0, 15.0])
def test_width_is_diameter_times_focal_over_range(depth_m: float, angle_deg: float) -> None:
    segs = _segment(depth_m, math.radians(angle_deg))
    c, _ = _coverage(segs)
    width = rc.width_px(DIAMETER_M, F_PX, depth_m)
    assert width == pytest.approx(F_PX * 0.02 / depth_m)
    # Area coverage: the drawn area is width x length (the flat ends cut at pixel centres;
    # the measured coverage of a pixel is good to ~1/200, the faintest edge pixels read 0).
    assert c.sum() == pytest.approx(width * 220.0, abs=width * 1.5 + 0.02 * width * 220.0)
    a = math.radians(angle_deg)
    footprint = abs(math.sin(a)) + abs(math.cos(a))  # a pixel's extent across the line
    assert c.max() <= min(1.0, width * footprint) + 0.01
    # Nothing drawn farther from the axis than half the width and the pixel's footprint.
    vv, uu = np.nonzero(c > 0.01)
    u0, v0, u1, v1 = segs[0, :4]
    n = np.array([-(v1 - v0), u1 - u0]) / math.hypot(u1 - u0, v1 - v0)
    dist = np.abs((uu - u0) * n[0] + (vv - v0) * n[1])
    assert dist.max() <= 0.5 * width + 0.5 * footprint + 1e-6


def test_a_resolved_conductor_covers_its_core_fully() -> None:
    c, _ = _coverage(_segment(2.0, 0.0))  # 2.3 px wide
    rows = c[60:180]
    assert np.all(rows.max(axis=1) > 0.98)
    assert np.all(rows.sum(axis=1) == pytest.approx(F_PX * 0.02 / 2.0, abs=0.03))


def test_a_receding_conductor_narrows_with_depth() -> None:
    # From 0.5 m to 30 m along the image's v axis: 9 px wide at the bottom, 0.15 px at
    # the top; each row's coverage is the width at that row's depth (1/z affine in v).
    v_top, v_bottom, iz_top, iz_bottom = 5.0, 235.0, 1.0 / 30.0, 1.0 / 0.5
    segs = np.array([[CX + 0.3, v_top, CX + 0.3, v_bottom, iz_top, iz_bottom]])
    c, _ = _coverage(segs)
    for v in range(10, 231, 20):
        iz = iz_top + (v - v_top) / (v_bottom - v_top) * (iz_bottom - iz_top)
        width = F_PX * DIAMETER_M * iz
        assert c[v].sum() == pytest.approx(width, rel=rc.WIDTH_TOLERANCE, abs=0.03)


def test_a_subpixel_conductor_lowers_the_contrast_instead_of_widening() -> None:
    width = rc.width_px(DIAMETER_M, F_PX, 15.0)  # 0.3 px
    c, black = _coverage(_segment(15.0, 0.0))
    rows = c[60:180]
    assert np.all((rows > 0.01).sum(axis=1) <= 2)  # one or two pixels a row, never more
    assert rows.max() < width + 0.02
    assert np.all(rows.sum(axis=1) == pytest.approx(width, abs=0.02))
    # Its contrast is the resolved conductor's (2 m away) times the coverage.
    _, resolved = _coverage(_segment(2.0, 0.0))
    assert 0 < black.max() < (width + 0.02) * resolved.max() + 1.0


def _cross_profile(depth_m: float, *, specular: float) -> np.ndarray:
    """The wire's own value across it, on the fully covered pixels of the middle rows."""
    segs = _segment(depth_m, 0.0)
    c, _ = _coverage(segs)
    black = _draw(segs, 0.0, specular=specular)
    cols = np.nonzero(c[100:140].min(axis=0) > 0.99)[0]
    return black[100:140, cols, 1].mean(axis=0)


def test_a_close_conductor_is_a_shaded_cylinder_lit_from_the_sun_side() -> None:
    # 0.4 m below the camera: 11 px wide. The sun is in the south-west: image left (west).
    diffuse = _cross_profile(0.4, specular=0.0)
    lit = _cross_profile(0.4, specular=rc.SPECULAR_REFLECTANCE)
    n = len(diffuse)
    assert n >= 9
    # The top has the conductor's colour; the limbs are darker, the far one most.
    assert diffuse[n // 2] == pytest.approx(COLOUR_BGR[1], abs=12)
    assert diffuse[0] < 0.85 * diffuse.max() and diffuse[-1] < 0.7 * diffuse.max()
    assert diffuse[-1] < diffuse[0]
    assert int(np.argmax(diffuse)) < n // 2  # brightest on the sun's side
    assert np.ptp(diffuse) > 60  # not a flat band
    # The specular streak: narrow, on the sun's side of the top, brighter than the rest.
    streak = lit - diffuse
    assert streak.max() > 25
    assert (streak > 0.5 * streak.max()).sum() <= 3
    assert int(np.argmax(streak)) < n // 2
    assert lit.max() > diffuse.max() + 20


def test_the_renderer_shades_by_its_world_sun() -> None:
    # The same conductor through the renderer, the sun moved from the west to the east:
    # the bright flank follows it (image right is east when the vehicle faces north).
    base = load_world(world_path("scenario1"))
    pos = np.array([1.2, 0.75, 0.6 + 0.4])  # 0.4 m above the conductor
    profiles = []
    for sun_deg in (180.0, 0.0):
        lighting = base.lighting.__class__(
            noise_std=0.0, sun_direction_rad=math.radians(sun_deg),
            sun_elevation_rad=math.radians(50.0), conductor_shadow_darkness=0.4)
        world = base.__class__(**{**base.__dict__, "lighting": lighting, "pads": (),
                                  "objects": ()})
        frame = Renderer(world).render(pos, NORTH, frame_id=0)
        ct = frame.truth.conductors[0]
        u = 0.5 * (ct.p0_px[0] + ct.p1_px[0])
        half = 0.5 * ct.width_px
        cols = np.arange(math.ceil(u - half + 1), math.floor(u + half - 1) + 1)
        profiles.append(frame.image[100:140, cols, 1].astype(float).mean(axis=0))
    west, east = profiles
    mid = len(west) // 2
    assert west[:mid].mean() > west[-mid:].mean() + 10
    assert east[-mid:].mean() > east[:mid].mean() + 10
