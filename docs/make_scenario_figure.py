"""Generate the scenario figures of docs/scenarios.md from the bundled world files.

    .venv/bin/python docs/make_scenario_figure.py

Writes docs/img/scenario_geometry.png (side and top view of the flight path, the
line, pylons, pad, object, hover point and camera footprint) and the rendered camera
frames docs/img/frame_scenario1.png (inspection pose of Scenario 1) and
docs/img/frame_scenario2.png (hover pose over the object of Scenario 2), plus
frame_scenario2_low_light.png. Everything is read from the world files and the
renderer: nothing is typed in.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from missions.camera import CameraModel, back_project_to_plane
from missions.frames import quat_from_euler
from missions.scenarios import PATH as _PATH
from missions.world import World, conductor_points_enu, load_world, world_path
from sitl.render import Renderer

OUT = Path(__file__).resolve().parent / "img"
# The bundled flight (section 4.3's, the pad beside the line): missions.scenarios.PATH.
PATH = np.array([_PATH.takeoff_start_enu_m, _PATH.climb_end_enu_m, _PATH.inspection_start_enu_m,
                 _PATH.inspection_end_enu_m, _PATH.descent_start_enu_m, _PATH.landing_enu_m])
NORTH = quat_from_euler(0.0, 0.0, math.pi / 2)
HOVER_ABOVE_M = 0.9  # chosen hover offset: straight above the object (see scenario2.toml)


def _footprint(pos: np.ndarray, camera: CameraModel) -> np.ndarray:
    w, h = camera.width_px - 1, camera.height_px - 1
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]], float)
    return back_project_to_plane(corners, pos, NORTH, camera, 0.0)


def geometry_figure(world: World, path: Path) -> None:
    camera = CameraModel()
    obj = world.objects[0]
    hover = np.array(obj.position_m) + np.array([0.0, 0.0, HOVER_ABOVE_M])
    line = conductor_points_enu(world.conductors[0], 50)
    fig, (side, top) = plt.subplots(1, 2, figsize=(13, 5.2),
                                   gridspec_kw={"width_ratios": [2.0, 1.25]})

    # Side view: y (north) against z (up), looking from the east.
    side.plot(PATH[:, 1], PATH[:, 2], "-o", color="tab:blue", label="flight path")
    side.plot(line[:, 1], line[:, 2], color="0.35", lw=2, label="conductor (0.6 m)")
    for p in world.pylons:
        side.plot([p.position_xy_m[1]] * 2, [0, p.height_m], color="0.5", lw=5)
    for pad in world.pads:
        y0 = pad.centre_xy_m[1] - pad.size_xy_m[1] / 2
        side.add_patch(plt.Rectangle((y0, 0), pad.size_xy_m[1], pad.height_m,
                                     color="tab:orange", alpha=0.7, label="take-off pad"))
    side.plot(obj.position_m[1], obj.position_m[2], "s", color="green", ms=9,
              label=f"object ({obj.kind}, on the line)")
    side.plot(hover[1], hover[2], "*", color="red", ms=14, label="hover point (+0.9 m)")
    side.annotate("", xy=(hover[1], hover[2] - 0.02), xytext=(obj.position_m[1],
                  obj.position_m[2] + 0.05), arrowprops={"arrowstyle": "<->", "color": "red"})
    side.text(hover[1] + 0.05, 1.05, "0.9 m", color="red")
    side.plot(1.5, 1.41, "x", color="purple", ms=10, mew=2,
              label="paper's object zone (y~1.5, z~1.41)")
    centre = np.array([1.2, 0.75, 1.5])
    for corner in _footprint(centre, camera)[[1, 2]]:
        side.plot([centre[1], corner[1]], [centre[2], 0.0], ":", color="tab:blue", lw=1)
    side.text(1.6, 0.9, "camera view from\n(1.2, 0.75, 1.5)", fontsize=8, color="tab:blue")
    side.axhline(0.0, color="k", lw=1)
    side.set(xlabel="y (m, north)", ylabel="z (m, up)", title="Side view (from the east)",
             xlim=(-2.2, 3.7), ylim=(-0.1, 2.0), aspect="equal")
    side.legend(fontsize=7, loc="upper left")

    # Top view: x (east) against y (north).
    for d in world.ground.distractors:
        (x0, y0), (x1, y1) = d.start_xy_m, d.end_xy_m
        top.fill_betweenx([y0, y1], x0 - d.width_m / 2, x1 + d.width_m / 2,
                          color=np.array(d.colour_rgb) / 255, alpha=0.6,
                          label=d.kind.replace("_", " "))
    top.plot(PATH[:, 0], PATH[:, 1], "-", color="tab:blue", lw=9, alpha=0.35,
             label="flight path (inspection leg over the line)")
    top.plot(line[:, 0], line[:, 1], color="0.35", lw=2, label="conductor")
    for p in world.pylons:
        top.plot(*p.position_xy_m, "s", color="0.4", ms=8)
    for pad in world.pads:
        top.add_patch(plt.Rectangle((pad.centre_xy_m[0] - pad.size_xy_m[0] / 2,
                                     pad.centre_xy_m[1] - pad.size_xy_m[1] / 2),
                                    *pad.size_xy_m, color="tab:orange", alpha=0.7))
    fp = _footprint(centre, camera)
    top.plot(fp[:, 0], fp[:, 1], "--", color="tab:blue", lw=1, label="camera footprint")
    top.plot(obj.position_m[0], obj.position_m[1], "s", color="green", ms=9)
    top.plot(hover[0], hover[1], "*", color="red", ms=14)
    top.plot(0.0, 1.5, "x", color="purple", ms=10, mew=2,
             label="paper's object zone (x~0, y~1.5)")
    top.set(xlabel="x (m, east)", ylabel="y (m, north)", title="Top view",
            xlim=(-0.6, 3.0), ylim=(-2.2, 3.7), aspect="equal")
    top.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def frame(world: World, pos: np.ndarray, path: Path, *, scale: int = 2) -> None:
    img = Renderer(world).render(pos, NORTH, frame_id=0).image
    cv2.imwrite(str(path), cv2.resize(img, None, fx=scale, fy=scale,
                                      interpolation=cv2.INTER_NEAREST))


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    s1 = load_world(world_path("scenario1"))
    s2 = load_world(world_path("scenario2"))
    geometry_figure(s2, OUT / "scenario_geometry.png")
    frame(s1, np.array([1.2, 0.75, 1.5]), OUT / "frame_scenario1.png")
    hover = np.array(s2.objects[0].position_m) + np.array([0.0, 0.0, HOVER_ABOVE_M])
    frame(s2, hover, OUT / "frame_scenario2.png")
    frame(load_world(world_path("scenario2_low_light")), np.array([1.2, 0.75, 1.5]),
          OUT / "frame_scenario2_low_light.png")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
