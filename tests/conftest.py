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
    """The vision's numba kernels compiled into the shared cache (missions.numba_cache)
    before a test starts a companion with a camera under a readiness timeout: cold, on
    a clean clone, they take a minute or more to compile on a slow machine, as an
    install would; the companion process then loads them from the cache."""
    from companion.perception import PerceptionConfig, PerceptionPipeline

    PerceptionPipeline(PerceptionConfig(ground_z_m=0.0)).warm_up()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "fresh_sitl: the test changes the vehicle (arms, flies, switches modes) "
        "and gets a SITL of its own instead of its module's shared one")


# pytest-xdist (`make test`: -n 2 --dist loadgroup --no-loadscope-reorder; docs/test-times.md).
# The real autopilots and the browser tests are one unit, started first and run on one
# worker one test at a time, beside the rest on the other: mostly waiting (PX4 SIH flies
# in real time; the tier used 30 % of a core), but two real flights at once, or one beside
# chromium's software WebGL, starve each other on 2 shared cores (run with 3 workers:
# companions held on "telemetry at 7 Hz", "state time jumped 2 s").
SERIAL_GROUP = "real-autopilots-and-browser"


def _group(item: pytest.Item) -> str:
    path = Path(item.fspath)
    if path.parent.name == "real_autopilot" or path.name == "test_gcs_browser.py":
        return SERIAL_GROUP
    # Otherwise a module is one unit: its module-scoped fixtures (a shared SITL) start once.
    return path.name


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    if getattr(config.option, "dist", "no") != "loadgroup":
        return  # without xdist the order stays the files' order
    # Longest first, so that no long unit starts last and runs alone: the serial group,
    # then the modules that start processes, then the rest, each in collection order.
    slow_modules = {_group(i) for i in items if i.get_closest_marker("integration")}

    def rank(item: pytest.Item) -> int:
        group = _group(item)
        return 0 if group == SERIAL_GROUP else 1 if group in slow_modules else 2

    items.sort(key=rank)
