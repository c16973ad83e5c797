"""Scenes for the lockstep runner from the bundled worlds (spawn, pads, solids, origin)."""

from __future__ import annotations

from lockstep.runner import Scene
from missions.collision import Obstacles
from missions.frames import DEFAULT_ORIGIN, GeodeticOrigin
from missions.world import World, load_world, world_path


def scene_from_world(world: World, origin: GeodeticOrigin = DEFAULT_ORIGIN) -> Scene:
    return Scene(spawn_enu_m=world.spawn.position_m, spawn_yaw_rad=world.spawn.yaw_rad,
                 ground_height_m=world.ground_height_m, origin=origin,
                 obstacles=Obstacles(world))


def bundled_scene(name: str) -> Scene:
    """Scene of a bundled world by name ("scenario1", "scenario2", ...)."""
    return scene_from_world(load_world(world_path(name)))
