"""The lockstep runner's model of a lossy, late link (lockstep.link_model)."""

from __future__ import annotations

import pytest

from lockstep.link_model import LinkModel, LinkQuality


def test_a_perfect_link_delivers_at_once_in_order() -> None:
    link: LinkModel[int] = LinkModel()
    for i in range(5):
        link.send(0.1 * i, i)
    assert link.receive(0.4) == [0, 1, 2, 3, 4]
    assert link.receive(1.0) == []


def test_delay_holds_each_message_back() -> None:
    link: LinkModel[str] = LinkModel(LinkQuality(delay_s=0.1))
    link.send(1.0, "a")
    assert link.receive(1.0999) == []
    assert link.receive(1.1) == ["a"]


def test_loss_and_jitter_are_seeded() -> None:
    def run(seed: int) -> tuple[list[int], int]:
        link: LinkModel[int] = LinkModel(LinkQuality(delay_s=0.05, jitter_s=0.04, loss=0.3),
                                         seed=seed)
        got = []
        for i in range(2000):
            link.send(0.02 * i, i)
            got += link.receive(0.02 * i)
        return got + link.receive(1e9), link.lost

    first, lost = run(7)
    assert run(7) == (first, lost)
    assert run(8)[0] != first
    assert lost == 2000 - len(first)
    assert 0.25 < lost / 2000 < 0.35
    assert first != sorted(first)  # 40 ms of jitter at 50 Hz reorders


def test_bad_quality_is_refused() -> None:
    for bad in ({"delay_s": -1.0}, {"jitter_s": float("nan")}, {"loss": 1.0}):
        with pytest.raises(ValueError):
            LinkQuality(**bad)
