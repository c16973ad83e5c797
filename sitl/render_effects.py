"""Adverse image conditions: exposure and gamma, glare, motion blur, sensor noise.

Everything that does not depend on the pose is precomputed once per renderer:

- exposure (brightness factor) and gamma form one tone curve, applied to the ground
  texture and the scene colours when the renderer is built, so it costs nothing per
  frame (``tone_lut``);
- glare is a fixed image added after exposure;
- sensor noise comes from a pool of Gaussian noise images drawn from a seeded generator;
  each frame takes one of them at an offset chosen by hashing (seed, frame id), so the
  same frame id always gets the same noise and neighbouring frames get uncorrelated
  noise (8 images x 33 x 33 offsets = 8712 distinct noise fields);
- motion blur is a line kernel of the configured length and image direction; the
  common 2 px blur along an image axis runs as a compiled 2-tap average
  (``blur2_rows`` / ``blur2_cols``): on this project's machines OpenCV's ``blur`` took
  173 us for it at QVGA, the compiled loop 11 us.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from missions.world import Lighting

_POOL = 8
_PAD = 32
_MASK64 = (1 << 64) - 1


def splitmix64(x: int) -> int:
    """A 64-bit integer hash (SplitMix64 finaliser): cheap and well mixed."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


@numba.njit(cache=True, fastmath=True)
def blur2_rows(src: np.ndarray, out: np.ndarray) -> None:
    """2-tap box blur along image rows (v): out[i] = round((src[i-1] + src[i]) / 2).

    OpenCV's anchor (the tap before) and replicated border; src and out are (H, W, C)
    uint8, C-contiguous and separate (in place, the compiler cannot vectorise it):
    about 11 us at QVGA.
    """
    h = src.shape[0]
    m = src.shape[1] * src.shape[2]
    s = src.reshape(h, m)
    o = out.reshape(h, m)
    o[0] = s[0]
    for i in range(1, h):
        a, b, r = s[i - 1], s[i], o[i]
        for j in range(m):
            r[j] = (np.uint16(a[j]) + np.uint16(b[j]) + np.uint16(1)) >> np.uint16(1)


@numba.njit(cache=True, fastmath=True)
def blur2_cols(src: np.ndarray, out: np.ndarray) -> None:
    """The same along image columns (u): each pixel with the one to its left."""
    h, w, c = src.shape
    m = w * c
    s = src.reshape(h, m)
    o = out.reshape(h, m)
    for i in range(h):
        a, r = s[i], o[i]
        for j in range(c):
            r[j] = a[j]
        for j in range(c, m):
            r[j] = (np.uint16(a[j - c]) + np.uint16(a[j]) + np.uint16(1)) >> np.uint16(1)


def tone_lut(lighting: Lighting) -> np.ndarray:
    """256-entry uint8 tone curve: 255·clip(brightness·x/255, 0, 1)^gamma."""
    x = np.arange(256, dtype=np.float64) / 255.0
    y = np.clip(lighting.brightness * x, 0.0, 1.0) ** lighting.gamma
    return np.clip(np.rint(255.0 * y), 0, 255).astype(np.uint8)


def tone_bgr(lut: np.ndarray, rgb: tuple[int, int, int], gain: float = 1.0) -> tuple[int, ...]:
    """An RGB scene colour (times a shading gain) through the tone curve, as BGR."""
    return tuple(int(lut[min(255, round(gain * v))]) for v in (rgb[2], rgb[1], rgb[0]))


class ImageEffects:
    """Per-frame image degradations of one world's lighting, for one image size."""

    def __init__(self, lighting: Lighting, width: int, height: int, seed: int) -> None:
        self.width, self.height, self.seed = width, height, seed
        self.glare = self._glare_image(lighting, width, height)
        self.blur_kernel: np.ndarray | None = None
        self.blur_ksize: tuple[int, int] | None = None
        length = round(lighting.motion_blur_px)
        if length >= 2:
            angle = lighting.motion_blur_angle_rad % math.pi
            if min(abs(angle), abs(angle - math.pi)) < 1e-3:
                self.blur_ksize = (length, 1)
            elif abs(angle - 0.5 * math.pi) < 1e-3:
                self.blur_ksize = (1, length)
            else:
                self.blur_kernel = _line_kernel(length, angle)
        self.noise_pos: np.ndarray | None = None
        self.noise_neg: np.ndarray | None = None
        if lighting.noise_std > 0.0:
            rng = np.random.default_rng([seed, 0x6E6F697365])  # "noise"
            shape = (_POOL, height + _PAD + 1, width + _PAD + 1, 3)
            noise = np.rint(rng.standard_normal(shape, dtype=np.float32) * lighting.noise_std)
            noise = np.clip(noise, -255, 255).astype(np.int16)
            # Signed noise as two saturating uint8 operations (add, then subtract).
            self.noise_pos = np.clip(noise, 0, 255).astype(np.uint8)
            self.noise_neg = np.clip(-noise, 0, 255).astype(np.uint8)

    @staticmethod
    def _glare_image(lighting: Lighting, width: int, height: int) -> np.ndarray | None:
        g = lighting.glare
        if g is None or g.strength <= 0.0:
            return None
        u = np.arange(width, dtype=np.float32)[None, :] - g.centre_frac[0] * (width - 1)
        v = np.arange(height, dtype=np.float32)[:, None] - g.centre_frac[1] * (height - 1)
        sigma = g.radius_frac * width
        spot = g.strength * np.exp(-(u * u + v * v) / (2.0 * sigma * sigma))
        warm = np.array([0.92, 0.98, 1.0], np.float32)  # B, G, R: sunlight is warm
        return np.clip(np.rint(spot[..., None] * warm), 0, 255).astype(np.uint8)

    @property
    def active(self) -> bool:
        return (self.glare is not None or self.blur_ksize is not None
                or self.blur_kernel is not None or self.noise_pos is not None)

    def apply(self, img: np.ndarray, frame_id: int) -> np.ndarray:
        """Glare, motion blur and noise, deterministic in (seed, frame_id): the degraded
        image, ``img`` itself (changed in place) or, after a 2 px blur, a new array (the
        blur cannot run in place; writing a fresh image saves copying it back)."""
        if self.glare is not None:
            cv2.add(img, self.glare, dst=img)
        if self.blur_ksize in ((1, 2), (2, 1)) and img.flags.c_contiguous and \
                img.shape == (self.height, self.width, 3):
            out = np.empty_like(img)
            (blur2_rows if self.blur_ksize == (1, 2) else blur2_cols)(img, out)
            img = out
        elif self.blur_ksize is not None:
            cv2.blur(img, self.blur_ksize, dst=img, borderType=cv2.BORDER_REPLICATE)
        elif self.blur_kernel is not None:
            cv2.filter2D(img, -1, self.blur_kernel, dst=img, borderType=cv2.BORDER_REPLICATE)
        if self.noise_pos is not None and self.noise_neg is not None:
            k = splitmix64(splitmix64(self.seed & _MASK64) ^ (frame_id & _MASK64))
            i = k % _POOL
            dy = (k >> 8) % (_PAD + 1)
            dx = (k >> 24) % (_PAD + 1)
            h, w = self.height, self.width
            cv2.add(img, self.noise_pos[i, dy:dy + h, dx:dx + w], dst=img)
            cv2.subtract(img, self.noise_neg[i, dy:dy + h, dx:dx + w], dst=img)
        return img


def _line_kernel(length: int, angle_rad: float) -> np.ndarray:
    """Normalised anti-aliased line of ``length`` px at an image angle (0 = along u)."""
    size = length if length % 2 == 1 else length + 1
    k = np.zeros((size, size), np.float32)
    c = 0.5 * (size - 1)
    du, dv = math.cos(angle_rad), math.sin(angle_rad)
    half = 0.5 * (length - 1)
    p0 = (round((c - half * du) * 16), round((c - half * dv) * 16))
    p1 = (round((c + half * du) * 16), round((c + half * dv) * 16))
    cv2.line(k, p0, p1, 1.0, 1, cv2.LINE_AA, 4)
    return k / k.sum()
