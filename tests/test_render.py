"""Renderer: adverse conditions act as configured, determinism, truth matches pixels."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from missions.camera import CameraModel
from missions.frames import quat_from_euler
from missions.world import Glare, Lighting, ShadowBand, World, load_world, world_path
from sitl.render import Renderer, RenderOptions

NORTH = quat_from_euler(0.0, 0.0, math.pi / 2)
INSPECT = np.array([1.2, 0.75, 1.5])
S1 = load_world(world_path("scenario1"))
S2 = load_world(world_path("scenario2"))
CLEAN = Lighting(noise_std=0.0)  # no noise, no blur, nominal exposure


def _with_lighting(world: World, **changes: object) -> World:
    return replace(world, lighting=replace(CLEAN, **changes))


def _render(world: World, pos: np.ndarray = INSPECT, q: np.ndarray = NORTH, *,
            frame_id: int = 0, seed: int | None = None) -> np.ndarray:
    return Renderer(world, seed=seed).render(pos, q, frame_id=frame_id).image


def test_image_format() -> None:
    img = _render(S1)
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    big = Renderer(S1, CameraModel(width_px=640, height_px=480)).render(
        INSPECT, NORTH, frame_id=0).image
    assert big.shape == (480, 640, 3)


@pytest.mark.parametrize("brightness", [0.25, 0.5, 0.8])
def test_mean_brightness_scales(brightness: float) -> None:
    clean = _render(_with_lighting(S1)).astype(float)
    dim = _render(_with_lighting(S1, brightness=brightness)).astype(float)
    assert dim.mean() / clean.mean() == pytest.approx(brightness, rel=0.02)


def test_gamma_follows_the_tone_curve() -> None:
    clean = _render(_with_lighting(S1)).astype(float)
    curved = _render(_with_lighting(S1, gamma=2.0)).astype(float)
    expected = 255.0 * (clean / 255.0) ** 2.0
    # Exact per pixel up to rounding (anti-aliased edges are blended after the curve).
    assert np.median(np.abs(curved - expected)) <= 1.0


@pytest.mark.parametrize("sigma", [3.0, 8.0, 15.0])
def test_noise_std_close_to_configured(sigma: float) -> None:
    clean = _render(_with_lighting(S1)).astype(float)
    noisy = _render(_with_lighting(S1, noise_std=sigma), frame_id=17).astype(float)
    ok = (clean > 3 * sigma) & (clean < 255 - 3 * sigma)  # away from clipping
    diff = (noisy - clean)[ok]
    assert diff.std() == pytest.approx(sigma, rel=0.05)
    assert abs(diff.mean()) < 0.05 * sigma
    # Independent per channel and per pixel: neighbours are uncorrelated.
    d = noisy - clean
    corr = np.corrcoef(d[:, :-1, 0].ravel(), d[:, 1:, 0].ravel())[0, 1]
    assert abs(corr) < 0.05


def test_seed_reproduces_a_frame_bit_for_bit() -> None:
    world = load_world(world_path("scenario2_low_light"))
    pose = (np.array([1.25, 0.8, 1.45]), quat_from_euler(0.05, -0.03, 1.6))
    a = Renderer(world).render(*pose, frame_id=42).image
    b = Renderer(world).render(*pose, frame_id=42).image
    assert np.array_equal(a, b)
    # Call order does not matter: render others in between.
    r = Renderer(world)
    r.render(INSPECT, NORTH, frame_id=1)
    assert np.array_equal(r.render(*pose, frame_id=42).image, a)


@pytest.mark.parametrize("tilt_rad", [0.0, 0.6])
def test_warm_up_leaves_the_renderer_as_it_was(tilt_rad: float) -> None:
    # (tests/test_warm_up.py: after it, a flight's frames compile nothing.)
    world = load_world(world_path("scenario2_low_light"))
    pose = (np.array([1.25, 0.8, 1.45]), quat_from_euler(0.05, -0.03, 1.6))
    fresh, warmed = Renderer(world), Renderer(world)
    fresh.point_camera(tilt_rad)
    warmed.point_camera(tilt_rad)
    camera = warmed.camera
    warmed.warm_up()
    assert warmed.tilt_rad == tilt_rad and warmed.camera is camera
    assert np.array_equal(warmed.r_bc, fresh.r_bc)
    assert np.array_equal(warmed.render(*pose, frame_id=42).image,
                          fresh.render(*pose, frame_id=42).image)


def test_different_seeds_and_frames_differ() -> None:
    world = load_world(world_path("scenario2_low_light"))
    a = _render(world, frame_id=5, seed=1)
    b = _render(world, frame_id=5, seed=2)
    c = _render(world, frame_id=6, seed=1)
    assert np.mean(a != b) > 0.5
    assert np.mean(a != c) > 0.5  # a new frame gets new noise
    noise_ab = a.astype(float) - c.astype(float)
    assert noise_ab.std() > 5.0


def _perp_offsets(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    return np.array([-d[1], d[0]])


POSES = [
    (INSPECT, NORTH),
    (np.array([1.3, 0.4, 1.6]), quat_from_euler(0.08, -0.05, math.radians(75))),
    (np.array([1.1, 1.2, 1.3]), quat_from_euler(-0.1, 0.12, math.radians(120))),
    (np.array([1.25, 0.9, 1.5]), quat_from_euler(0.0, 0.0, math.radians(30))),
]


@pytest.mark.parametrize("name", ["scenario1", "sagging", "two_conductors"])
@pytest.mark.parametrize(("pos", "q"), POSES)
def test_conductor_pixels_lie_on_the_truth_segment(name: str, pos: np.ndarray,
                                                   q: np.ndarray) -> None:
    world = _with_lighting(load_world(world_path(name)))
    frame = Renderer(world).render(pos, q, frame_id=0)
    img = frame.image.astype(float)
    assert frame.truth is not None
    for ct, conductor in zip(frame.truth.conductors, world.conductors, strict=True):
        assert ct.visible
        poly = np.array(ct.polyline_px)
        # Points along the visible polyline, away from its ends and the image border.
        seg_len = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        s = np.linspace(0.1, 0.9, 40) * seg_len.sum()
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        idx = np.clip(np.searchsorted(cum, s) - 1, 0, len(seg_len) - 1)
        t = (s - cum[idx]) / seg_len[idx]
        pts = poly[idx] + t[:, None] * (poly[idx + 1] - poly[idx])
        normal = _perp_offsets(poly[0], poly[-1])
        wire_bgr = np.array(conductor.colour_rgb[::-1], float)
        # Across the segment, the brightest pixel: the lit cylinder's top or highlight
        # (render_conductor), its colour or a little brighter.
        across = np.linspace(-0.4, 0.4, 5) * ct.width_px
        on = np.array([max((img[round(v + a * normal[1]), round(u + a * normal[0])]
                            for a in across), key=lambda p: p.sum()) for u, v in pts])
        off = np.array([img[round(v), round(u)] for u, v in
                        np.clip(pts + 4 * ct.width_px * normal, 0, [319, 239])])
        # On the segment the pixels are the wire's; beside it, the ground's.
        excess = np.median((on - wire_bgr).mean(axis=1))
        assert -12 < excess < 60
        assert np.median(np.abs(off - wire_bgr).max(axis=1)) > 30


def test_two_conductors_at_their_analytic_columns() -> None:
    world = load_world(world_path("two_conductors"))
    truth = Renderer(world).render(INSPECT, NORTH, frame_id=0).truth
    assert truth is not None
    f = CameraModel().focal_px
    cols = [c.p0_px[0] for c in truth.conductors if c.p0_px is not None]
    assert cols == pytest.approx([159.5, 159.5 + f * 0.4 / 0.9])


def test_object_pixels_inside_truth_box() -> None:
    world = _with_lighting(S2)
    without = replace(world, objects=())
    for pos, q in [(np.array([1.2, 0.9, 1.5]), NORTH),
                   (np.array([1.35, 0.7, 1.5]), quat_from_euler(0.05, 0.05, 2.0))]:
        frame = Renderer(world).render(pos, q, frame_id=0)
        base = Renderer(without).render(pos, q, frame_id=0).image
        assert frame.truth is not None
        ot = frame.truth.objects[0]
        assert ot.visible and ot.on_line and ot.kind == "vegetation"
        changed = np.any(frame.image != base, axis=2)
        vs, us = np.nonzero(changed)
        u0, v0, u1, v1 = ot.bbox_px
        assert us.min() >= u0 - 1 and us.max() <= u1 + 1
        assert vs.min() >= v0 - 1 and vs.max() <= v1 + 1
        # The drawn silhouette's own box is tight around the changed pixels.
        su0, sv0, su1, sv1 = ot.silhouette_bbox_px
        assert u0 <= su0 and v0 <= sv0 and su1 <= u1 and sv1 <= v1
        assert us.min() >= su0 - 1.5 and us.max() <= su1 + 1.5
        assert vs.min() >= sv0 - 1.5 and vs.max() <= sv1 + 1.5
        assert changed.sum() > 0.4 * (su1 - su0) * (sv1 - sv0)


def test_off_line_object_truth() -> None:
    world = load_world(world_path("scenario2_off_line"))
    truth = Renderer(world).render(np.array([1.2, 0.9, 1.5]), NORTH, frame_id=0).truth
    assert truth is not None
    ot = truth.objects[0]
    assert ot.visible and not ot.on_line
    assert ot.centre_px[0] > 159.5 + 40  # east of the line: to the right


def test_glare_brightens_its_spot_only() -> None:
    clean = _render(_with_lighting(S1)).astype(float)
    glare = Glare(centre_frac=(0.75, 0.25), radius_frac=0.08, strength=80.0)
    img = _render(_with_lighting(S1, glare=glare)).astype(float)
    u, v = round(0.75 * 319), round(0.25 * 239)
    gain = (img - clean)[v - 2:v + 3, u - 2:u + 3].mean()
    assert gain == pytest.approx(80.0 * 0.97, abs=6.0)
    assert np.abs(img - clean)[200:, :60].max() <= 1.0


def test_motion_blur_smooths_along_its_direction() -> None:
    clean = _render(_with_lighting(S1)).astype(float)
    blurred = _render(_with_lighting(S1, motion_blur_px=6.0,
                                     motion_blur_angle_rad=math.pi / 2)).astype(float)
    grad_v = lambda im: np.abs(np.diff(im, axis=0)).mean()  # noqa: E731
    grad_u = lambda im: np.abs(np.diff(im, axis=1)).mean()  # noqa: E731
    # Averaging 6 rows cuts row-to-row differences of the speckle by ~1/6 and
    # column-to-column ones by ~1/sqrt(6): blur along v smooths v far more.
    assert grad_v(blurred) / grad_v(clean) < 0.6 * grad_u(blurred) / grad_u(clean)
    # The conductor runs along v (the flight direction): its edges survive.
    row = blurred[100:140].mean(axis=0)
    assert np.abs(row[159] - row[140]).max() > 30
    diag = _render(_with_lighting(S1, motion_blur_px=6.0,
                                  motion_blur_angle_rad=math.pi / 4)).astype(float)
    assert grad_u(diag) < grad_u(clean) and grad_v(diag) < grad_v(clean)


def test_shadow_band_darkens_the_ground_under_it() -> None:
    # A band along x through y = 0.75 (the image's central rows at the inspection pose).
    band = ShadowBand(centre_xy_m=(1.2, 0.75), angle_rad=0.0, width_m=0.3, darkness=0.6)
    clean = _render(_with_lighting(S1)).astype(float)
    shaded = _render(_with_lighting(S1, shadow_bands=(band,))).astype(float)
    f = CameraModel().focal_px
    half_px = 0.15 * f / 1.5  # half width on the ground, 1.5 m below
    inside = shaded[round(119.5 - 0.6 * half_px):round(119.5 + 0.6 * half_px), :150]
    ref = clean[round(119.5 - 0.6 * half_px):round(119.5 + 0.6 * half_px), :150]
    assert inside.mean() / ref.mean() == pytest.approx(0.4, abs=0.03)
    assert np.abs(shaded[:40] - clean[:40]).max() <= 1.0


def test_sky_above_the_horizon() -> None:
    world = _with_lighting(S1)
    q = quat_from_euler(0.0, -math.radians(80.0), math.pi / 2)  # nose up 80 deg
    img = _render(world, np.array([1.2, -3.0, 1.5]), q)
    sky_bgr = np.array(world.lighting.sky_rgb[::-1])
    assert np.all(img[:20] == sky_bgr)


def test_camera_on_or_below_the_ground_does_not_fail() -> None:
    r = Renderer(S1)
    for z in (0.0, -1.0):
        frame = r.render(np.array([1.2, 1.5, z]), NORTH, frame_id=0)
        assert frame.truth is not None
        assert frame.truth.camera_pos_enu[2] == pytest.approx(0.02)
    pad_x, pad_y = S1.pads[0].centre_xy_m
    on_pad = r.render(np.array([pad_x, pad_y, 0.3]), NORTH, frame_id=0).truth
    assert on_pad is not None and on_pad.camera_pos_enu[2] == pytest.approx(0.32)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0, 1.0]), np.array([0.0, np.inf, 1.0])])
def test_non_finite_pose_is_an_error(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        Renderer(S1).render(bad, NORTH, frame_id=0)
    with pytest.raises(ValueError):
        Renderer(S1).render(INSPECT, np.zeros(4), frame_id=0)


@pytest.mark.parametrize("mode", ["linear", "nearest"])
def test_ground_filters_agree(mode: str) -> None:
    auto = Renderer(_with_lighting(S1)).render(INSPECT, NORTH, frame_id=0).image.astype(float)
    other = Renderer(_with_lighting(S1), options=RenderOptions(ground_filter=mode)).render(
        INSPECT, NORTH, frame_id=0).image.astype(float)
    blur = lambda im: cv2.GaussianBlur(im, (0, 0), 2.0)  # noqa: E731
    assert np.abs(blur(auto) - blur(other)).mean() < 3.0


def test_truth_serialises_to_json() -> None:
    import json

    truth = Renderer(S2).render(np.array([1.2, 0.9, 1.5]), NORTH, frame_id=3,
                                time_s=1.25).truth
    assert truth is not None
    d = json.loads(json.dumps(truth.to_dict()))
    assert d["frame_id"] == 3 and d["time_s"] == 1.25
    assert d["conductors"][0]["angle_deg"] == pytest.approx(90.0)
    assert d["objects"][0]["visible"] is True


def _scene_free(world: World) -> World:
    return replace(world, pads=(), pylons=(), conductors=(), objects=())


@pytest.mark.parametrize("z_m", [0.3, 0.6, 1.5])
def test_bilinear_ground_is_the_3_channel_warp(z_m: float) -> None:
    # The renderer warps a BGRA copy of the level (faster); B, G, R must be OpenCV's
    # 3-channel bilinear warp bit for bit.
    from sitl.render_ground import ground_view

    r = Renderer(_scene_free(_with_lighting(S2)), options=RenderOptions(ground_filter="linear"))
    q = quat_from_euler(0.2, -0.1, 0.7)
    pos = np.array([1.0, 0.4, z_m])
    centre, r_wc = r.camera_pose(pos, q)
    view = ground_view(centre, r_wc, r.k_inv, r.world.ground, len(r.levels), "linear",
                       *r.size)
    direct = cv2.warpPerspective(r.levels[view.level], view.matrix, r.size,
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REFLECT_101)
    assert np.array_equal(r.render(pos, q, frame_id=0).image, direct)


def test_objects_off_the_image_change_nothing() -> None:
    # Objects entirely outside the view are skipped; near the edge they must still show.
    with_obj = Renderer(_with_lighting(S2))
    without = Renderer(_with_lighting(replace(S2, objects=())))
    obj_y = S2.objects[0].position_m[1]
    drawn = 0
    for dy in np.linspace(-1.2, 1.2, 49):
        pos = np.array([1.2, obj_y + dy, 1.5])
        a = with_obj.render(pos, NORTH, frame_id=0)
        b = without.render(pos, NORTH, frame_id=0).image
        assert a.truth is not None
        if a.truth.objects[0].visible:
            drawn += not np.array_equal(a.image, b)
        else:
            assert np.array_equal(a.image, b)
    assert drawn > 0


@pytest.mark.parametrize("name", ["scenario2", "scenario2_low_light"])
def test_frames_do_not_share_buffers(name: str) -> None:
    # Callers keep frames (lists of images): a later frame must not overwrite them.
    r = Renderer(load_world(world_path(name)))
    first = r.render(INSPECT, NORTH, frame_id=0).image
    kept = first.copy()
    second = r.render(INSPECT + 0.1, NORTH, frame_id=1).image
    assert not np.shares_memory(first, second)
    assert np.array_equal(first, kept)


def test_a_photographed_ground_is_the_photograph_tiled_at_its_scale() -> None:
    from missions.world import ground_photo_names, ground_photo_path
    from sitl.render_ground import build_ground_texture
    assert {"asphalt_ttpla", "concrete_ttpla", "dry_grass_ttpla"} <= set(ground_photo_names())
    world = load_world(world_path("scenario2_urban"))
    bare = replace(world, ground=replace(world.ground, distractors=()), conductors=(),
                   pylons=(), lighting=replace(world.lighting, conductor_shadow_darkness=0.0))
    tex = build_ground_texture(bare, seed=1).astype(float)
    # its mean brought to the ground's colour (BGR), channel by channel, within a level
    np.testing.assert_allclose(tex.reshape(-1, 3).mean(0), world.ground.colour_rgb[::-1],
                               atol=1.5)
    # the photograph's own structure at 0.005 m a pixel on 0.005 m texels: a window of
    # the texture is a window of the photograph (or its mirror image), up to the gain
    photo = cv2.imread(str(ground_photo_path("asphalt_ttpla")))[..., 1].astype(np.float32)
    patch = np.ascontiguousarray(tex[100:164, 100:164, 1], np.float32)
    best = max(float(cv2.matchTemplate(cv2.flip(photo, f) if f is not None else photo,
                                       patch, cv2.TM_CCOEFF_NORMED).max())
               for f in (None, 0, 1, -1))
    assert best > 0.95
    other = build_ground_texture(bare, seed=2)
    assert np.abs(other.astype(float) - tex).mean() > 2.0  # another seed, another start


def test_a_dashed_marking_is_painted_in_dashes_with_sharp_edges() -> None:
    from sitl.render_ground import build_ground_texture
    world = load_world(world_path("scenario2_urban"))
    g = world.ground
    tex = build_ground_texture(world, seed=1).astype(float).mean(axis=2)
    dashed = next(d for d in g.distractors if d.dash_m > 0.0)

    def texel(x_m: float, y_m: float) -> float:
        col = int((x_m - g.extent_m[0]) / g.texel_m)
        row = int((g.extent_m[3] - y_m) / g.texel_m)
        return float(tex[row, col])

    y0 = dashed.start_xy_m[1]
    on = [texel(dashed.start_xy_m[0], y0 + k * 0.9 + 0.25) for k in range(8)]  # mid-dash
    off = [texel(dashed.start_xy_m[0], y0 + k * 0.9 + 0.7) for k in range(8)]  # mid-gap
    beside = [texel(dashed.start_xy_m[0] + 0.05, y0 + k * 0.9 + 0.25) for k in range(8)]
    assert min(on) > 150.0 and max(off) < 130.0 and max(beside) < 130.0, (on, off, beside)
