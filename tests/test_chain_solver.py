"""The two chain solvers walk the same bisection: the same blocks and values, bit for bit, on chains built to
land reaches exactly on positions, with zero edges, with far apart scales and with a far node."""

from __future__ import annotations

import numpy as np
import pytest

from trustpatrol.common.model.chain_solver import best_cut, solve_chain, solve_chains


def _ring(kind: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positions twice round a ring of random edges, and the robots' speeds."""
    n = int(rng.integers(3, 50))
    m = int(rng.integers(1, min(n, 12)))
    if kind == 0:
        edges = rng.random(n)
    elif kind == 1:  # whole metres and speeds of powers of two: reaches land exactly on positions
        edges = rng.integers(0, 4, n).astype(float)
    elif kind == 2:
        edges = np.round(rng.random(n) * 10, 1) * 1000
    elif kind == 3:  # micrometres beside kilometres
        edges = rng.choice([1e-6, 1.0, 1000.0], n)
    else:  # coincident nodes, tiny edges and a far node
        edges = rng.choice([0.0, 1e-9, 3.0], n) + 1e6 * (rng.random(n) < 0.05)
    speeds = rng.choice([0.5, 1.0, 2.0], m) if kind == 1 else rng.random(m) + 0.1
    return np.concatenate([[0.0], np.cumsum(np.concatenate([edges, edges]))]), speeds


@pytest.mark.parametrize("kind", range(5))
def test_one_chain_at_a_time_gives_every_chains_blocks_of_all_at_once(kind: int) -> None:
    rng = np.random.default_rng(kind)
    for _ in range(60):
        prefix, s = _ring(kind, rng)
        n = (len(prefix) - 1) // 2
        starts, ends, values = solve_chains(prefix, np.arange(n), n, s)
        for cut in range(n):
            one = solve_chain(prefix.tolist(), cut, n, s.tolist())
            assert one == (starts[:, cut].tolist(), ends[:, cut].tolist(), float(values[cut]))


def test_best_cut_is_the_same_solved_cut_by_cut_and_all_at_once() -> None:
    rng = np.random.default_rng(7)
    for trial in range(100):
        prefix, s = _ring(trial % 5, rng)
        n = (len(prefix) - 1) // 2
        assert best_cut(prefix, n, s, scalar_max_nodes=0) == best_cut(prefix, n, s, scalar_max_nodes=n)


def test_the_chain_partitions_value_is_the_optimum_of_every_cut_by_brute_force() -> None:
    """Robots in order on a short chain: the solver's value is the least max block cost over every split."""
    from itertools import combinations

    rng = np.random.default_rng(3)
    for _ in range(40):
        n, m = int(rng.integers(4, 9)), int(rng.integers(2, 4))
        prefix = np.concatenate([[0.0], np.cumsum(rng.integers(0, 5, n - 1).astype(float))]).tolist()
        speeds = rng.choice([0.5, 1.0, 2.0], m).tolist()
        best = min(
            max(2.0 * (prefix[b - 1] - prefix[a]) / speeds[k] for k, (a, b) in enumerate(zip((0, *cuts), (*cuts, n))))
            for cuts in combinations(range(1, n), m - 1)
        )
        assert solve_chain(prefix, 0, n, speeds)[2] == pytest.approx(best, rel=1e-12, abs=1e-12)


def _every_cut(prefix: np.ndarray, n: int, s: np.ndarray) -> tuple[int, list[int], list[int]]:
    """The best cut by solving all of them (the least value, ties to the earliest)."""
    solved = [solve_chain(prefix.tolist(), cut, n, s.tolist()) for cut in range(n)]
    best = min(range(n), key=lambda cut: (solved[cut][2], cut))
    return best, solved[best][0], solved[best][1]


def test_the_cuts_best_cut_skips_could_not_have_won() -> None:
    """Cut by cut, a cut is solved only if it might beat the best so far: the answer is that of solving them all,
    on rings with many exact ties (whole metres) and with micrometres beside kilometres."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        prefix, s = _ring(trial % 5, rng)
        n = (len(prefix) - 1) // 2
        assert best_cut(prefix, n, s, scalar_max_nodes=n) == _every_cut(prefix, n, s)


@pytest.mark.pure_python  # counts the calls through the module's global
def test_best_cut_solves_few_of_the_cuts_of_a_ring_of_random_edges(monkeypatch: pytest.MonkeyPatch) -> None:
    from trustpatrol.common.model import chain_solver

    solved = []
    real = chain_solver.solve_chain
    monkeypatch.setattr(chain_solver, "solve_chain", lambda *args: solved.append(args[1]) or real(*args))
    rng = np.random.default_rng(5)
    edges = rng.random(40)
    prefix = np.concatenate([[0.0], np.cumsum(np.concatenate([edges, edges]))])
    s = rng.random(6) + 0.5
    best, _, _ = best_cut(prefix, 40, s)
    assert best in solved
    assert len(solved) < 40 // 2
