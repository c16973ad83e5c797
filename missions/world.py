"""The inspection world: ground, pylons, conductors, foreign objects, pads, lighting.

A world is read from a versioned TOML file (format version 1, see ``docs/scenarios.md``
and the bundled files in ``missions/worlds/``). Reading validates every field: a world
is either fully valid or not loaded, and an error names the file and the field path,
e.g. ``s2.toml: objects[0].size_m: must be > 0, got -1``.

Frame: world ENU (x East, y North, z Up), metres. Angles are degrees in the file
(user-facing) and radians in the dataclasses. Colours are RGB 0..255 in the file and
in the dataclasses (the renderer converts to BGR).

Conductor sag is parabolic: z(s) = chord(s) - 4·sag·s·(1 - s) for the horizontal
fraction s in [0, 1]. For sag/span below 0.1 this differs from a catenary by less than
1 % of the sag, far below anything a QVGA camera resolves.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1

GROUND_TEXTURES = ("grass", "gravel", "asphalt", "soil")
DISTRACTOR_KINDS = ("road", "kerb", "field_edge", "roof_line", "marking")
OBJECT_KINDS = ("vegetation", "debris", "plastic_bag", "kite", "bird_nest")

Rgb = tuple[int, int, int]
Xy = tuple[float, float]
Xyz = tuple[float, float, float]

_DEFAULT_GROUND_RGB: dict[str, Rgb] = {
    "grass": (104, 128, 62), "gravel": (138, 134, 126), "asphalt": (72, 72, 74),
    "soil": (118, 92, 66),
}
_DEFAULT_DISTRACTOR_RGB: dict[str, Rgb] = {
    "road": (78, 78, 80), "kerb": (176, 172, 164), "field_edge": (150, 138, 78),
    "roof_line": (122, 62, 48), "marking": (226, 226, 218),
}
_DEFAULT_OBJECT_RGB: dict[str, Rgb] = {
    "vegetation": (46, 84, 30), "debris": (96, 78, 58), "plastic_bag": (226, 228, 222),
    "kite": (214, 40, 36), "bird_nest": (104, 80, 50),
}
#: Texture size cap per side: keeps a typo in extent_m or texel_m from allocating GBs.
MAX_TEXTURE_SIDE_PX = 8192


class WorldError(ValueError):
    """An invalid world file; the message names the file and the field path."""


# --- the model -------------------------------------------------------------------------


@dataclass(frozen=True)
class Distractor:
    """A straight strip on the ground that a real camera sees under a line.

    Roads, kerbs, field edges, roof lines and painted road markings give long straight
    edges or bands that a Hough line detector can confuse with the conductor.
    ``width_m`` is the strip width; ``dash_m`` and ``gap_m`` (both > 0) make it dashed,
    as a lane marking is (0: solid).
    """

    kind: str
    start_xy_m: Xy
    end_xy_m: Xy
    width_m: float
    colour_rgb: Rgb
    dash_m: float = 0.0
    gap_m: float = 0.0


@dataclass(frozen=True)
class Ground:
    """The ground plane z = 0: texture kind, base colour, textured extent, distractors.

    ``photo``: a bundled ground photograph's name (``ground_photo_names()``) laid instead
    of the kind's procedural noise, ``photo_m_per_px`` metres a pixel, its mean brought to
    ``colour_rgb``.
    """

    texture: str
    colour_rgb: Rgb
    extent_m: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    texel_m: float
    distractors: tuple[Distractor, ...] = ()
    photo: str | None = None
    photo_m_per_px: float = 0.005


@dataclass(frozen=True)
class Pylon:
    """A support: a vertical square column standing on the ground."""

    position_xy_m: Xy
    height_m: float
    width_m: float
    colour_rgb: Rgb


@dataclass(frozen=True)
class Conductor:
    """A conductor between two attachment points, with parabolic sag below the chord.

    ``start_pylon``/``end_pylon`` record the pylon an end was attached to (None when the
    file gave explicit xyz), so that the file can be written back as it was read.
    """

    start_m: Xyz
    end_m: Xyz
    sag_m: float
    diameter_m: float
    colour_rgb: Rgb
    start_pylon: int | None = None
    end_pylon: int | None = None

    @property
    def horizontal_length_m(self) -> float:
        return math.hypot(self.end_m[0] - self.start_m[0], self.end_m[1] - self.start_m[1])


@dataclass(frozen=True)
class ForeignObject:
    """A foreign object, centred at ``position_m``, of characteristic size ``size_m``.

    Either attached to conductor ``conductor`` at horizontal distance ``distance_m``
    from its start (then ``position_m`` is that point of the sagged conductor, the
    object straddling the line), or lying off the line (``conductor`` is None).
    """

    kind: str
    size_m: float
    colour_rgb: Rgb
    position_m: Xyz
    conductor: int | None = None
    distance_m: float | None = None

    @property
    def on_line(self) -> bool:
        return self.conductor is not None


@dataclass(frozen=True)
class Pad:
    """An axis-aligned take-off/landing pad: a box of ``size_xy_m`` and ``height_m``."""

    centre_xy_m: Xy
    size_xy_m: Xy
    height_m: float
    colour_rgb: Rgb

    def contains(self, x_m: float, y_m: float) -> bool:
        return (abs(x_m - self.centre_xy_m[0]) <= 0.5 * self.size_xy_m[0]
                and abs(y_m - self.centre_xy_m[1]) <= 0.5 * self.size_xy_m[1])


@dataclass(frozen=True)
class Spawn:
    """Vehicle start: position of the centre of mass and yaw (ENU, from East, CCW)."""

    position_m: Xyz
    yaw_rad: float


@dataclass(frozen=True)
class ShadowBand:
    """A straight band of shade on the ground (a building's or tree row's shadow)."""

    centre_xy_m: Xy
    angle_rad: float  # direction of the band's long axis, ENU from East, CCW
    width_m: float
    darkness: float  # fraction of light removed inside the band, 0..1


@dataclass(frozen=True)
class Glare:
    """Sun glare in the image: a bright Gaussian spot added after exposure."""

    centre_frac: Xy  # (u, v) as fractions of image width and height
    radius_frac: float  # standard deviation as a fraction of image width
    strength: float  # grey levels added at the centre, 0..255


@dataclass(frozen=True)
class Lighting:
    """Illumination and image conditions.

    Pixel value out = 255·(brightness·in/255)^gamma, then glare, motion blur and
    Gaussian sensor noise of ``noise_std`` grey levels (per channel, independent).
    """

    brightness: float = 1.0
    gamma: float = 1.0
    noise_std: float = 0.0
    motion_blur_px: float = 0.0
    motion_blur_angle_rad: float = math.pi / 2  # image angle: 0 along u (right), pi/2 along v
    sun_direction_rad: float = math.radians(225.0)  # toward the sun, ENU from East, CCW
    sun_elevation_rad: float = math.radians(55.0)
    conductor_shadow_darkness: float = 0.35
    sky_rgb: Rgb = (186, 204, 224)
    shadow_bands: tuple[ShadowBand, ...] = ()
    glare: Glare | None = None

    @property
    def adverse(self) -> bool:
        """True when any image degradation beyond the clean defaults is configured."""
        return (self.brightness != 1.0 or self.gamma != 1.0 or self.noise_std > 0.0
                or self.motion_blur_px >= 1.0 or bool(self.shadow_bands)
                or self.glare is not None)


@dataclass(frozen=True)
class World:
    """A complete, validated inspection world."""

    version: int
    name: str
    notes: str
    seed: int
    ground: Ground
    pylons: tuple[Pylon, ...]
    conductors: tuple[Conductor, ...]
    objects: tuple[ForeignObject, ...]
    pads: tuple[Pad, ...]
    spawn: Spawn
    lighting: Lighting

    def ground_height_m(self, x_m: float, y_m: float) -> float:
        """Height of the supporting surface at (x, y): the top of a pad there, else 0."""
        x0, x1, y0, y1 = self._pads_box
        if not (x0 <= x_m <= x1 and y0 <= y_m <= y1):  # the SITL asks on every tick
            return 0.0
        height = 0.0
        for pad in self.pads:
            if pad.contains(x_m, y_m):
                height = max(height, pad.height_m)
        return height

    @cached_property
    def _pads_box(self) -> tuple[float, float, float, float]:
        """(x min, x max, y min, y max) around every pad, 1 mm wider than ``Pad.contains``
        reaches (its rounding): outside it no pad contains the point."""
        if not self.pads:
            return math.inf, -math.inf, math.inf, -math.inf
        margin = 1e-3
        return (min(p.centre_xy_m[0] - 0.5 * p.size_xy_m[0] for p in self.pads) - margin,
                max(p.centre_xy_m[0] + 0.5 * p.size_xy_m[0] for p in self.pads) + margin,
                min(p.centre_xy_m[1] - 0.5 * p.size_xy_m[1] for p in self.pads) - margin,
                max(p.centre_xy_m[1] + 0.5 * p.size_xy_m[1] for p in self.pads) + margin)


def conductor_points_enu(conductor: Conductor, n: int) -> np.ndarray:
    """``n`` >= 2 points (n, 3) along the sagged conductor, start to end, evenly in s."""
    if n < 2:
        raise ValueError(f"need at least 2 points, got {n}")
    s = np.linspace(0.0, 1.0, n)
    a = np.asarray(conductor.start_m, dtype=float)
    b = np.asarray(conductor.end_m, dtype=float)
    pts = a[None, :] + s[:, None] * (b - a)[None, :]
    pts[:, 2] -= 4.0 * conductor.sag_m * s * (1.0 - s)
    return pts


def conductor_point_at(conductor: Conductor, distance_m: float) -> np.ndarray:
    """Point of the sagged conductor at horizontal distance ``distance_m`` from its start."""
    s = distance_m / conductor.horizontal_length_m
    a = np.asarray(conductor.start_m, dtype=float)
    b = np.asarray(conductor.end_m, dtype=float)
    p = a + s * (b - a)
    p[2] -= 4.0 * conductor.sag_m * s * (1.0 - s)
    return p


# --- reading ---------------------------------------------------------------------------

_MISSING: Any = object()


def _fmt(value: object) -> str:
    return repr(value) if not isinstance(value, str) else f'"{value}"'


class _Table:
    """A TOML table being read: tracks the field path and rejects unknown fields."""

    def __init__(self, data: object, path: str, source: str) -> None:
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            raise WorldError(f"{source}: {path or '<top>'}: must be a table, got {_fmt(data)}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> WorldError:
        return WorldError(f"{self.source}: {self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise self.error(key, "missing required field")
        return default

    def number(self, key: str, default: Any = _MISSING, *, gt: float | None = None,
               ge: float | None = None, lt: float | None = None,
               le: float | None = None) -> float:
        value = self.raw(key, default)
        return _check_number(value, self, key, gt=gt, ge=ge, lt=lt, le=le)

    def integer(self, key: str, default: Any = _MISSING, *, ge: int | None = None,
                lt: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_fmt(value)}")
        if ge is not None and value < ge:
            raise self.error(key, f"must be >= {ge}, got {value}")
        if lt is not None and value >= lt:
            raise self.error(key, f"must be < {lt}, got {value}")
        return value

    def string(self, key: str, default: Any = _MISSING,
               choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_fmt(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {_fmt(value)}")
        return value

    def vector(self, key: str, n: int, default: Any = _MISSING) -> tuple[float, ...]:
        value = self.raw(key, default)
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.error(key, f"must be a list of {n} numbers, got {_fmt(value)}")
        return tuple(_check_number(v, self, f"{key}[{i}]") for i, v in enumerate(value))

    def colour(self, key: str, default: Rgb) -> Rgb:
        value = self.raw(key, list(default))
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise self.error(key, f"must be [r, g, b] with 0..255 integers, got {_fmt(value)}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
                raise self.error(f"{key}[{i}]", f"must be an integer 0..255, got {_fmt(v)}")
        return (value[0], value[1], value[2])

    def table(self, key: str, *, optional: bool = True) -> _Table | None:
        value = self.raw(key, None if optional else _MISSING)
        if value is None:
            return None
        return _Table(value, self.where(key), self.source)

    def tables(self, key: str) -> list[_Table]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise self.error(key, f"must be an array of tables ([[{key}]]), got {_fmt(value)}")
        return [_Table(v, f"{self.where(key)}[{i}]", self.source) for i, v in enumerate(value)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], "unknown field")


def _check_number(value: Any, t: _Table, key: str, *, gt: float | None = None,
                  ge: float | None = None, lt: float | None = None,
                  le: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise t.error(key, f"must be a number, got {_fmt(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise t.error(key, f"must be finite, got {_fmt(value)}")
    if gt is not None and not x > gt:
        raise t.error(key, f"must be > {gt:g}, got {_fmt(value)}")
    if ge is not None and not x >= ge:
        raise t.error(key, f"must be >= {ge:g}, got {_fmt(value)}")
    if lt is not None and not x < lt:
        raise t.error(key, f"must be < {lt:g}, got {_fmt(value)}")
    if le is not None and not x <= le:
        raise t.error(key, f"must be <= {le:g}, got {_fmt(value)}")
    return x


def load_world(path: str | Path) -> World:
    """Read and validate a world file. Raises WorldError (naming file and field)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(f"{path}: cannot read: {exc}") from exc
    return parse_world(text, source=str(path))


def parse_world(text: str, *, source: str = "<string>") -> World:
    """Parse and validate world TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(f"{source}: invalid TOML: {exc}") from exc
    top = _Table(data, "", source)
    version = top.integer("version")
    if version != FORMAT_VERSION:
        raise top.error("version", f"unsupported version {version} (this reader: "
                                   f"{FORMAT_VERSION})")
    name = top.string("name")
    if not name.strip():
        raise top.error("name", "must not be empty")
    notes = top.string("notes", "")
    seed = top.integer("seed", 0, ge=0, lt=2**63)

    pylons = tuple(_read_pylon(t) for t in top.tables("pylons"))
    conductors = tuple(_read_conductor(t, pylons) for t in top.tables("conductors"))
    objects = tuple(_read_object(t, conductors) for t in top.tables("objects"))
    pads = tuple(_read_pad(t) for t in top.tables("pads"))
    ground_t = top.table("ground", optional=False)
    assert ground_t is not None
    ground = _read_ground(ground_t, pylons, pads)
    spawn = _read_spawn(top.table("spawn"), pads)
    lighting = _read_lighting(top.table("lighting"))
    top.finish()
    return World(version=version, name=name, notes=notes, seed=seed, ground=ground,
                 pylons=pylons, conductors=conductors, objects=objects, pads=pads,
                 spawn=spawn, lighting=lighting)


def _read_pylon(t: _Table) -> Pylon:
    pylon = Pylon(
        position_xy_m=t.vector("position_xy_m", 2),  # type: ignore[arg-type]
        height_m=t.number("height_m", gt=0.0, le=100.0),
        width_m=t.number("width_m", 0.08, gt=0.0, le=5.0),
        colour_rgb=t.colour("colour_rgb", (150, 152, 156)),
    )
    t.finish()
    return pylon


def _read_anchor(t: _Table, key: str, pylons: tuple[Pylon, ...]) -> tuple[Xyz, int | None]:
    a = t.table(key, optional=False)
    assert a is not None
    if a.has("xyz_m"):
        if a.has("pylon") or a.has("height_m"):
            raise a.error("xyz_m", "give either xyz_m or pylon + height_m, not both")
        xyz = a.vector("xyz_m", 3)
        if xyz[2] <= 0.0:
            raise a.error("xyz_m[2]", f"must be > 0 (above ground), got {xyz[2]!r}")
        a.finish()
        return (xyz[0], xyz[1], xyz[2]), None
    index = a.integer("pylon", ge=0)
    if index >= len(pylons):
        raise a.error("pylon", f"no such pylon (the file has {len(pylons)}), got {index}")
    pylon = pylons[index]
    height = a.number("height_m", gt=0.0, le=pylon.height_m)
    a.finish()
    return (pylon.position_xy_m[0], pylon.position_xy_m[1], height), index


def _read_conductor(t: _Table, pylons: tuple[Pylon, ...]) -> Conductor:
    start, start_pylon = _read_anchor(t, "start", pylons)
    end, end_pylon = _read_anchor(t, "end", pylons)
    span = math.hypot(end[0] - start[0], end[1] - start[1])
    if span < 0.05:
        raise t.error("end", f"must be at least 0.05 m from start horizontally, got {span:.3g}")
    sag = t.number("sag_m", 0.0, ge=0.0)
    if sag >= min(start[2], end[2]):
        raise t.error("sag_m", f"must leave the conductor above ground (< "
                               f"{min(start[2], end[2]):g}), got {sag!r}")
    conductor = Conductor(
        start_m=start, end_m=end, sag_m=sag,
        diameter_m=t.number("diameter_m", 0.02, gt=0.0, le=0.2),
        colour_rgb=t.colour("colour_rgb", (38, 38, 42)),
        start_pylon=start_pylon, end_pylon=end_pylon,
    )
    t.finish()
    return conductor


def _read_object(t: _Table, conductors: tuple[Conductor, ...]) -> ForeignObject:
    kind = t.string("kind", choices=OBJECT_KINDS)
    size = t.number("size_m", gt=0.0, le=5.0)
    colour = t.colour("colour_rgb", _DEFAULT_OBJECT_RGB[kind])
    on = t.table("on_conductor")
    if on is not None and t.has("position_m"):
        raise t.error("position_m", "give either on_conductor or position_m, not both")
    if on is not None:
        index = on.integer("conductor", ge=0)
        if index >= len(conductors):
            raise on.error("conductor", f"no such conductor (the file has "
                                        f"{len(conductors)}), got {index}")
        length = conductors[index].horizontal_length_m
        distance = on.number("distance_m", ge=0.0, le=length)
        on.finish()
        p = conductor_point_at(conductors[index], distance)
        obj = ForeignObject(kind=kind, size_m=size, colour_rgb=colour,
                            position_m=(float(p[0]), float(p[1]), float(p[2])),
                            conductor=index, distance_m=distance)
    else:
        xyz = t.vector("position_m", 3)
        if xyz[2] < 0.0:
            raise t.error("position_m[2]", f"must be >= 0 (not below ground), got {xyz[2]!r}")
        obj = ForeignObject(kind=kind, size_m=size, colour_rgb=colour,
                            position_m=(xyz[0], xyz[1], xyz[2]))
    t.finish()
    return obj


def _read_pad(t: _Table) -> Pad:
    size = t.vector("size_xy_m", 2)
    for i, v in enumerate(size):
        if v <= 0.0:
            raise t.error(f"size_xy_m[{i}]", f"must be > 0, got {v!r}")
    pad = Pad(centre_xy_m=t.vector("centre_xy_m", 2),  # type: ignore[arg-type]
              size_xy_m=(size[0], size[1]),
              height_m=t.number("height_m", ge=0.0, le=10.0),
              colour_rgb=t.colour("colour_rgb", (196, 120, 40)))
    t.finish()
    return pad


def _default_extent(pylons: tuple[Pylon, ...],
                    pads: tuple[Pad, ...]) -> tuple[float, float, float, float]:
    xs = [p.position_xy_m[0] for p in pylons] + [p.centre_xy_m[0] for p in pads] + [0.0]
    ys = [p.position_xy_m[1] for p in pylons] + [p.centre_xy_m[1] for p in pads] + [0.0]
    margin = 4.0
    return (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)


def _read_ground(t: _Table, pylons: tuple[Pylon, ...], pads: tuple[Pad, ...]) -> Ground:
    texture = t.string("texture", choices=GROUND_TEXTURES)
    colour = t.colour("colour_rgb", _DEFAULT_GROUND_RGB[texture])
    if t.has("extent_m"):
        e = t.vector("extent_m", 4)
        if not (e[0] < e[2] and e[1] < e[3]):
            raise t.error("extent_m", f"must be [x_min, y_min, x_max, y_max] with min < max, "
                                      f"got {list(e)}")
        extent = (e[0], e[1], e[2], e[3])
    else:
        t.raw("extent_m", None)
        extent = _default_extent(pylons, pads)
    texel = t.number("texel_m", 0.005, ge=0.001, le=0.1)
    side_px = max(extent[2] - extent[0], extent[3] - extent[1]) / texel
    if side_px > MAX_TEXTURE_SIDE_PX:
        raise t.error("texel_m", f"texture would be {side_px:.0f} px on a side (max "
                                 f"{MAX_TEXTURE_SIDE_PX}); use a larger texel_m or smaller "
                                 f"extent_m")
    photo = None
    if t.has("photo"):
        photo = t.string("photo", choices=tuple(ground_photo_names()))
    photo_m_per_px = t.number("photo_m_per_px", 0.005, ge=0.0005, le=0.1)
    distractors = []
    for d in t.tables("distractors"):
        kind = d.string("kind", choices=DISTRACTOR_KINDS)
        start = d.vector("start_xy_m", 2)
        end = d.vector("end_xy_m", 2)
        if math.hypot(end[0] - start[0], end[1] - start[1]) < 1e-3:
            raise d.error("end_xy_m", "must differ from start_xy_m")
        distractors.append(Distractor(
            kind=kind, start_xy_m=(start[0], start[1]), end_xy_m=(end[0], end[1]),
            width_m=d.number("width_m", gt=0.0, le=100.0),
            colour_rgb=d.colour("colour_rgb", _DEFAULT_DISTRACTOR_RGB[kind]),
            dash_m=d.number("dash_m", 0.0, ge=0.0, le=100.0),
            gap_m=d.number("gap_m", 0.0, ge=0.0, le=100.0)))
        if (distractors[-1].dash_m > 0.0) != (distractors[-1].gap_m > 0.0):
            raise d.error("gap_m", "dash_m and gap_m go together (both > 0: dashed)")
        d.finish()
    t.finish()
    return Ground(texture=texture, colour_rgb=colour, extent_m=extent, texel_m=texel,
                  distractors=tuple(distractors), photo=photo, photo_m_per_px=photo_m_per_px)


def _read_spawn(t: _Table | None, pads: tuple[Pad, ...]) -> Spawn:
    if pads:
        default_pos: Xyz = (pads[0].centre_xy_m[0], pads[0].centre_xy_m[1], pads[0].height_m)
    else:
        default_pos = (0.0, 0.0, 0.0)
    if t is None:
        return Spawn(position_m=default_pos, yaw_rad=0.0)
    pos = t.vector("position_m", 3, list(default_pos))
    if pos[2] < 0.0:
        raise t.error("position_m[2]", f"must be >= 0, got {pos[2]!r}")
    spawn = Spawn(position_m=(pos[0], pos[1], pos[2]),
                  yaw_rad=math.radians(t.number("yaw_deg", 0.0, ge=-360.0, le=360.0)))
    t.finish()
    return spawn


def _read_lighting(t: _Table | None) -> Lighting:
    if t is None:
        return Lighting()
    bands = []
    for b in t.tables("shadow_bands"):
        centre = b.vector("centre_xy_m", 2)
        bands.append(ShadowBand(
            centre_xy_m=(centre[0], centre[1]),
            angle_rad=math.radians(b.number("angle_deg", ge=-360.0, le=360.0)),
            width_m=b.number("width_m", gt=0.0, le=100.0),
            darkness=b.number("darkness", ge=0.0, le=1.0)))
        b.finish()
    glare = None
    g = t.table("glare")
    if g is not None:
        centre = g.vector("centre_frac", 2)
        glare = Glare(centre_frac=(centre[0], centre[1]),
                      radius_frac=g.number("radius_frac", gt=0.0, le=10.0),
                      strength=g.number("strength", ge=0.0, le=255.0))
        g.finish()
    d = Lighting()
    lighting = Lighting(
        brightness=t.number("brightness", d.brightness, gt=0.0, le=4.0),
        gamma=t.number("gamma", d.gamma, gt=0.0, le=5.0),
        noise_std=t.number("noise_std", d.noise_std, ge=0.0, le=64.0),
        motion_blur_px=t.number("motion_blur_px", d.motion_blur_px, ge=0.0, le=50.0),
        motion_blur_angle_rad=math.radians(t.number(
            "motion_blur_angle_deg", math.degrees(d.motion_blur_angle_rad),
            ge=-360.0, le=360.0)),
        sun_direction_rad=math.radians(t.number(
            "sun_direction_deg", math.degrees(d.sun_direction_rad), ge=-360.0, le=360.0)),
        sun_elevation_rad=math.radians(t.number(
            "sun_elevation_deg", math.degrees(d.sun_elevation_rad), gt=0.0, le=90.0)),
        conductor_shadow_darkness=t.number("conductor_shadow_darkness",
                                           d.conductor_shadow_darkness, ge=0.0, le=1.0),
        sky_rgb=t.colour("sky_rgb", d.sky_rgb),
        shadow_bands=tuple(bands), glare=glare)
    t.finish()
    return lighting


# --- writing ---------------------------------------------------------------------------


def _num(x: float) -> str:
    """Shortest TOML float that reads back to the same double."""
    return repr(float(x))


def _arr(values: tuple[float, ...] | tuple[int, ...]) -> str:
    return "[" + ", ".join(str(v) if isinstance(v, int) else _num(v) for v in values) + "]"


def _deg(rad: float) -> str:
    return _num(round(math.degrees(rad), 9))


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\t", "\\t")
    if "\n" in text:
        return '"""\n' + escaped + '"""'
    return '"' + escaped + '"'


def world_to_toml(world: World) -> str:
    """The world as format-version-1 TOML text, readable by ``parse_world``."""
    out = [f"version = {world.version}", f"name = {_toml_string(world.name)}",
           f"seed = {world.seed}", f"notes = {_toml_string(world.notes)}", ""]
    g = world.ground
    out += ["[ground]", f'texture = "{g.texture}"', f"colour_rgb = {_arr(g.colour_rgb)}",
            f"extent_m = {_arr(g.extent_m)}", f"texel_m = {_num(g.texel_m)}"]
    if g.photo is not None:
        out += [f'photo = "{g.photo}"', f"photo_m_per_px = {_num(g.photo_m_per_px)}"]
    out.append("")
    for d in g.distractors:
        out += ["[[ground.distractors]]", f'kind = "{d.kind}"',
                f"start_xy_m = {_arr(d.start_xy_m)}", f"end_xy_m = {_arr(d.end_xy_m)}",
                f"width_m = {_num(d.width_m)}", f"colour_rgb = {_arr(d.colour_rgb)}"]
        if d.dash_m > 0.0:
            out += [f"dash_m = {_num(d.dash_m)}", f"gap_m = {_num(d.gap_m)}"]
        out.append("")
    for p in world.pylons:
        out += ["[[pylons]]", f"position_xy_m = {_arr(p.position_xy_m)}",
                f"height_m = {_num(p.height_m)}", f"width_m = {_num(p.width_m)}",
                f"colour_rgb = {_arr(p.colour_rgb)}", ""]
    for c in world.conductors:
        out += ["[[conductors]]",
                f"start = {_anchor(c.start_m, c.start_pylon)}",
                f"end = {_anchor(c.end_m, c.end_pylon)}",
                f"sag_m = {_num(c.sag_m)}", f"diameter_m = {_num(c.diameter_m)}",
                f"colour_rgb = {_arr(c.colour_rgb)}", ""]
    for o in world.objects:
        out += ["[[objects]]", f'kind = "{o.kind}"', f"size_m = {_num(o.size_m)}",
                f"colour_rgb = {_arr(o.colour_rgb)}"]
        if o.conductor is not None and o.distance_m is not None:
            out.append(f"on_conductor = {{ conductor = {o.conductor}, "
                       f"distance_m = {_num(o.distance_m)} }}")
        else:
            out.append(f"position_m = {_arr(o.position_m)}")
        out.append("")
    for pad in world.pads:
        out += ["[[pads]]", f"centre_xy_m = {_arr(pad.centre_xy_m)}",
                f"size_xy_m = {_arr(pad.size_xy_m)}", f"height_m = {_num(pad.height_m)}",
                f"colour_rgb = {_arr(pad.colour_rgb)}", ""]
    s = world.spawn
    out += ["[spawn]", f"position_m = {_arr(s.position_m)}", f"yaw_deg = {_deg(s.yaw_rad)}", ""]
    li = world.lighting
    out += ["[lighting]", f"brightness = {_num(li.brightness)}", f"gamma = {_num(li.gamma)}",
            f"noise_std = {_num(li.noise_std)}", f"motion_blur_px = {_num(li.motion_blur_px)}",
            f"motion_blur_angle_deg = {_deg(li.motion_blur_angle_rad)}",
            f"sun_direction_deg = {_deg(li.sun_direction_rad)}",
            f"sun_elevation_deg = {_deg(li.sun_elevation_rad)}",
            f"conductor_shadow_darkness = {_num(li.conductor_shadow_darkness)}",
            f"sky_rgb = {_arr(li.sky_rgb)}", ""]
    if li.glare is not None:
        out += ["[lighting.glare]", f"centre_frac = {_arr(li.glare.centre_frac)}",
                f"radius_frac = {_num(li.glare.radius_frac)}",
                f"strength = {_num(li.glare.strength)}", ""]
    for b in li.shadow_bands:
        out += ["[[lighting.shadow_bands]]", f"centre_xy_m = {_arr(b.centre_xy_m)}",
                f"angle_deg = {_deg(b.angle_rad)}", f"width_m = {_num(b.width_m)}",
                f"darkness = {_num(b.darkness)}", ""]
    return "\n".join(out)


def _anchor(xyz: Xyz, pylon: int | None) -> str:
    if pylon is not None:
        return f"{{ pylon = {pylon}, height_m = {_num(xyz[2])} }}"
    return f"{{ xyz_m = {_arr(xyz)} }}"


# --- bundled worlds --------------------------------------------------------------------


def bundled_world_names() -> list[str]:
    """Names of the worlds shipped in ``missions/worlds/`` (without .toml)."""
    folder = resources.files("missions") / "worlds"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def ground_photo_names() -> list[str]:
    """Names of the ground photographs shipped in ``missions/worlds/photos/`` (a world's
    ``[ground] photo``: only these, never a path a file could point anywhere with)."""
    folder = resources.files("missions") / "worlds" / "photos"
    return sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".jpg"))


def ground_photo_path(name: str) -> Path:
    """Path of a bundled ground photograph by name."""
    if name not in ground_photo_names():
        raise WorldError(f"{name}: no bundled ground photo of that name")
    return Path(str(resources.files("missions") / "worlds" / "photos" / f"{name}.jpg"))


def world_path(name: str) -> Path:
    """Path of a bundled world by name (``"scenario2"``), through importlib.resources."""
    candidate = resources.files("missions") / "worlds" / f"{name}.toml"
    if not candidate.is_file():
        raise WorldError(f"{name}: no bundled world of that name (have: "
                         f"{', '.join(bundled_world_names())})")
    return Path(str(candidate))


def resolve_world(name_or_path: str | Path) -> World:
    """Load a world given a file path or the name of a bundled world."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load_world(p)
    return load_world(world_path(str(name_or_path)))
