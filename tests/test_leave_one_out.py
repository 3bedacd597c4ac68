"""The leave-one-out thresholds: numpy's arithmetic float for float on small teams, linear and within
1e-9 relative of the per-robot computation on large ones."""

from __future__ import annotations

import random

import numpy as np
import pytest

from trustpatrol.common.model.leave_one_out import (
    EXACT_LIMIT, leave_one_out_threshold, leave_one_out_thresholds, mean_std,
)
from trustpatrol.common.model.refresh import RefreshError


def _numpy_threshold(values: dict[str, float], robot: str, reference, rho: float, ddof: int, floor: float):
    others = sorted({r for r in reference if r != robot})
    if len(others) < 2:
        return None
    arr = np.asarray([values[r] for r in others], dtype=float)
    mean = float(arr.mean())
    return mean + rho * max(float(arr.std(ddof=ddof)), floor * abs(mean))


def _team(rnd: random.Random, n: int) -> dict[str, float]:
    values = {f"r{i}": rnd.gauss(100.0, 5.0) for i in range(1, n + 1)}
    values["r3"] = 300.0 + rnd.random()  # a poor performer
    return values


@pytest.mark.parametrize("n", [2, 3, 5, 7, 8, 9, 17, 64, 130, 300])
def test_mean_std_is_numpy_float_for_float(n: int) -> None:
    rnd = random.Random(n)
    xs = [rnd.uniform(0, 1000) * 10 ** rnd.randint(-3, 3) for _ in range(n)]
    for ddof in (0, 1):
        assert mean_std(xs, ddof) == (float(np.mean(xs)), float(np.std(xs, ddof=ddof)))


def test_small_teams_equal_the_numpy_rule_exactly() -> None:
    rnd = random.Random(1)
    for _ in range(200):
        values = _team(rnd, rnd.randint(3, EXACT_LIMIT))
        reference = rnd.sample(sorted(values), rnd.randint(0, len(values)))
        rho, ddof, floor = rnd.choice([3.0, 0.0, 1.5]), rnd.choice([0, 1]), rnd.choice([0.0, 0.05])
        got = leave_one_out_thresholds(values, reference, rho=rho, ddof=ddof, sigma_floor=floor)
        for r in values:
            assert got[r] == _numpy_threshold(values, r, reference, rho, ddof, floor)
            assert got[r] == leave_one_out_threshold(values, r, reference, rho, ddof, floor)


@pytest.mark.parametrize("n", [EXACT_LIMIT + 2, 256, 1000])
def test_large_teams_are_within_1e9_of_the_per_robot_rule(n: int) -> None:
    rnd = random.Random(n)
    values = _team(rnd, n)
    values["r7"] = 1e4  # a far outlier among the reference robots
    reference = [r for r in values if rnd.random() < 0.9] + ["r3", "r7"]
    for ddof, floor in ((0, 0.0), (1, 0.05)):
        got = leave_one_out_thresholds(values, reference, rho=3.0, ddof=ddof, sigma_floor=floor)
        for r in values:
            assert got[r] == pytest.approx(_numpy_threshold(values, r, reference, 3.0, ddof, floor), rel=1e-9)


def test_identical_robots_have_no_spread_on_the_linear_path() -> None:
    values = {f"r{i}": 120.0 for i in range(1, EXACT_LIMIT + 10)}
    got = leave_one_out_thresholds(values, values, rho=3.0, ddof=0, sigma_floor=0.0)
    assert all(t == pytest.approx(120.0, rel=1e-12) for t in got.values())


def test_too_few_references_and_bad_input() -> None:
    values = {"r1": 1.0, "r2": 2.0, "r4": 4.0}
    assert leave_one_out_thresholds(values, ["r1", "r2"]) == {"r1": None, "r2": None, "r4": pytest.approx(1.5 + 1.5)}
    with pytest.raises(RefreshError, match="has no value"):
        leave_one_out_thresholds(values, ["r1", "r2", "r9"])
    with pytest.raises(RefreshError, match="ddof=2"):
        leave_one_out_thresholds(values, values, ddof=2)
    with pytest.raises(RefreshError, match="rho"):
        leave_one_out_thresholds(values, values, rho=-1.0)
