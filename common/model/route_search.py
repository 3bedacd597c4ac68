"""2-opt and Or-opt improvement of a closed tour (pure), for ``route.py``.

Two implementations of the same moves, in the same order, with the same arithmetic (so the same tour):
plain Python lists up to :data:`LIST_LIMIT` nodes, numpy beyond. Per call numpy's overhead dominates
small tours: the ``adaptive`` re-planner's tours of 28-32 museum nodes took 7.5 ms each with numpy and
2 ms with lists (300 random node sets, museum and random points with ties: equal tours), and its first
search plans five of them while the authority's loop waits. From about 200 nodes numpy is faster.
"""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["LIST_LIMIT", "MAX_ROUNDS", "local_search"]

#: Largest tour improved on plain lists (measured: lists 34 ms against numpy's 43 ms at 120 random points,
#: 130 against 110 ms at 200).
LIST_LIMIT = 128
#: Safety bound on 2-opt / Or-opt rounds (each improving round shortens the tour by more than the tolerance).
MAX_ROUNDS = 10_000


def local_search(tour: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """2-opt and Or-opt until neither improves the closed tour by more than a relative tolerance."""
    tour = np.asarray(tour, dtype=int).copy()
    if len(tour) < 4:
        return tour
    tol = 1e-12 * max(1.0, float(dist.max()))
    lists = len(tour) <= LIST_LIMIT
    work: list[int] | np.ndarray = [int(v) for v in tour] if lists else tour
    matrix = dist.tolist() if lists else dist
    two_opt, or_opt = (_two_opt_lists, _or_opt_lists) if lists else (_two_opt, _or_opt)
    for _ in range(MAX_ROUNDS):
        improved = two_opt(work, matrix, tol)
        improved = or_opt(work, matrix, tol) or improved
        if not improved:
            return np.array(work, dtype=int)
    logger.warning("local search stopped after %d rounds on %d nodes", MAX_ROUNDS, len(tour))
    return np.array(work, dtype=int)


def _two_opt_lists(tour: list[int], dist: list[list[float]], tol: float) -> bool:
    """:func:`_two_opt` on lists: the first best partner of each edge, the same sums in the same order."""
    n = len(tour)
    improved = False
    for i in range(n - 2):
        a, b = tour[i], tour[i + 1]
        da, db = dist[a], dist[b]
        dab = da[b]
        best, best_j = 0.0, -1
        for j in range(i + 2, n if i > 0 else n - 1):
            c, d = tour[j], tour[(j + 1) % n]
            delta = da[c] + db[d] - dab - dist[c][d]
            if best_j < 0 or delta < best:
                best, best_j = delta, j
        if best_j >= 0 and best < -tol:
            tour[i + 1 : best_j + 1] = tour[i + 1 : best_j + 1][::-1]
            improved = True
    return improved


def _or_opt_lists(tour: list[int], dist: list[list[float]], tol: float) -> bool:
    """:func:`_or_opt` on lists (the first best place each way round; reversed only if strictly better)."""
    n = len(tour)
    improved = False
    for seg_len in (1, 2, 3):
        if n < seg_len + 3:
            break
        for i in range(n):
            rolled = tour[i:] + tour[:i]
            seg, rest = rolled[:seg_len], rolled[seg_len:]
            head, tail = seg[0], seg[-1]
            dh, dt = dist[head], dist[tail]
            gain = dist[rest[-1]][head] + dt[rest[0]] - dist[rest[-1]][rest[0]]
            best_f = best_r = 0.0
            at_f = at_r = -1
            for p in range(len(rest) - 1):
                da, b = dist[rest[p]], rest[p + 1]
                base = da[b]
                fwd = da[head] + dt[b] - base
                rev = da[tail] + dh[b] - base
                if at_f < 0 or fwd < best_f:
                    best_f, at_f = fwd, p
                if at_r < 0 or rev < best_r:
                    best_r, at_r = rev, p
            use_rev = best_r < best_f
            p, extra = (at_r, best_r) if use_rev else (at_f, best_f)
            if extra < gain - tol:
                tour[:] = rest[: p + 1] + (seg[::-1] if use_rev else seg) + rest[p + 1 :]
                improved = True
    return improved


def _two_opt(tour: np.ndarray, dist: np.ndarray, tol: float) -> bool:
    """One pass of best-partner 2-opt moves, in place; True if any move was applied."""
    n = len(tour)
    improved = False
    for i in range(n - 2):
        a, b = tour[i], tour[i + 1]
        js = np.arange(i + 2, n if i > 0 else n - 1)
        if len(js) == 0:
            continue
        c = tour[js]
        d = tour[(js + 1) % n]
        delta = dist[a, c] + dist[b, d] - dist[a, b] - dist[c, d]
        k = int(np.argmin(delta))
        if delta[k] < -tol:
            j = int(js[k])
            tour[i + 1 : j + 1] = tour[i + 1 : j + 1][::-1].copy()
            improved = True
    return improved


def _or_opt(tour: np.ndarray, dist: np.ndarray, tol: float) -> bool:
    """One pass of Or-opt (move a segment of 1-3 nodes elsewhere, either way round), in place."""
    n = len(tour)
    improved = False
    for seg_len in (1, 2, 3):
        if n < seg_len + 3:
            break
        for i in range(n):
            rolled = np.roll(tour, -i)
            seg, rest = rolled[:seg_len], rolled[seg_len:]
            head, tail = seg[0], seg[-1]
            gain = dist[rest[-1], head] + dist[tail, rest[0]] - dist[rest[-1], rest[0]]
            a, b = rest[:-1], rest[1:]
            base = dist[a, b]
            fwd = dist[a, head] + dist[tail, b] - base
            rev = dist[a, tail] + dist[head, b] - base
            best_f, best_r = int(np.argmin(fwd)), int(np.argmin(rev))
            use_rev = rev[best_r] < fwd[best_f]
            p, extra = (best_r, rev[best_r]) if use_rev else (best_f, fwd[best_f])
            if extra < gain - tol:
                piece = seg[::-1] if use_rev else seg
                tour[:] = np.concatenate([rest[: p + 1], piece, rest[p + 1 :]])
                improved = True
    return improved
