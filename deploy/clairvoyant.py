"""The ``clairvoyant`` baseline's search: the best static assignment for poor robots known at t = 0.

Beyond the paper; a bound to compare strategies with (G* = (naive - s) / (naive - clairvoyant)), not a
strategy to deploy. Told who is poor (``robots.poor``) and the poor speed distribution (``robots.poor_*``),
it builds the candidate plans of ``authority/core/replan.py`` (the assignment as partitioned, every
room-preserving share of the poor robots' nodes from 0 nodes up, a share of one node at each of their
nodes, the chain partition with speeds) for several believed poor speeds (the distribution's clip
minimum, its mean minus one sd, its mean: the slow tail decides M_k^r, but which tail is for the
simulation to say), and scores each distinct candidate by *simulating* it: the in-process driver runs
the scenario from that assignment (``map.blocks``) for the seeds :data:`SEARCH_SEEDS` (fixed, not the
run's: the bound is one plan per scenario, as a static deployment would be); the :data:`FINALISTS` best
are simulated again over :data:`FINAL_SEEDS`, and the one with the lowest mean ``running_max_mean_s``
there wins (ties: the first). The second round is against the winner's curse of three seeds: on
patrolling_sim's cumberland map (66 nodes, 4 robots, r1 poor) the best of three seeds left the poor robot
13 nodes, which its slow draws of seeds 4 and 5 made the bound worse than ``adaptive`` (811.6 s against
755.0 s over seeds 1-5); a plan that keeps it one node is as good on seeds 1-3 and steady on all.

Told the onset too (``robots.poor_onset_s``), the plan takes over at the first period end from the onset
(``map.blocks_from_s``; the default partition until then): a plan from t = 0 would waste a poor robot
that is still good (museum, onset 600 s: 93.7 s, beaten by adaptive's 88.3 s, which no bound may be).

The search runs in the run layer before the run (``launcher.execute_run``), so both drivers start from
the plan it found; results are cached per scenario for the life of the process, and the key leaves the
seed out, so a sweep's trials pay once.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from typing import TYPE_CHECKING

import msgspec
import msgspec.structs

from trustpatrol.authority.core.replan import candidate_plans
from trustpatrol.common.model.plans import RouteCache
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.model.world import build_world

if TYPE_CHECKING:
    from trustpatrol.common.model.config import Scenario

logger = logging.getLogger(__name__)

__all__ = ["FINALISTS", "FINAL_SEEDS", "SEARCH_SEEDS", "Candidate", "searched_plan", "with_searched_plan"]

#: The seeds each candidate is simulated over (a sweep's first trials use the same).
SEARCH_SEEDS = (1, 2, 3)
#: How many of the best candidates over SEARCH_SEEDS are simulated again over FINAL_SEEDS.
FINALISTS = 5
#: The seeds of the second round: 10, the first 3 included (their runs are reused).
FINAL_SEEDS = tuple(range(1, 11))


#: A candidate: robot -> its nodes, and the robots that share one tour over theirs (``map.tour_robots``).
Candidate = tuple[dict[str, list[int]], list[str]]


def _with_blocks(scenario: Scenario, candidate: Candidate, **fields: object) -> Scenario:
    """``scenario`` started from ``candidate`` at the poor robots' onset (other fields replaced)."""
    blocks, tour = candidate
    mp = msgspec.structs.replace(scenario.map, blocks=blocks, tour_robots=tour,
                                 blocks_from_s=scenario.robots.poor_onset_s)
    return msgspec.structs.replace(scenario, map=mp, **fields)


def _candidates(scenario: Scenario) -> list[Candidate]:
    """Every distinct candidate assignment (see the module docstring), the partition as built first."""
    world = build_world(scenario)
    rc = scenario.robots
    owners = {v: r for r, nodes in world.partition.blocks.items() for v in nodes}
    starts = {r: plan_route(world.graph, block).order[0] for r, block in world.partition.blocks.items() if block}
    anchors = {r: starts.get(r) for r in rc.poor}
    believed = sorted({rc.poor_speed_min, max(rc.poor_speed_min, rc.poor_speed_mean - rc.poor_speed_std),
                       rc.poor_speed_mean})
    seen: list[Candidate] = []
    routes = RouteCache(world.graph)
    for poor_speed in believed:
        speeds = {r: (poor_speed if r in rc.poor else rc.speed) for r in world.robots}
        for plan in candidate_plans(world.graph, owners, world.robots, speeds, anchors, rc.turn_rate, routes,
                                    positions=starts, speed=rc.speed, any_kept=True):
            candidate = ({r: list(nodes) for r, nodes in plan.blocks.items()}, sorted(plan.entries))
            if candidate not in seen:
                seen.append(candidate)
    return seen


def _score(scenario: Scenario, candidate: Candidate, seeds: tuple[int, ...]) -> list[float]:
    """``running_max_mean_s`` of ``candidate`` for each of ``seeds`` (in-process runs)."""
    from trustpatrol.deploy.inprocess import InProcessRun

    values = []
    for seed in seeds:
        run = InProcessRun(_with_blocks(scenario, candidate, seed=seed)).run()
        team = [row.running_max_s for row in run.authority.records.team]
        values.append(sum(team) / len(team) if team else float("inf"))
    return values


@lru_cache(maxsize=32)
def _search(encoded: bytes) -> str:
    from trustpatrol.common.model.config import Scenario

    scenario = msgspec.json.decode(encoded, type=Scenario)
    first = [(_score(scenario, c, SEARCH_SEEDS), i, c) for i, c in enumerate(_candidates(scenario))]
    finalists = sorted(first, key=lambda s: (_mean(s[0]), s[1]))[:FINALISTS]
    more = tuple(seed for seed in FINAL_SEEDS if seed not in SEARCH_SEEDS)
    final = [(_mean(values + _score(scenario, c, more)), i, c) for values, i, c in finalists]
    best = min(final, key=lambda s: (s[0], s[1]))
    logger.info("clairvoyant: %d candidates, best %.1f s over %d seeds (%s; partition as built: %.1f s over %d)",
                len(first), best[0], len(FINAL_SEEDS), "a tour" if best[2][1] else "owned blocks",
                _mean(first[0][0]), len(SEARCH_SEEDS))
    return msgspec.json.encode(best[2]).decode()


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def searched_plan(scenario: Scenario) -> Candidate:
    """The best static assignment for ``scenario``'s poor robots, and the robots on its tour (module docstring)."""
    key = msgspec.json.encode(_with_blocks(scenario, ({}, []), seed=0))  # one search for every seed
    return msgspec.json.decode(_search(key).encode(), type=tuple[dict[str, list[int]], list[str]])


def with_searched_plan(scenario: Scenario) -> Scenario:
    """``scenario`` started from :func:`searched_plan` when its policy asks for it and it has no blocks yet."""
    if not scenario.policy.searched_plan or scenario.map.blocks or not scenario.robots.poor:
        return scenario
    return _with_blocks(scenario, searched_plan(scenario))
