"""The gap closed by each strategy, the targets of issue 10 (in-process): ``python -m trustpatrol.experiments.targets``.

For every map and strategy, over seeds 1..N (paired by seed):

* ``M``: the mean over seeds of ``running_max_mean_s`` (the team's M_k^R averaged over the periods);
* ``G``: (naive - s) / (naive - all-perform) per seed, averaged; ``G*``: the same against ``clairvoyant``;
* ``Gw``: G computed on the node-based worst average idleness (patrolling_sim's ``worst_avg``), so that a
  plan that only hides the bottleneck from M_k^R shows; ``Gw/G`` is the issue's 0.8 check;
* ``detect``: the largest, over seeds, time from the poor robots' onset to their first untrusted
  transition, in patrol periods P (``miss``: some seed never untrusted one);
* ``false``: good robots ever untrusted, summed over seeds.

Maps: ``museum`` (r3 poor), ``museum-r3r6`` and ``museum-r3r1`` (two poor), the patrolling_sim maps
``grid`` and ``example`` (4 robots, r2 poor), ``rooms`` (a generated 2 x 3 room grid, 6 robots, r2 poor);
not tuned to: ``diag`` (patrolling_sim's DIAG_labs, 27 nodes, 4 robots, r2 poor) and generated room grids
of other sizes, ``rooms-RxC`` (one robot per room, r2 poor).
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from trustpatrol.common.model.idleness import idleness_metrics
from trustpatrol.experiments.gap import gap_closed

log = logging.getLogger(__name__)

__all__ = ["MAPS", "main", "map_scenario", "measure", "table"]

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "patrolling_sim"
MAPS = ("museum", "museum-r3r6", "museum-r3r1", "grid", "example", "rooms", "diag", "rooms-3x3", "rooms-1x4")
STRATEGIES = ("naive", "central", "threshold", "adaptive", "clairvoyant", "all-perform")
NOISE = {"robots.slowdown_rate_per_h": 4.0, "robots.slowdown_factor": 0.3, "robots.slowdown_duration_s": 120.0}


def map_scenario(name: str, folder: Path, **overrides: Any) -> Any:
    """The scenario of map ``name`` (see the module docstring); generated maps are written into ``folder``."""
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.model.maps import room_grid

    if name == "museum":
        return Scenario.museum(**overrides)
    if name.startswith("museum-"):
        pair = name.split("-", 1)[1]
        return Scenario.museum(robots__poor=[pair[:2], pair[2:]], **overrides)
    if name in ("grid", "example", "diag"):
        graph = {"diag": "DIAG_labs"}.get(name, name)
        return Scenario.from_graph(DATA / f"{graph}.graph", robots=4, robots__poor=["r2"], **overrides)
    if name == "rooms" or name.startswith("rooms-"):
        rows, cols = (2, 3) if name == "rooms" else (int(n) for n in name.split("-", 1)[1].split("x"))
        path = folder / f"rooms_{rows}x{cols}.json"
        room_grid(rows, cols).save_json(path)
        return Scenario.from_graph(path, robots=rows * cols, robots__poor=["r2"], **overrides)
    raise ValueError(f"map: {name!r} is not one of {', '.join(MAPS)} (rooms-RxC: any R x C room grid)")


def measure(scenario: Any, strategy: str, seed: int) -> dict[str, Any]:
    """One in-process run: its M, worst average idleness, detection delay (periods) and false untrusted."""
    from trustpatrol.deploy.clairvoyant import with_searched_plan
    from trustpatrol.deploy.inprocess import InProcessRun

    run = InProcessRun(with_searched_plan(scenario.replace(strategy=strategy, seed=seed))).run()
    records = run.authority.records
    worst = idleness_metrics([(v.t, v.node) for v in records.visits], run.world.graph.nodes)["worst_avg"]
    team = [row.running_max_s for row in records.team]
    poor = set(scenario.robots.poor)
    first: dict[str, float] = {}
    for row in records.transitions:
        if not row.to_trusted:
            first.setdefault(row.robot, row.t)
    onset = scenario.robots.poor_onset_s
    delays = [(first[r] - onset) / run.authority.period if r in first else math.inf for r in poor]
    return {"M": sum(team) / len(team), "worst": worst, "detect": max(delays, default=math.nan),
            "false": len(set(first) - poor)}


def _mean_gap(rows: Sequence[Mapping[str, Any]], strategy: str, reference: str, metric: str) -> float:
    gap = gap_closed(rows, strategy, reference, metric=metric)
    return gap.mean if gap is not None else math.nan


def table(rows: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per strategy: M, G, G*, Gw, Gw/G, detect, false (seeds paired by position; the gaps are
    ``experiments/gap.py``'s, so a seed where the reference is no better than naive has no value)."""
    by_seed = [{"strategy": name, "seed": seed, "M": run["M"], "worst": run["worst"]}
               for name, runs in rows.items() for seed, run in enumerate(runs, 1)]
    out = []
    for name, runs in rows.items():
        mean = {"G": _mean_gap(by_seed, name, "all-perform", "M"), "G*": _mean_gap(by_seed, name, "clairvoyant", "M"),
                "Gw": _mean_gap(by_seed, name, "all-perform", "worst")}
        detect = max(r["detect"] for r in runs)
        out.append({"strategy": name, "M": sum(r["M"] for r in runs) / len(runs), **mean,
                    "Gw/G": mean["Gw"] / mean["G"] if mean["G"] else math.nan,
                    "detect": "miss" if detect == math.inf else detect, "false": sum(r["false"] for r in runs)})
    return out


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.2f}"
    return str(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the gap table of every requested map."""
    parser = argparse.ArgumentParser(prog="python -m trustpatrol.experiments.targets", description=__doc__.split("\n")[0])
    parser.add_argument("--maps", default=",".join(MAPS), help="comma-separated, from: " + ", ".join(MAPS))
    parser.add_argument("--strategies", default=",".join(STRATEGIES),
                        help="comma-separated; naive, all-perform and clairvoyant are always run")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N (default 5)")
    parser.add_argument("--noise", action="store_true", help="transient slowdowns (the experiment's --noise)")
    parser.add_argument("--onset", type=float, default=0.0, help="robots.poor_onset_s (default 0)")
    parser.add_argument("--duration", type=float, default=1800.0, help="duration_s (default 1800)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    for name in ("agents", "authority", "common", "deploy"):
        logging.getLogger(f"trustpatrol.{name}").setLevel(logging.WARNING)
    strategies = list(dict.fromkeys(["naive", *args.strategies.split(","), "clairvoyant", "all-perform"]))
    overrides = {"robots__poor_onset_s": args.onset, "duration_s": args.duration}
    with tempfile.TemporaryDirectory(prefix="trustpatrol-gap-") as tmp:
        for map_name in args.maps.split(","):
            scenario = map_scenario(map_name, Path(tmp), **overrides)
            if args.noise:
                scenario = scenario.replace(robots={k.split(".")[1]: v for k, v in NOISE.items()})
            rows = {s: [measure(scenario, s, seed) for seed in range(1, args.seeds + 1)] for s in strategies}
            noise = " noise" if args.noise else ""
            print(f"\n## {map_name}{noise}, poor {','.join(scenario.robots.poor)}, onset {args.onset:g} s, "
                  f"seeds 1..{args.seeds}")
            columns = ["strategy", "M", "G", "G*", "Gw", "Gw/G", "detect", "false"]
            print(" | ".join(f"{c:>11}" for c in columns))
            for row in table(rows):
                print(" | ".join(f"{_fmt(row[c]):>11}" for c in columns), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
