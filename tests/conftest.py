from __future__ import annotations

from collections.abc import Callable, Iterator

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
