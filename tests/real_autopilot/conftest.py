"""Fixtures of the real-autopilot tier: a private network namespace per test.

The autopilots are found through PX4_SITL_DIR and ARDUPILOT_SITL (set by .ci/run when it
finds them); a test is skipped with the reason when its autopilot or the namespace is
not available.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.real_autopilot.netns import NetNamespace, netns_unavailable_reason


@pytest.fixture
def netns() -> Iterator[NetNamespace]:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    with NetNamespace() as ns:
        yield ns
