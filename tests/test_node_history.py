"""The local monitor's NodeHistory gives the A_k^v of a RefreshTracker fed the same visits (late ones included)."""

from __future__ import annotations

import math
import random

import pytest

from trustpatrol.agents.core.node_history import NodeHistory
from trustpatrol.common.model.refresh import OutOfOrderVisitError, RefreshError, RefreshTracker, UnknownNodeError


def _visits(seed: int, n: int = 400) -> list[tuple[int, str, float]]:
    """Visits in mostly rising time, one in five up to 40 s late (as a retransmission arrives)."""
    rng, t, out = random.Random(seed), 0.0, []
    for _ in range(n):
        t += rng.uniform(0.0, 5.0)
        late = rng.uniform(0.0, 40.0) if rng.random() < 0.2 else 0.0
        out.append((rng.randrange(6), f"r{rng.randrange(1, 4)}", max(0.0, t - late)))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_same_averages_as_the_refresh_tracker(seed: int) -> None:
    history, tracker = NodeHistory(range(6)), RefreshTracker(range(6), 0.0, 4)
    for step, (node, robot, t) in enumerate(_visits(seed)):
        assert history.record_visit(node, t) == tracker.record_visit(node, robot, t)
        if step % 7 == 0:
            now = tracker._latest + 1.5
            for v in range(6):
                for period in (10.0, 60.0, 1e6):
                    assert history.node_average_refresh(v, now, period) == tracker.node_average_refresh(v, now, period)
                assert history.last_visit(v) == tracker.last_visit(v)
            assert history.node_averages([4, 0, 2], now, 60.0) == [history.node_average_refresh(v, now, 60.0)
                                                                   for v in (4, 0, 2)]


@pytest.mark.pure_python
def test_the_trackers_errors() -> None:
    history = NodeHistory(range(3), t0=5.0)
    with pytest.raises(UnknownNodeError):
        history.record_visit(9, 6.0)
    with pytest.raises(UnknownNodeError):
        history.record_visit("1", 6.0)  # type: ignore[arg-type]
    for t in (4.0, math.nan, math.inf):
        with pytest.raises(OutOfOrderVisitError):
            history.record_visit(1, t)
    history.record_visit(1, 20.0)
    with pytest.raises(OutOfOrderVisitError):
        history.node_average_refresh(1, 19.0, 10.0)  # before the latest visit
    with pytest.raises(RefreshError):
        history.node_average_refresh(1, 21.0, 0.0)
    with pytest.raises(UnknownNodeError):
        history.last_visit(7)
    with pytest.raises(UnknownNodeError):
        history.node_averages([1, 7], 21.0, 10.0)
    with pytest.raises(OutOfOrderVisitError):
        history.node_averages([1, 2], 19.0, 10.0)
    assert history.node_averages([], 21.0, 10.0) == []
    assert history.node_average_refresh(2, 25.0, 10.0) == 20.0  # never visited: its open gap since t0
