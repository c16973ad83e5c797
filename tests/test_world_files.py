"""World files: the bundled worlds load, invalid fields are named, nothing half-loads."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from missions.world import (
    World,
    WorldError,
    bundled_world_names,
    conductor_points_enu,
    load_world,
    parse_world,
    resolve_world,
    world_path,
    world_to_toml,
)

EXPECTED = {"scenario1", "scenario2", "scenario2_off_line", "scenario2_low_light", "sagging",
            "two_conductors", "scenario2_urban", "scenario2_crossing"}


def _s2_text() -> str:
    return world_path("scenario2").read_text(encoding="utf-8")


def test_all_expected_worlds_are_bundled() -> None:
    assert set(bundled_world_names()) >= EXPECTED


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bundled_world_loads_and_documents_its_choices(name: str) -> None:
    w = load_world(world_path(name))
    assert w.name == name
    assert w.version == 1
    # Every file records the choices where the paper is inconsistent.
    for topic in ("2 m above ground", "take-off pad", "Pad beside the line"):
        assert topic in w.notes, topic
    if name.startswith("scenario2"):
        for topic in ("x ~ 0.0", "end of the inspected segment", "[0, 0, -0.5]", "0.9 m"):
            assert topic in w.notes, topic
    # The paper's flight: spawn on the 0.3 m pad, 0.95 m beside the line at (0.25, 0),
    # facing +y.
    assert w.spawn.position_m == (0.25, 0.0, 0.3)
    assert w.ground_height_m(0.25, 0.0) == pytest.approx(0.3)
    assert math.degrees(w.spawn.yaw_rad) == pytest.approx(90.0)
    # The conductor is below the 1.5 m flight altitude, under the inspected segment.
    c = w.conductors[0]
    for y in (0.0, 0.75, 1.5):
        pts = conductor_points_enu(c, 501)
        z = float(np.interp(y, pts[:, 1], pts[:, 2]))
        assert 0.3 < z < 1.2
        assert float(np.interp(y, pts[:, 1], pts[:, 0])) == pytest.approx(1.2)


def test_scenario2_object_on_line_inside_segment_with_hover_point_0_9_m() -> None:
    w = load_world(world_path("scenario2"))
    (obj,) = w.objects
    assert obj.on_line and obj.conductor == 0
    x, y, z = obj.position_m
    assert x == pytest.approx(1.2) and z == pytest.approx(0.6)
    assert 0.0 < y < 1.5  # "resume beyond the object" has line left to inspect
    hover = np.array([1.2, y, 1.5])
    assert np.linalg.norm(hover - np.array(obj.position_m)) == pytest.approx(0.9)


def test_off_line_variant_object_is_not_on_the_line() -> None:
    (obj,) = load_world(world_path("scenario2_off_line")).objects
    assert not obj.on_line and obj.conductor is None
    assert abs(obj.position_m[0] - 1.2) > obj.size_m


def test_low_light_variant_is_adverse() -> None:
    li = load_world(world_path("scenario2_low_light")).lighting
    assert li.brightness < 0.5 and li.noise_std > 0 and li.adverse


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_toml_round_trip(name: str) -> None:
    w = load_world(world_path(name))
    again = parse_world(world_to_toml(w), source="dump")
    assert _close(w, again)


def _close(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if hasattr(a, "__dataclass_fields__") and type(a) is type(b):
        return all(_close(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    return a == b


# (text to replace in scenario2.toml, replacement, field path named by the error)
INVALID = [
    ("version = 1", "version = 2", "version"),
    ('name = "scenario2"', 'name = ""', "name"),
    ("size_m = 0.15", "size_m = -1", "objects[0].size_m: must be > 0, got -1"),
    ('kind = "vegetation"', 'kind = "ufo"', "objects[0].kind"),
    ("colour_rgb = [46, 84, 30]", "colour_rgb = [46, 84, 300]", "objects[0].colour_rgb[2]"),
    ("colour_rgb = [46, 84, 30]", "colour_rgb = [46, 84]", "objects[0].colour_rgb"),
    ("distance_m = 2.65", "distance_m = 9.0", "objects[0].on_conductor.distance_m"),
    ("conductor = 0,", "conductor = 3,", "objects[0].on_conductor.conductor"),
    ("on_conductor = { conductor = 0, distance_m = 2.65 }",
     "on_conductor = { conductor = 0, distance_m = 2.65 }\nposition_m = [1, 1, 1]",
     "objects[0].position_m"),
    ("size_m = 0.15", "size_m = 0.15\ncolr = 1", "objects[0].colr: unknown field"),
    ("end = { pylon = 1, height_m = 0.6 }", "end = { pylon = 7, height_m = 0.6 }",
     "conductors[0].end.pylon"),
    ("start = { pylon = 0, height_m = 0.6 }", "start = { pylon = 0, height_m = 0.9 }",
     "conductors[0].start.height_m"),
    ("sag_m = 0.0", "sag_m = 0.7", "conductors[0].sag_m"),
    ("diameter_m = 0.02", "diameter_m = 0", "conductors[0].diameter_m"),
    ('texture = "grass"', 'texture = "lava"', "ground.texture"),
    ("texel_m = 0.005", "texel_m = 0.0001", "ground.texel_m"),
    ("extent_m = [-3.0, -5.0, 5.5, 7.0]", "extent_m = [5.5, -5.0, -3.0, 7.0]", "ground.extent_m"),
    ('kind = "road"', 'kind = "motorway"', "ground.distractors[0].kind"),
    ("width_m = 0.36", "width_m = -0.36", "ground.distractors[0].width_m"),
    ("size_xy_m = [0.6, 0.6]", "size_xy_m = [0.6, 0]", "pads[0].size_xy_m[1]"),
    ("yaw_deg = 90.0", 'yaw_deg = "ninety"', "spawn.yaw_deg: must be a number"),
    ("brightness = 1.0", "brightness = 0", "lighting.brightness"),
    ("noise_std = 2.0", "noise_std = -1", "lighting.noise_std"),
    ("gamma = 1.0", "gamma = nan", "lighting.gamma: must be finite"),
    ("sun_elevation_deg = 55.0", "sun_elevation_deg = 0", "lighting.sun_elevation_deg"),
    ("height_m = 0.7\nwidth_m = 0.08", "width_m = 0.08", "pylons[0].height_m: missing"),
    ("[spawn]", "[spawn\n", "invalid TOML"),
    ("texel_m = 0.005", 'texel_m = 0.005\nphoto = "../../etc/passwd"',
     "ground.photo: must be one of"),
    ("width_m = 0.36", "width_m = 0.36\ndash_m = 0.5",
     "ground.distractors[0].gap_m: dash_m and gap_m"),
]


@pytest.mark.parametrize(("old", "new", "message"), INVALID,
                         ids=[m.split(":")[0] for _, _, m in INVALID])
def test_invalid_field_is_named(old: str, new: str, message: str) -> None:
    text = _s2_text()
    assert old in text
    with pytest.raises(WorldError) as err:
        parse_world(text.replace(old, new, 1), source="s2.toml")
    assert str(err.value).startswith("s2.toml: ")
    assert message in str(err.value)


def test_error_names_the_file_and_nothing_is_half_loaded(tmp_path: Path) -> None:
    bad = tmp_path / "bad_world.toml"
    # The error is in the last table read: everything before it was valid.
    bad.write_text(_s2_text().replace("conductor_shadow_darkness = 0.45",
                                      "conductor_shadow_darkness = 2"), encoding="utf-8")
    result: World | None = None
    with pytest.raises(WorldError, match=r"bad_world\.toml: lighting\.conductor_shadow"):
        result = load_world(bad)
    assert result is None
    with pytest.raises(WorldError, match=r"missing\.toml: cannot read"):
        load_world(tmp_path / "missing.toml")
    # The good file still loads the same after a failure.
    assert load_world(world_path("scenario2")) == load_world(world_path("scenario2"))


def test_world_is_immutable() -> None:
    w = load_world(world_path("scenario1"))
    with pytest.raises(AttributeError):
        w.name = "x"  # type: ignore[misc]
    assert isinstance(w.objects, tuple) and isinstance(w.conductors, tuple)


def test_world_path_and_resolve() -> None:
    with pytest.raises(WorldError, match="no bundled world"):
        world_path("no_such_world")
    assert resolve_world("scenario1") == load_world(world_path("scenario1"))
    assert resolve_world(world_path("sagging")).name == "sagging"


def test_conductor_points_sag_and_ends() -> None:
    c = load_world(world_path("sagging")).conductors[0]
    pts = conductor_points_enu(c, 5)
    assert pts[0] == pytest.approx(c.start_m)
    assert pts[-1] == pytest.approx(c.end_m)
    chord_mid = 0.5 * (np.array(c.start_m) + np.array(c.end_m))
    assert pts[2] == pytest.approx(chord_mid - np.array([0.0, 0.0, c.sag_m]))
    assert np.all(np.diff(pts[:3, 2]) < 0)  # descends to mid-span
    with pytest.raises(ValueError):
        conductor_points_enu(c, 1)


def test_ground_height_pad_and_ground() -> None:
    w = load_world(world_path("scenario1"))
    assert w.ground_height_m(0.25 + 0.29, 0.29) == pytest.approx(0.3)
    assert w.ground_height_m(0.25 + 0.31, 0.0) == 0.0
    assert w.ground_height_m(0.25, 1.5) == 0.0  # the landing point is on the ground


def test_minimal_world_defaults() -> None:
    w = parse_world('version = 1\nname = "tiny"\n[ground]\ntexture = "asphalt"\n',
                    source="tiny.toml")
    assert w.pylons == () and w.objects == () and w.spawn.position_m == (0.0, 0.0, 0.0)
    assert not w.lighting.adverse
    x0, y0, x1, y1 = w.ground.extent_m
    assert x0 < 0 < x1 and y0 < 0 < y1
