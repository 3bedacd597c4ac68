"""The min-max chain cuts of ``partition.py``: bisection on the largest block cost with an exact greedy test (pure).

Chain ``c`` is the node indices ``c .. c + n - 1`` at the non-decreasing positions ``prefix``; robot ``k`` takes
the ``k``-th block at cost ``2 * span / speed_k``. The bisection keeps ``lo`` (the greedy does not cover the chain)
and ``hi`` (it does) and halves until ``hi - lo <= 1e-14 hi``; the blocks are the capped greedy's at ``hi``. Two
solvers walk the same bisection and give the same blocks, bit for bit (``tests/test_chain_solver.py``):

* :func:`solve_chains`, numpy: every chain at once, a few array operations per robot and step. For tours of
  more than :data:`SCALAR_MAX_NODES` nodes.
* :func:`solve_chain`, one chain in plain floats. It also skips every greedy test that an earlier one already
  answers: a test that fails at ``v`` names the least value at which some robot would reach one node further (no
  test below it can pass), one that passes the largest block cost it used (every test from it passes), each
  moved by a margin far above the rounding of the test's own arithmetic. On the museum 18 of 52 steps run the
  test. For the small chains of a re-plan: numpy's call overhead is most of ``solve_chains`` there.

:func:`best_cut` solves every cut of a closed tour with the one that suits its size.
"""

from __future__ import annotations

import logging
from bisect import bisect_right
from typing import Final

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["SCALAR_MAX_NODES", "best_cut", "solve_chain", "solve_chains"]

#: Relative width at which the bisection stops (the result is then optimal up to floating-point rounding: the
#: value returned is the max cost of real blocks, within this of the optimum).
BISECTION_RTOL: Final = 1e-14
BISECTION_MAX_STEPS: Final = 400
#: :func:`best_cut` solves the cuts one by one for a tour of at most this many nodes (the museum has 32). Compiled,
#: that is 2.4 times as fast as all at once on the museum, and pure 1.15 times as slow; at 64 nodes, pure, 2.3.
SCALAR_MAX_NODES: Final = 48
#: How far (relative to the position) a skip bound is moved away from the breakpoint it was computed for: 64 units
#: in the last place, where a test's reach and the bound's own arithmetic are off by about 3 together.
_MARGIN: Final = 64 * float(np.finfo(float).eps)
#: :func:`best_cut` skips a cut whose greedy test fails at the best value so far grown by this much of itself (and
#: each reach by as much of its position): some ten million times the rounding of the test's arithmetic. A cut
#: within it of the best is solved in full.
_SKIP_MARGIN: Final = 1e-9


def best_cut(prefix: np.ndarray, n: int, s: np.ndarray, scalar_max_nodes: int = SCALAR_MAX_NODES,
             ) -> tuple[int, list[int], list[int]]:
    """The cut of a closed tour of ``n`` nodes (``prefix``: positions twice round) whose chain has the smallest
    value (ties: the earliest), with its blocks' starts and ends. Requires ``n > len(s)``. Solved one cut at a
    time when ``n <= scalar_max_nodes``, else all at once. One at a time, a cut whose greedy test fails just above
    the best value so far is not solved: its value is larger (on a ring of random edges, most of the cuts)."""
    if n <= scalar_max_nodes:
        positions, speeds = prefix.tolist(), s.tolist()
        best, best_starts, best_ends, best_value = -1, [], [], 0.0
        for cut in range(n):
            if best >= 0 and (best_value == 0.0 or _fails_beyond(positions, cut, cut + n, best_value, speeds)):
                continue  # its value is above the best so far (none is below 0): it cannot be the answer
            starts, ends, value = solve_chain(positions, cut, n, speeds)
            if best < 0 or value < best_value:
                best, best_starts, best_ends, best_value = cut, starts, ends, value
        return best, best_starts, best_ends
    block_starts, block_ends, values = solve_chains(prefix, np.arange(n), n, s)
    best = int(np.argmin(values))
    return best, block_starts[:, best].tolist(), block_ends[:, best].tolist()


def solve_chain(prefix: list[float], start: int, n: int, speeds: list[float]) -> tuple[list[int], list[int], float]:
    """One chain's blocks (starts, ends) and value, as :func:`solve_chains` gives them. Requires ``n > len(speeds)``."""
    end = start + n
    lo, hi = 0.0, 2.0 * (prefix[end - 1] - prefix[start]) / min(speeds)
    here, reached = [0.0] * len(speeds), [0] * len(speeds)
    for _ in range(BISECTION_MAX_STEPS):
        if _probe(prefix, start, end, hi, speeds, here, reached):
            break
        hi = hi * (1.0 + 1e-12) + 1e-300
    if _probe(prefix, start, end, lo, speeds, here, reached):  # a chain of coincident nodes
        hi = 0.0
    below, above = lo, hi  # every test below ``below`` fails, every test from ``above`` passes
    for _ in range(BISECTION_MAX_STEPS):
        if not hi - lo > BISECTION_RTOL * hi:
            break
        mid = 0.5 * (lo + hi)
        if mid >= above:
            hi = mid
        elif mid < below:
            lo = mid
        elif _probe(prefix, start, end, mid, speeds, here, reached):
            hi = mid
            bound = _largest_cost(prefix, end, speeds, here, reached)
            if bound < above:
                above = bound if bound > below else below
        else:
            lo = mid
            bound = _least_reach(prefix, speeds, here, reached)
            if bound > below:
                below = bound if bound < above else above
    else:
        logger.warning("chain_cuts: bisection stopped after %d steps", BISECTION_MAX_STEPS)
    return _capped_blocks(prefix, start, end, hi, speeds)


def _probe(prefix: list[float], start: int, end: int, value: float, speeds: list[float], here: list[float],
           reached: list[int]) -> bool:
    """:func:`_feasible` of one chain, keeping where each robot started (``here``, a position) and the index it
    reached (a reach past the end stops there: the test's answer is the same)."""
    pos, half = start, 0.5 * value
    for k in range(len(speeds)):
        at = prefix[pos]
        pos = _reach(prefix, at + speeds[k] * half, pos, end)
        here[k], reached[k] = at, pos
        if pos == end:
            for j in range(k + 1, len(speeds)):  # the robots after it have nothing to take
                here[j], reached[j] = prefix[end - 1], end
            return True
    return False


def _fails_beyond(prefix: list[float], start: int, end: int, value: float, speeds: list[float]) -> bool:
    """Whether the greedy test fails even a little above ``value``: at ``value`` grown by :data:`_SKIP_MARGIN`,
    each reach moved out by as much of its position. Then no split of the chain has blocks that all cost ``value``
    or less, whatever the rounding of the solver's own arithmetic (some 1e-16 of a position): its value is above."""
    grown = 1.0 + _SKIP_MARGIN
    pos, half = start, 0.5 * value * grown
    for k in range(len(speeds)):
        pos = _reach(prefix, (prefix[pos] + speeds[k] * half) * grown, pos, end)
        if pos == end:
            return False
    return True


def _reach(prefix: list[float], limit: float, pos: int, end: int) -> int:
    """``bisect_right(prefix, limit, pos, end)``, walked from ``pos``: a probe's robots walk the chain once between
    them, a few nodes each. Compiled, a ``bisect_right`` call cost some 700 instructions (its arguments boxed and
    parsed, a rich comparison a step): the museum's ``best_cut`` took 7.5 M instructions, 4.1 M walked and with this
    module's constants ``Final`` (pure, bisected 15 M, walked 20 M)."""
    while pos < end and prefix[pos] <= limit:
        pos += 1
    return pos


def _largest_cost(prefix: list[float], end: int, speeds: list[float], here: list[float], reached: list[int]) -> float:
    """After a test that passed: a value from which every test passes (each robot reaches its last node again)."""
    bound = 0.0
    for k in range(len(speeds)):
        at = prefix[(reached[k] if reached[k] < end else end) - 1]
        cost = 2.0 * (at + _MARGIN * at - here[k]) / speeds[k]
        if cost > bound:
            bound = cost
    return bound


def _least_reach(prefix: list[float], speeds: list[float], here: list[float], reached: list[int]) -> float:
    """After a test that failed: a value below which every test fails (no robot reaches the node after its last)."""
    bound = float("inf")
    for k in range(len(speeds)):
        at = prefix[reached[k]]  # before the chain's end: the test failed
        cost = 2.0 * (at - _MARGIN * at - here[k]) / speeds[k]
        if cost < bound:
            bound = cost
    return bound


def _capped_blocks(prefix: list[float], start: int, end: int, value: float, speeds: list[float],
                   ) -> tuple[list[int], list[int], float]:
    """:func:`_greedy_blocks` (capped) of one chain, and the largest block cost."""
    m, pos, half = len(speeds), start, 0.5 * value
    starts, ends, worst = [0] * m, [0] * m, 0.0
    for k in range(m):
        last = bisect_right(prefix, prefix[pos if pos < end - 1 else end - 1] + half * speeds[k]) - 1
        cap = end - 1 - (m - 1 - k)
        new = (last if last < cap else cap) + 1
        new = new if new > pos else pos
        cost = 2.0 * (prefix[new - 1] - prefix[pos]) / speeds[k]
        worst = cost if cost > worst else worst  # every block has a node: costs are >= 0
        starts[k], ends[k], pos = pos, new, new
    return starts, ends, worst


def solve_chains(prefix: np.ndarray, starts: np.ndarray, n: int, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Solve several chains of ``n`` nodes at once (chain ``c``: ``starts[c] .. starts[c] + n - 1``). Requires
    ``n > len(s)``. Returns per-robot block starts and ends, shape ``(m, C)``, and each chain's value, ``(C,)``."""
    starts = np.asarray(starts, dtype=np.int64)
    ends = starts + n
    span = prefix[ends - 1] - prefix[starts]
    lo = np.zeros(len(starts))
    hi = 2.0 * span / s.min()  # the slowest robot alone could sweep the whole chain (up to rounding)
    for _ in range(BISECTION_MAX_STEPS):
        ok = _feasible(prefix, starts, ends, hi, s)
        if ok.all():
            break
        hi = np.where(ok, hi, hi * (1.0 + 1e-12) + 1e-300)
    free = _feasible(prefix, starts, ends, lo, s)  # zero-length chains (or coincident nodes)
    hi = np.where(free, 0.0, hi)
    for _ in range(BISECTION_MAX_STEPS):
        open_ = hi - lo > BISECTION_RTOL * hi
        if not open_.any():
            break
        mid = np.where(open_, 0.5 * (lo + hi), hi)
        ok = _feasible(prefix, starts, ends, mid, s)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    else:
        logger.warning("chain_cuts: bisection stopped after %d steps", BISECTION_MAX_STEPS)
    block_starts, block_ends = _greedy_blocks(prefix, starts, ends, hi, s, cap=True)
    costs = 2.0 * (prefix[block_ends - 1] - prefix[block_starts]) / s[:, None]
    return block_starts, block_ends, costs.max(axis=0)


def _greedy_blocks(
    prefix: np.ndarray, starts: np.ndarray, ends: np.ndarray, value: np.ndarray, s: np.ndarray, cap: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Each robot in turn takes the longest segment of cost <= value (capped to leave a node for each later robot)."""
    m = s.size
    pos = starts.copy()
    out_start = np.empty((m, len(starts)), dtype=np.int64)
    out_end = np.empty_like(out_start)
    for k in range(m):
        here = np.minimum(pos, ends - 1)
        last = np.searchsorted(prefix, prefix[here] + 0.5 * value * s[k], side="right") - 1
        last = np.minimum(last, ends - 1 - (m - 1 - k) if cap else ends - 1)
        new_pos = np.maximum(last + 1, pos)
        out_start[k], out_end[k] = pos, new_pos
        pos = new_pos
    return out_start, out_end


def _feasible(prefix: np.ndarray, starts: np.ndarray, ends: np.ndarray, value: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Whether the uncapped greedy (:func:`_greedy_blocks`) covers each chain: its last block end only, with the same
    arithmetic (the bisection calls it about 60 times per chain partition, and the blocks' bookkeeping was half its
    numpy calls). The greedy's ``max(.., pos)`` is left out: a reach from ``prefix[here] + x``, x >= 0, is past
    ``here`` (side right). Nor are reaches clamped to the chain's end: a reach at or past it stays there (prefix does
    not fall), so ``pos >= ends`` is the same; ``take`` clips an index past the positions to the last one."""
    pos, reach = starts, np.multiply.outer(s, 0.5 * value)  # reach[k] = 0.5 * value * s[k], as the greedy's
    for k in range(s.size):
        pos = prefix.searchsorted(prefix.take(pos, mode="clip") + reach[k], side="right")
    return pos >= ends
