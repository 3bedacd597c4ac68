"""The loss sweep: the museum as separate processes at 0 / 10 / 30 / 50 % injected loss of data and acks.

    python -m bench.loss_sweep [--duration S] [--time-scale X] [--repeats N] [--strategy central] [--out DIR]

Each run is a real multi-process run (router, authority, one process per robot) with
``[network] loss_data = loss_ack = P``. Per loss level the table shows the median over N runs (seeds
seed, seed + 1, ...) of: injected drops, retransmissions, duplicates ignored and given-up messages (summed
over every process), lost visits (the robots' ground-truth logs minus the authority's visits.csv, as
multisets), extra visits (recorded but not in any ground truth, i.e. counted twice), the team's max refresh
over the run and its running max M_k^R averaged over the patrol periods.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.launcher import launch

LEVELS = (0.0, 0.1, 0.3, 0.5)
COLUMNS = ("loss", "drops", "retrans", "dups", "given_up", "lost", "extra", "max_refresh_s", "running_max_s",
           "wall_s")


def _visits(path: Path) -> Counter[tuple[str, int, float]]:
    with path.open(newline="") as handle:
        return Counter((row["robot"], int(row["node"]), float(row["t"])) for row in csv.DictReader(handle))


def one_run(loss: float, seed: int, args: argparse.Namespace, out: Path) -> dict[str, float]:
    """One multi-process run at ``loss``; its figures for the table."""
    scenario = override(load_scenario(args.config or default_scenario_path()), {
        "strategy": args.strategy, "duration_s": args.duration, "time_scale": args.time_scale, "seed": seed,
        "network.loss_data": loss, "network.loss_ack": loss,
    })
    started = time.monotonic()
    summary = launch(scenario, out, echo=False)
    truth: Counter[tuple[str, int, float]] = Counter()
    for path in (out / "robots").glob("r*.csv"):
        if not path.stem.endswith("_poses"):
            truth.update(_visits(path))
    recorded = _visits(out / "visits.csv")
    m = summary["messages"]
    return {
        "drops": m["injected_drops"], "retrans": m["retransmissions"], "dups": m["duplicates_ignored"],
        "given_up": m["given_up"], "lost": sum((truth - recorded).values()), "extra": sum((recorded - truth).values()),
        "max_refresh_s": summary["max_refresh_s"], "running_max_s": summary["running_max_mean_s"],
        "wall_s": time.monotonic() - started,
    }


def sweep(args: argparse.Namespace, root: Path) -> list[dict[str, float]]:
    rows = []
    for loss in args.levels:
        runs = [one_run(loss, args.seed + i, args, root / f"loss{round(loss * 100):02d}-{i}")
                for i in range(args.repeats)]
        row = {"loss": loss}
        row.update({k: statistics.median(r[k] for r in runs) for k in COLUMNS[1:]})
        rows.append(row)
        print(f"  loss {loss:.0%}: done ({args.repeats} run{'s' * (args.repeats > 1)})", file=sys.stderr, flush=True)
    return rows


def table(rows: list[dict[str, float]]) -> str:
    head = f"{'loss':>5} {'drops':>7} {'retrans':>8} {'dups':>6} {'given_up':>8} {'lost':>5} {'extra':>5} " \
           f"{'max_refresh':>11} {'running_max':>11} {'wall':>6}"
    lines = [head]
    for r in rows:
        lines.append(f"{r['loss']:>5.0%} {r['drops']:>7.0f} {r['retrans']:>8.0f} {r['dups']:>6.0f} "
                     f"{r['given_up']:>8.0f} {r['lost']:>5.0f} {r['extra']:>5.0f} {r['max_refresh_s']:>10.1f}s "
                     f"{r['running_max_s']:>10.1f}s {r['wall_s']:>5.1f}s")
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.loss_sweep", description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=1800.0, help="sim seconds per run (default 1800)")
    p.add_argument("--time-scale", type=float, default=100.0, help="sim seconds per wall second (default 100)")
    p.add_argument("--repeats", type=int, default=1, help="runs per loss level; the table shows medians")
    p.add_argument("--strategy", default="central", help="strategy of every run (default central)")
    p.add_argument("--seed", type=int, default=1, help="seed of the first run of each level")
    p.add_argument("--levels", type=float, nargs="+", default=list(LEVELS), help="loss probabilities")
    p.add_argument("--config", help="scenario TOML (default: the shipped museum.toml)")
    p.add_argument("--out", help="keep the run folders here (default: a temporary folder)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    print(f"loss sweep: museum, {args.strategy}, {args.duration:g} sim s at {args.time_scale:g}x, "
          f"median of {args.repeats}, loss on data and acks", flush=True)
    if args.out:
        root = Path(args.out)
        root.mkdir(parents=True, exist_ok=True)
        rows = sweep(args, root)
    else:
        with tempfile.TemporaryDirectory(prefix="loss-sweep-") as tmp:
            rows = sweep(args, Path(tmp))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
