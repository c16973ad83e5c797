from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.sitl_process import SitlProcess, free_instance


@pytest.fixture
def start_sitl() -> Iterator[Callable[..., SitlProcess]]:
    """Factory: start_sitl("--speedup", "4", ...) -> a running SITL on a free instance."""
    started: list[SitlProcess] = []

    def start(*args: str) -> SitlProcess:
        proc = SitlProcess(free_instance(), list(args)).start()
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


@pytest.fixture(scope="session")
def vision_compiled() -> None:
    """The vision's numba kernels (and the SITL's renderer's) compiled into the shared
    cache (missions.numba_cache) before a test starts a companion with a camera under a
    readiness timeout: cold, on a clean clone, they take a minute or more to compile on a
    slow machine, as an install would; the companion and SITL processes then load them
    from the cache (each warms up before it says it is up: tests/test_warm_up.py)."""
    from companion.perception import PerceptionConfig, PerceptionPipeline
    from missions.world import load_world, world_path
    from sitl.render import Renderer

    PerceptionPipeline(PerceptionConfig(ground_z_m=0.0)).warm_up()
    Renderer(load_world(world_path("scenario2"))).warm_up()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "fresh_sitl: the test changes the vehicle (arms, flies, switches modes) "
        "and gets a SITL of its own instead of its module's shared one")
    config.addinivalue_line(
        "markers", "alone: `make test` runs it with no other test beside it (set below, "
        "by module: the real autopilots and the browser tests)")


# `make test` runs the suite in two steps (docs/test-times.md has the measurements):
# 1. the tests marked `alone` (the real autopilots and the browser tests), in one process
#    with nothing of ours beside them: ArduCopter at --speedup 5 beside any other work of
#    the suite, and any two flights at once, starve on 2 shared cores (companions held on
#    "telemetry at 9 Hz", "state 0.83 s old"; the same tests pass alone);
# 2. the rest on 2 pytest-xdist workers in two lanes: every module with a test marked
#    `integration` (it flies our SITL, which slows its clock when starved) in one lane,
#    one test at a time; beside it the modules that start no flight (unit tests,
#    lockstep, vision, campaigns), each module one unit (its module fixtures start once).
# `pytest` on its own runs everything in one process, in the files' order.
FLIGHT_LANE = "flights"


def _module(item: pytest.Item) -> str:
    return Path(item.fspath).relative_to(Path(__file__).parent).as_posix()


def _alone(module: str) -> bool:
    return module.startswith("real_autopilot/") or module == "test_gcs_browser.py"


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    flying = {_module(i) for i in items if i.get_closest_marker("integration")}

    def group(item: pytest.Item) -> str:
        return FLIGHT_LANE if _module(item) in flying else _module(item)

    for item in items:
        if _alone(_module(item)):
            item.add_marker(pytest.mark.alone)
        item.add_marker(pytest.mark.xdist_group(group(item)))
    if getattr(config.option, "dist", "no") == "loadgroup":
        # The flight lane first (the longest unit), so it never starts last and runs alone.
        items.sort(key=lambda item: group(item) != FLIGHT_LANE)
