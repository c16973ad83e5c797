"""``python -m companion.vision IMAGE... --json [--overlay DIR]`` on generated images:
rendered frames, and a synthetic photo-like 1280x720 image (a thin wire over cluttered
textured ground with a road edge, a roof line and the wire's shadow) where the wire must
rank first. Unreadable files give an error line and exit status 1, the others are still
processed."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from missions.frames import quat_from_euler
from missions.world import load_world, world_path
from sitl.render import Renderer

ROOT = Path(__file__).resolve().parents[1]


def photo_like(width: int = 1280, height: int = 720, *, seed: int = 5,
               wire_angle_deg: float = 74.0) -> tuple[np.ndarray, tuple[float, float, float]]:
    """A wire 4 px wide (at 1280 px), light grey, across the frame over multi-scale textured ground
    with stones and twigs, an asphalt road (a long straight step edge), a shingled roof
    (a straight eave line and stripes) and the wire's shadow 70 px beside it. Returns the
    image and the wire's truth (u, v of a point on it, angle in the image, radians).
    Sizes are those of a 1280 px wide image scaled to ``width``: the same scene at
    another resolution."""
    rng = np.random.default_rng(seed)
    k = width / 1280.0

    def noise(sigma: float) -> np.ndarray:
        n = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0),
                             sigma)
        return n / (n.std() + 1e-6)

    tex = 0.5 * noise(max(0.5, 1.5 * k)) + 0.35 * noise(6 * k) + 0.6 * noise(40 * k)
    img = (np.array([70, 120, 110], np.float32)[None, None, :] + 22 * tex[..., None]
           + 8 * noise(max(0.5, 3 * k))[..., None] * np.array([1.0, -0.5, 0.8], np.float32))
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float32)
    road = (uu - 0.25 * vv) < 0.22 * width
    img[road] = np.array([88, 90, 92], np.float32) + 10 * tex[road][:, None]
    roof = ((vv - 0.45 * uu) < 0.16 * height - 0.135 * width) & (uu > 0.3 * width)
    shingle = (np.sin(2 * math.pi * (vv - 0.45 * uu) / (18.0 * k)) > 0.6).astype(np.float32)
    img[roof] = (np.array([48, 60, 128], np.float32) - 25 * shingle[roof][:, None]
                 + 6 * tex[roof][:, None])
    for _ in range(120):
        c = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
        colour = tuple(float(v) for v in rng.uniform(60, 200, 3))
        cv2.circle(img, c, max(1, int(rng.uniform(2, 6) * k)), colour, -1)
    for _ in range(60):
        p = np.array([rng.uniform(0, width), rng.uniform(0, height)])
        a = rng.uniform(0, math.pi)
        q = p + rng.uniform(15, 60) * k * np.array([math.cos(a), math.sin(a)])
        cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), (40, 60, 70),
                 max(1, round(2 * k)),
                 cv2.LINE_AA)
    img = np.clip(img, 0, 255).astype(np.uint8)
    ang = math.radians(wire_angle_deg)
    d = np.array([math.cos(ang), math.sin(ang)])

    def span(u0: float) -> tuple[tuple[int, int], tuple[int, int]]:
        p = np.array([u0, height / 2])
        return tuple((p - 2000 * d).astype(int)), tuple((p + 2000 * d).astype(int))

    shadow = np.zeros((height, width), np.uint8)
    cv2.line(shadow, *span(0.52 * width + 70 * k), 255, max(1, round(5 * k)), cv2.LINE_AA)
    img = (img.astype(np.float32) * (1 - 0.45 * shadow[..., None] / 255.0)).astype(np.uint8)
    cv2.line(img, *span(0.52 * width), (178, 180, 182), max(1, round(4 * k)), cv2.LINE_AA)
    img = np.clip(img.astype(np.float32) + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    return img, (0.52 * width, height / 2, ang)


def _render(world: str, y: float) -> np.ndarray:
    r = Renderer(load_world(world_path(world)))
    return r.render(np.array([1.2, y, 1.5]), quat_from_euler(0, 0, math.pi / 2),
                    frame_id=1).image


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.vision", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=240)


def _dist_to_line(rec: dict, u: float, v: float) -> float:
    x1, y1, x2, y2 = rec["x1"], rec["y1"], rec["x2"], rec["y2"]
    return abs((x2 - x1) * (y1 - v) - (x1 - u) * (y2 - y1)) / math.hypot(x2 - x1, y2 - y1)


@pytest.fixture(scope="module")
def images(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("images")
    out = {}
    for name, img in {"s1": _render("scenario1", 0.75), "s2": _render("scenario2", 0.9),
                      "photo": photo_like()[0]}.items():
        p = d / f"{name}.png"
        assert cv2.imwrite(str(p), img)
        out[name] = p
    broken = d / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    out["broken"] = broken
    return out


def test_json_lines_one_per_image(images: dict[str, Path]) -> None:
    res = _run(str(images["s1"]), str(images["s2"]), str(images["photo"]), "--json")
    assert res.returncode == 0, res.stderr
    recs = [json.loads(line) for line in res.stdout.splitlines()]
    assert [r["image"] for r in recs] == [str(images[k]) for k in ("s1", "s2", "photo")]
    for r in recs:
        assert set(r) == {"image", "width", "height", "lines", "objects"}
        for ln in r["lines"]:
            assert set(ln) == {"x1", "y1", "x2", "y2", "confidence"}
            assert 0.0 <= ln["confidence"] <= 1.0
        for o in r["objects"]:
            assert set(o) == {"x", "y", "w", "h", "on_line", "confidence"}
    s1, s2, photo = recs
    assert (s1["width"], s1["height"]) == (320, 240)
    assert len(s1["lines"]) == 1 and s1["objects"] == []
    assert _dist_to_line(s1["lines"][0], 159.5, 0.0) < 3 and _dist_to_line(s1["lines"][0],
                                                                            159.5, 239.0) < 3
    assert len(s2["objects"]) == 1 and s2["objects"][0]["on_line"] is True
    o = s2["objects"][0]
    assert abs(o["x"] + 0.5 * o["w"] - 159.5) < 8 and abs(o["y"] + 0.5 * o["h"] - 119.5) < 8
    assert (photo["width"], photo["height"]) == (1280, 720)


def test_photo_like_wire_ranks_first(images: dict[str, Path]) -> None:
    _, (u, v, ang) = photo_like()
    res = _run(str(images["photo"]), "--json")
    assert res.returncode == 0, res.stderr
    rec = json.loads(res.stdout)
    lines = rec["lines"]
    assert lines, "no line found in the photo-like image"
    best = lines[0]
    # On the wire: through its point and along its angle (tolerances scaled to 1280 px).
    assert _dist_to_line(best, u, v) < 3 * 4
    got = math.atan2(best["y2"] - best["y1"], best["x2"] - best["x1"]) % math.pi
    assert abs(math.degrees(got - ang)) < 2
    # Nothing else (road edge, eave line, shingles, twigs, shadow) comes close.
    assert best["confidence"] >= 0.8
    assert all(ln["confidence"] < 0.5 * best["confidence"] for ln in lines[1:])


def test_unreadable_files_are_reported_and_the_rest_processed(images: dict[str, Path],
                                                              tmp_path: Path) -> None:
    missing = tmp_path / "nope.png"
    res = _run(str(images["broken"]), str(images["s1"]), str(missing), "--json")
    assert res.returncode == 1
    errors = res.stderr.strip().splitlines()
    assert any(f"error: {images['broken']}: cannot read image" in e for e in errors)
    assert any(f"error: {missing}: no such file" in e for e in errors)
    recs = [json.loads(line) for line in res.stdout.splitlines()]
    assert [r["image"] for r in recs] == [str(images["s1"])]


def test_overlay_and_text_output(images: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "ov"
    res = _run(str(images["s2"]), str(images["photo"]), "--overlay", str(out))
    assert res.returncode == 0, res.stderr
    assert "line #1" in res.stdout and "on the line" in res.stdout
    for name in ("s2", "photo"):
        ov = cv2.imread(str(out / f"{name}_overlay.png"))
        src = cv2.imread(str(images[name]))
        assert ov is not None and ov.shape == src.shape and not np.array_equal(ov, src)


@pytest.mark.parametrize("args", [["--max-lines", "0"], ["--min-confidence", "2"]])
def test_bad_options(images: dict[str, Path], args: list[str]) -> None:
    res = _run(str(images["s1"]), *args)
    assert res.returncode == 2 and "error:" in res.stderr


@pytest.mark.parametrize("size", [(160, 120), (640, 480), (1920, 1080)])
def test_resolutions_without_intrinsics(tmp_path: Path, size: tuple[int, int]) -> None:
    img, (u, v, _) = photo_like(*size, seed=9, wire_angle_deg=100.0)
    p = tmp_path / "w.png"
    cv2.imwrite(str(p), img)
    res = _run(str(p), "--json")
    assert res.returncode == 0, res.stderr
    rec = json.loads(res.stdout)
    assert rec["lines"] and _dist_to_line(rec["lines"][0], u, v) < 3 * size[0] / 320
