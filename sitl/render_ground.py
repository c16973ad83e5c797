"""Ground texture of a world and the per-frame ground-plane homography.

The ground (z = 0) is baked once per world into a texture image: the ground kind's
multi-scale noise or a real photograph of ground (``Ground.photo``), the distractor
strips (roads, kerbs, field edges, roof lines, painted markings solid or dashed), the
shadow bands and the shadows that the conductors and pylons cast for the configured
sun. A mip pyramid of it is warped into each frame with one cv2.warpPerspective.

Texture layout: texel (row i, column j) of level L covers the ground square whose
centre is (x_min + (j + 0.5)·t_L, y_max - (i + 0.5)·t_L), t_L = texel_m·2^L: north up.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from missions.world import (
    Distractor,
    Ground,
    Lighting,
    World,
    conductor_points_enu,
    ground_photo_path,
)

# (cell size m, relative amplitude) octaves of luminance noise per ground kind;
# a cell of 0 means one texel (pixel-scale speckle).
_OCTAVES: dict[str, tuple[tuple[float, float], ...]] = {
    "grass": ((0.8, 0.10), (0.15, 0.08), (0.03, 0.10), (0.0, 0.12)),
    "gravel": ((0.6, 0.04), (0.025, 0.16), (0.0, 0.10)),
    "asphalt": ((1.0, 0.04), (0.012, 0.05), (0.0, 0.07)),
    "soil": ((0.9, 0.14), (0.12, 0.07), (0.02, 0.06), (0.0, 0.05)),
}
_CHROMA_AMPLITUDE = {"grass": 0.08, "gravel": 0.02, "asphalt": 0.01, "soil": 0.05}
_CACHE: OrderedDict[tuple, np.ndarray] = OrderedDict()
_CACHE_SIZE = 4


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth value noise in [-1, 1] with features of ``cell_px`` texels (float32)."""
    h, w = shape
    if cell_px <= 1.0:
        return rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
    gh, gw = math.ceil(h / cell_px) + 3, math.ceil(w / cell_px) + 3
    grid = rng.uniform(-1.0, 1.0, size=(gh, gw)).astype(np.float32)
    big = cv2.resize(grid, (int(gw * cell_px), int(gh * cell_px)),
                     interpolation=cv2.INTER_CUBIC)
    off = int(cell_px)
    return big[off:off + h, off:off + w]


def _textured(rng: np.random.Generator, shape: tuple[int, int], kind: str, texel_m: float,
              rgb: tuple[int, int, int]) -> np.ndarray:
    """BGR float32 image of a ground kind: base colour modulated by its noise octaves."""
    # In place where the arithmetic is the same (float32, same order): a campaign builds
    # one texture per flight (its own seed), a few million texels each.
    lum = np.zeros(shape, np.float32)
    for cell_m, amp in _OCTAVES[kind]:
        octave = _noise(rng, shape, cell_m / texel_m)
        octave *= amp
        lum += octave
    out = np.empty((*shape, 3), np.float32)
    chroma = _CHROMA_AMPLITUDE[kind]
    tint = _noise(rng, shape, 0.5 / texel_m) * chroma
    bgr = (rgb[2], rgb[1], rgb[0])
    lum += 1.0
    scratch = np.empty(shape, np.float32)
    for ch, gain in enumerate((1.0 - tint, 1.0, 1.0 + tint)):
        np.multiply(lum, bgr[ch], out=scratch)
        if ch != 1:
            scratch *= gain
        out[..., ch] = scratch
    return out


_PHOTOS: dict[str, np.ndarray] = {}


def _photo_texture(rng: np.random.Generator, shape: tuple[int, int],
                   ground: Ground) -> np.ndarray:
    """BGR float32 image of the ground's photograph at the texel size: tiled with its
    mirror images (a seamless period of twice its size), shifted by the seed, its mean
    brought to the ground's colour channel by channel."""
    assert ground.photo is not None
    photo = _PHOTOS.get(ground.photo)
    if photo is None:
        photo = cv2.imread(str(ground_photo_path(ground.photo)), cv2.IMREAD_COLOR)
        if photo is None:
            raise ValueError(f"ground photo {ground.photo}: unreadable")
        _PHOTOS[ground.photo] = photo
    scale = ground.photo_m_per_px / ground.texel_m
    size = (max(2, round(photo.shape[1] * scale)), max(2, round(photo.shape[0] * scale)))
    tile = cv2.resize(photo, size, interpolation=cv2.INTER_AREA if scale < 1.0
                      else cv2.INTER_LINEAR).astype(np.float32)
    period = np.vstack([np.hstack([tile, tile[:, ::-1]]),
                        np.hstack([tile[::-1], tile[::-1, ::-1]])])
    ph, pw = period.shape[:2]
    dy, dx = int(rng.integers(ph)), int(rng.integers(pw))
    rows = (np.arange(shape[0]) + dy) % ph
    cols = (np.arange(shape[1]) + dx) % pw
    out = period[rows[:, None], cols[None, :]]
    target = np.array(ground.colour_rgb[::-1], np.float32)  # BGR
    out *= target / np.maximum(period.reshape(-1, 3).mean(axis=0), 1.0)
    return out


def _grid(extent: tuple[float, float, float, float], texel_m: float,
          rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
    """World x (1, w) and y (h, 1) of texel centres in a window of the texture."""
    x = extent[0] + (np.arange(cols.start, cols.stop, dtype=np.float32) + 0.5) * texel_m
    y = extent[3] - (np.arange(rows.start, rows.stop, dtype=np.float32) + 0.5) * texel_m
    return x[None, :], y[:, None]


def _paint_strip(tex: np.ndarray, ground: Ground, d: Distractor,
                 rng: np.random.Generator) -> None:
    """Blend one distractor strip into the texture (analytic anti-aliased edges)."""
    t = ground.texel_m
    (x0, y0), (x1, y1) = d.start_xy_m, d.end_xy_m
    half = 0.5 * d.width_m
    lo_x, hi_x = min(x0, x1) - half, max(x0, x1) + half
    lo_y, hi_y = min(y0, y1) - half, max(y0, y1) + half
    h, w = tex.shape[:2]
    e = ground.extent_m
    c0 = max(0, int((lo_x - e[0]) / t) - 1)
    c1 = min(w, int((hi_x - e[0]) / t) + 2)
    r0 = max(0, int((e[3] - hi_y) / t) - 1)
    r1 = min(h, int((e[3] - lo_y) / t) + 2)
    if c0 >= c1 or r0 >= r1:
        return
    x, y = _grid(e, t, slice(r0, r1), slice(c0, c1))
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    along = (x - x0) * ux + (y - y0) * uy
    across = -(x - x0) * uy + (y - y0) * ux  # + to the left of start -> end
    cover = (np.clip((half - np.abs(across)) / t + 0.5, 0.0, 1.0)
             * np.clip(np.minimum(along, length - along) / t + 0.5, 0.0, 1.0))
    if d.dash_m > 0.0:  # dashes from the start: dash_m painted, gap_m bare
        phase = np.mod(along, d.dash_m + d.gap_m)
        cover = cover * (np.clip((d.dash_m - phase) / t + 0.5, 0.0, 1.0)
                         * np.clip(phase / t + 0.5, 0.0, 1.0))
    shape = cover.shape
    if d.kind == "road":
        strip = _textured(rng, shape, "asphalt", t, d.colour_rgb)
    elif d.kind == "kerb":
        strip = _textured(rng, shape, "gravel", t, d.colour_rgb)
        gap = np.clip(1.0 - np.abs(across - half + 0.01) / 0.006, 0.0, 1.0)  # joint line
        strip *= (1.0 - 0.6 * gap)[..., None]
    elif d.kind == "field_edge":
        strip = _textured(rng, shape, "grass", t, d.colour_rgb)
    elif d.kind == "marking":  # paint: flat, a little worn, the surface showing through
        strip = _textured(rng, shape, "asphalt", t, d.colour_rgb)
        cover = cover * (0.9 + 0.1 * _noise(rng, shape, 0.05 / t))
    else:  # roof_line: tiles in rows parallel to the edge, with a dark gutter
        strip = _textured(rng, shape, "asphalt", t, d.colour_rgb)
        rows = 1.0 + 0.18 * np.cos(2.0 * math.pi * across / 0.11)
        gutter = np.clip(1.0 - np.abs(np.abs(across) - half + 0.02) / 0.015, 0.0, 1.0)
        strip *= (rows * (1.0 - 0.5 * gutter))[..., None]
    window = tex[r0:r1, c0:c1]
    window += cover[..., None] * (strip - window)


def _shade_bands(tex: np.ndarray, ground: Ground, lighting: Lighting) -> None:
    if not lighting.shadow_bands:
        return
    h, w = tex.shape[:2]
    x, y = _grid(ground.extent_m, ground.texel_m, slice(0, h), slice(0, w))
    light = np.ones((h, w), np.float32)
    for b in lighting.shadow_bands:
        nx, ny = -math.sin(b.angle_rad), math.cos(b.angle_rad)
        dist = np.abs((x - b.centre_xy_m[0]) * nx + (y - b.centre_xy_m[1]) * ny)
        penumbra = 0.02  # m: soft edge of a shadow cast from a few metres away
        inside = np.clip((0.5 * b.width_m - dist) / penumbra + 0.5, 0.0, 1.0)
        light *= 1.0 - b.darkness * inside
    tex *= light[..., None]


def _cast_shadows(tex: np.ndarray, world: World) -> None:
    """Darken the ground where the conductors and pylons shade it."""
    li = world.lighting
    if li.conductor_shadow_darkness <= 0.0:
        return
    g = world.ground
    t = g.texel_m
    shift = 4  # sub-texel precision of the drawn shadow lines
    k = 1 << shift
    # A point at height z shades the ground z·cot(elevation) away from the sun.
    run = 1.0 / math.tan(li.sun_elevation_rad)
    away = -math.cos(li.sun_direction_rad) * run, -math.sin(li.sun_direction_rad) * run
    mask = np.zeros(tex.shape[:2], np.uint8)

    def to_px(pts: np.ndarray) -> np.ndarray:
        gx = pts[:, 0] + pts[:, 2] * away[0]
        gy = pts[:, 1] + pts[:, 2] * away[1]
        cols = (gx - g.extent_m[0]) / t - 0.5
        rows = (g.extent_m[3] - gy) / t - 0.5
        return np.round(np.stack([cols, rows], axis=1) * k).astype(np.int32)

    for c in world.conductors:
        pts = to_px(conductor_points_enu(c, 64))
        width = max(1, round(c.diameter_m / t))
        cv2.polylines(mask, [pts], False, 255, width, cv2.LINE_AA, shift)
    for p in world.pylons:
        pts = to_px(np.array([[*p.position_xy_m, 0.0], [*p.position_xy_m, p.height_m]]))
        cv2.line(mask, tuple(pts[0]), tuple(pts[1]), 255, max(1, round(p.width_m / t)),
                 cv2.LINE_AA, shift)
    tex *= (1.0 - li.conductor_shadow_darkness * mask.astype(np.float32) / 255.0)[..., None]


def _texture_key(world: World, seed: int) -> tuple:
    li = world.lighting
    return (world.ground, world.conductors, world.pylons, li.shadow_bands,
            li.sun_direction_rad, li.sun_elevation_rad, li.conductor_shadow_darkness, seed)


def build_ground_texture(world: World, seed: int) -> np.ndarray:
    """The world's ground texture, BGR uint8, before exposure (cached, read-only)."""
    key = _texture_key(world, seed)
    cached = _CACHE.get(key)
    if cached is not None:
        _CACHE.move_to_end(key)
        return cached
    g = world.ground
    e = g.extent_m
    shape = (math.ceil((e[3] - e[1]) / g.texel_m), math.ceil((e[2] - e[0]) / g.texel_m))
    rng = np.random.default_rng([seed, 0x67726F756E64])  # "ground"
    tex = _photo_texture(rng, shape, g) if g.photo is not None else \
        _textured(rng, shape, g.texture, g.texel_m, g.colour_rgb)
    for d in g.distractors:
        _paint_strip(tex, g, d, rng)
    _shade_bands(tex, g, world.lighting)
    _cast_shadows(tex, world)
    tex += 0.5  # round half up, then clip: in place (tex is ours)
    np.clip(tex, 0.0, 255.0, out=tex)
    out = tex.astype(np.uint8)
    out.setflags(write=False)
    _CACHE[key] = out
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return out


def build_pyramid(texture: np.ndarray, *, min_side_px: int = 64) -> list[np.ndarray]:
    """Mip levels: level L+1 averages 2x2 texels of level L (exact halving)."""
    levels = [np.ascontiguousarray(texture)]
    while min(levels[-1].shape[:2]) >= 2 * min_side_px:
        prev = levels[-1]
        h, w = prev.shape[0] // 2, prev.shape[1] // 2
        levels.append(cv2.resize(prev[:2 * h, :2 * w], (w, h), interpolation=cv2.INTER_AREA))
    return levels


@dataclass(frozen=True)
class GroundView:
    """Per-frame ground mapping: dst pixel -> texel matrix, level and filter."""

    matrix: np.ndarray  # 3x3, maps image pixels (u, v, 1) to texels of ``level``
    level: int
    linear: bool
    sky_line: tuple[float, float, float] | None  # (a, b, c): sky where a·u + b·v + c >= 0


def ground_view(centre: np.ndarray, r_wc: np.ndarray, k_inv: np.ndarray, ground: Ground,
                n_levels: int, filter_mode: str, width: int, height: int) -> GroundView:
    """Homography from image pixels to ground texels for a camera at ``centre``."""
    # Plain floats: for 3x3 matrices they beat numpy's per-call overhead several times.
    m = (r_wc @ k_inv).tolist()  # pixel (u, v, 1) -> world ray direction
    cx, cy, cz = centre.tolist()
    h = -cz
    g0 = [h * m[0][i] + cx * m[2][i] for i in range(3)]  # homogeneous ground x
    g1 = [h * m[1][i] + cy * m[2][i] for i in range(3)]  # homogeneous ground y
    a, b, c = m[2]  # ray z-component, linear in (u, v); the ground is where it is < 0
    # Rays nearly parallel to the ground (beyond ~50 camera heights) and above the
    # horizon are painted as sky.
    corners = ((0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1))
    sky = any(a * u + b * v + c >= -0.02 for u, v in corners)
    sky_line = (a, b, c + 0.02) if sky else None
    # The ground footprint of the central pixel picks the mip level.
    pu, pv = 0.5 * (width - 1), 0.5 * (height - 1)
    w = a * pu + b * pv + c
    level = n_levels - 1
    footprint = math.inf
    if w < -0.02:
        x = g0[0] * pu + g0[1] * pv + g0[2]
        y = g1[0] * pu + g1[1] * pv + g1[2]
        # Jacobian of (x/w, y/w) with respect to u and v.
        dxu, dyu = (g0[0] * w - x * a) / (w * w), (g1[0] * w - y * a) / (w * w)
        dxv, dyv = (g0[1] * w - x * b) / (w * w), (g1[1] * w - y * b) / (w * w)
        footprint = max(math.hypot(dxu, dyu), math.hypot(dxv, dyv))
        ratio = footprint / ground.texel_m
        level = min(n_levels - 1, max(0, math.floor(math.log2(ratio)))) if ratio > 1 else 0
    tl = ground.texel_m * (1 << level)
    e = ground.extent_m
    ox, oy = -e[0] / tl - 0.5, e[3] / tl - 0.5
    matrix = np.array([[g0[i] / tl + ox * m[2][i] for i in range(3)],
                       [-g1[i] / tl + oy * m[2][i] for i in range(3)],
                       m[2]])
    if filter_mode == "auto":
        linear = footprint < tl  # magnifying: nearest would show blocky texels
    else:
        linear = filter_mode == "linear"
    return GroundView(matrix=matrix, level=level, linear=linear, sky_line=sky_line)


def sky_polygon(line: tuple[float, float, float], width: int, height: int) -> np.ndarray | None:
    """Part of the image rectangle where a·u + b·v + c >= 0, as an (n, 2) polygon."""
    a, b, c = line
    rect = [(-0.5, -0.5), (width - 0.5, -0.5), (width - 0.5, height - 0.5), (-0.5, height - 0.5)]
    out: list[tuple[float, float]] = []
    for i, p in enumerate(rect):
        q = rect[(i + 1) % 4]
        fp, fq = a * p[0] + b * p[1] + c, a * q[0] + b * q[1] + c
        if fp >= 0.0:
            out.append(p)
        if (fp >= 0.0) != (fq >= 0.0):
            s = fp / (fp - fq)
            out.append((p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])))
    return np.array(out) if len(out) >= 3 else None
