"""The leave-one-out thresholds of eq. 4/5: mean + rho * sigma over the *other* reference robots (pure).

Leaving the judged robot out matters: with it in its own statistics an outlier inflates both mean and
sigma and hides itself. ``sigma_floor`` bounds sigma below by ``sigma_floor * |mean|``: a team of
identical simulated robots has sigma = 0, and without a floor a robot 0.1 % slower than the others would
exceed the threshold. 0.0 gives the paper's rule exactly; 0.05 (threshold at least 15 % above the mean
with rho = 3) is the recommended config value.

Arithmetic: up to :data:`EXACT_LIMIT` reference robots each threshold is computed from its own sample
the way numpy computes ``mean`` and ``std`` (pairwise summation, two passes), float for float the values
of the earlier numpy implementation, at a fraction of its per-call cost. A larger team would make that
quadratic (every robot's sample is the whole team but one), so beyond the limit every robot's sums are
the team's sums without its own term, from prefix and suffix sums of the deviations from the team mean:
linear in the team size and equal to the per-robot computation within about 1e-13 relative.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Final

from trustpatrol.common.model.refresh import RefreshError

logger = logging.getLogger(__name__)

__all__ = ["EXACT_LIMIT", "leave_one_out_threshold", "leave_one_out_thresholds", "mean_std"]

_WHERE: Final = "common/model/leave_one_out.py"
#: Largest reference set whose thresholds are computed per robot, exactly as numpy would.
EXACT_LIMIT: Final = 64


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise RefreshError(f"{_WHERE}: {name} must be finite, got {value!r}")
    return value


def _pairwise_sum(xs: Sequence[float], lo: int, n: int) -> float:
    """numpy's float64 ``add.reduce`` (``pairwise_sum``: 8 accumulators in blocks up to 128, halves above)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += xs[i]
        return res
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = xs[lo:lo + 8]
        i = 8
        while i < n - n % 8:
            j = lo + i
            r0 += xs[j]
            r1 += xs[j + 1]
            r2 += xs[j + 2]
            r3 += xs[j + 3]
            r4 += xs[j + 4]
            r5 += xs[j + 5]
            r6 += xs[j + 6]
            r7 += xs[j + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        for j in range(lo + i, lo + n):
            res += xs[j]
        return res
    half = n // 2
    half -= half % 8
    return _pairwise_sum(xs, lo, half) + _pairwise_sum(xs, lo + half, n - half)


def mean_std(xs: Sequence[float], ddof: int = 0) -> tuple[float, float]:
    """``(mean, std)`` of a non-empty sample, bit for bit as ``numpy.mean`` and ``numpy.std(ddof=ddof)``."""
    n = len(xs)
    if n < 8:  # numpy's pairwise sum of fewer than 8 terms adds them left to right: the same loops, inlined
        total = squares_sum = 0.0
        for x in xs:
            total += x
        mean = total / n
        for x in xs:
            squares_sum += (x - mean) * (x - mean)
        return mean, math.sqrt(squares_sum / max(n - ddof, 0))
    mean = _pairwise_sum(xs, 0, n) / n
    squares = [(x - mean) * (x - mean) for x in xs]
    return mean, math.sqrt(_pairwise_sum(squares, 0, n) / max(n - ddof, 0))


def _check_params(rho: float, ddof: int, sigma_floor: float) -> tuple[float, float]:
    rho = _finite("rho", rho)
    sigma_floor = _finite("sigma_floor", sigma_floor)
    if rho < 0.0:
        raise RefreshError(f"{_WHERE}: rho must be >= 0, got {rho!r}")
    if sigma_floor < 0.0:
        raise RefreshError(f"{_WHERE}: sigma_floor must be >= 0, got {sigma_floor!r}")
    if isinstance(ddof, bool) or not isinstance(ddof, int) or ddof < 0:
        raise RefreshError(f"{_WHERE}: ddof must be an int >= 0, got {ddof!r}")
    return rho, sigma_floor


def _sample(values: Mapping[str, float], robots: Iterable[str]) -> list[float]:
    out = []
    for r in robots:
        if r not in values:
            raise RefreshError(f"{_WHERE}: reference robot {r!r} has no value")
        out.append(_finite(f"value of {r}", values[r]))
    return out


def leave_one_out_threshold(
    values: Mapping[str, float],
    robot: str,
    reference: Iterable[str],
    rho: float = 3.0,
    ddof: int = 0,
    sigma_floor: float = 0.0,
) -> float | None:
    """Threshold of eq. 4/5: mean + rho * sigma of ``values`` over ``reference`` robots other than ``robot``.

    Args:
        values: Statistic per robot (M_k^r or A_k^r); must hold every reference robot.
        robot: The robot being judged; left out of the statistics.
        reference: The robots to compare against (the caller passes the trusted set).
        rho: Number of standard deviations, >= 0 (paper: 3).
        ddof: Delta degrees of freedom of the standard deviation (0: population, 1: sample).
        sigma_floor: sigma is ``max(std, sigma_floor * |mean|)``, >= 0; keeps a team of identical
            robots (std 0) from flagging a robot that is marginally slower. 0.0 is the paper's rule.

    Returns:
        The threshold, or None when fewer than 2 reference robots remain (no judgement possible).

    Raises:
        RefreshError: a reference robot has no value, a value is not finite, or a parameter is bad.
    """
    rho, sigma_floor = _check_params(rho, ddof, sigma_floor)
    others = sorted({r for r in reference if r != robot})
    if len(others) < 2:
        return None
    if ddof >= len(others):
        raise RefreshError(f"{_WHERE}: ddof={ddof} needs more than {len(others)} reference robots")
    mean, std = mean_std(_sample(values, others), ddof)
    return mean + rho * max(std, sigma_floor * abs(mean))


def leave_one_out_thresholds(
    values: Mapping[str, float],
    reference: Iterable[str],
    *,
    rho: float = 3.0,
    ddof: int = 0,
    sigma_floor: float = 0.0,
) -> dict[str, float | None]:
    """:func:`leave_one_out_threshold` of every robot in ``values`` (same arguments, same errors), in one pass.

    Exact (numpy's arithmetic) up to :data:`EXACT_LIMIT` reference robots, linear in the team beyond it
    (see the module docstring).
    """
    rho, sigma_floor = _check_params(rho, ddof, sigma_floor)
    ref = sorted(set(reference))
    n = len(ref)
    ref_set = set(ref)
    counts = {r: n - 1 if r in ref_set else n for r in values}  # the size of each robot's sample
    judged = [r for r, m in counts.items() if m >= 2]
    if not judged:
        return dict.fromkeys(values)
    short = next((r for r in judged if ddof >= counts[r]), None)
    if short is not None:
        raise RefreshError(f"{_WHERE}: ddof={ddof} needs more than {counts[short]} reference robots")
    xs = _sample(values, ref)
    out: dict[str, float | None] = dict.fromkeys(values)
    if n <= EXACT_LIMIT:
        index = {name: i for i, name in enumerate(ref)}
        for r in judged:
            i = index.get(r)
            mean, std = mean_std(xs if i is None else xs[:i] + xs[i + 1:], ddof)  # the sample without r, in order
            out[r] = mean + rho * max(std, sigma_floor * abs(mean))
        return out
    center = math.fsum(xs) / n
    dev = [x - center for x in xs]
    # before[i] / after[i]: sums of the deviations (and their squares) of ref[:i] / ref[i + 1:]
    before, after = [(0.0, 0.0)] * n, [(0.0, 0.0)] * n
    s1 = s2 = 0.0
    for i, d in enumerate(dev):
        before[i] = (s1, s2)
        s1 += d
        s2 += d * d
    total = (s1, s2)
    s1 = s2 = 0.0
    for i in range(n - 1, -1, -1):
        after[i] = (s1, s2)
        s1 += dev[i]
        s2 += dev[i] * dev[i]
    index = {name: i for i, name in enumerate(ref)}
    for r in judged:
        i = index.get(r)
        if i is None:
            t1, t2 = total
        else:
            t1, t2 = before[i][0] + after[i][0], before[i][1] + after[i][1]
        m = counts[r]
        mean = center + t1 / m
        std = math.sqrt(max(t2 - t1 * t1 / m, 0.0) / (m - ddof))
        out[r] = mean + rho * max(std, sigma_floor * abs(mean))
    return out
