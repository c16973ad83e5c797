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
