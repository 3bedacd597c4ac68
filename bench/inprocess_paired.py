"""Paired in-process timing of two trees: one persistent interpreter per tree, runs taken in turn.

    python -m bench.inprocess_paired [--pairs 30] [--strategies central,local,adaptive] --tree NAME=PATH --tree NAME=PATH

``bench.inprocess_speed`` starts a fresh interpreter per sample and takes the median of each tree's
samples; on the shared 2-core machine the load moved between its samples and this tree against itself
came out 1.36x. Here both trees' interpreters stay up (each warmed by two runs) and take one museum run
each in turn (ABBA order), so a change in the machine's load falls on both runs of a pair; the figure is
the median over the pairs of the second tree's CPU seconds over the first's (> 1: the first is faster),
with its quartiles, beside each tree's median sim s per CPU s. OpenBLAS's worker threads are kept to one
(idle, they spin on the other core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

WORKER = """
import sys, time
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun
s = override(load_scenario(default_scenario_path()), {"strategy": sys.argv[1]})
InProcessRun(s).run()
InProcessRun(s).run()
print("ready", flush=True)
for line in sys.stdin:
    t = time.process_time()
    InProcessRun(s).run()
    print(time.process_time() - t, flush=True)
"""
DURATION_S = 1800.0  # the museum scenario's


class Worker:
    """One tree's interpreter, running the museum once per request."""

    def __init__(self, name: str, folder: Path, strategy: str) -> None:
        python = folder / ".venv" / "bin" / "python"
        if not python.exists():
            raise SystemExit(f"inprocess_paired: --tree {name}={folder}: no {python}")
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": ""}
        self.name = name
        self.proc = subprocess.Popen([str(python), "-c", WORKER, strategy], cwd=folder, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        if self._line() != "ready":
            raise SystemExit(f"inprocess_paired: {name} {strategy}: the interpreter did not start")

    def _line(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.readline().strip()

    def run_once(self) -> float:
        """CPU seconds of one run."""
        assert self.proc.stdin is not None
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        return float(self._line())

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def paired(trees: list[tuple[str, Path]], strategy: str, pairs: int) -> tuple[list[float], list[float]]:
    """CPU seconds per run of each of the two trees, ``pairs`` runs each in ABBA order."""
    workers = [Worker(name, folder, strategy) for name, folder in trees]
    times: list[list[float]] = [[], []]
    try:
        for i in range(pairs):
            for j in ((0, 1) if i % 2 == 0 else (1, 0)):
                times[j].append(workers[j].run_once())
    finally:
        for w in workers:
            w.close()
    return times[0], times[1]


def parse_tree(spec: str) -> tuple[str, Path]:
    name, _, path = spec.partition("=")
    if not name or not Path(path).is_dir():
        raise SystemExit(f"inprocess_paired: --tree {spec!r}: expected NAME=PATH of a folder")
    return name, Path(path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=30, help="runs per tree and strategy (>= 4)")
    p.add_argument("--strategies", default="central,local,adaptive")
    p.add_argument("--tree", action="append", default=[], help="NAME=PATH, exactly twice")
    args = p.parse_args(argv)
    if len(args.tree) != 2 or args.pairs < 4:
        p.error("give --tree twice and --pairs >= 4")
    trees = [parse_tree(s) for s in args.tree]
    (a, _), (b, _) = trees
    print(f"museum, {DURATION_S:.0f} sim s, {args.pairs} pairs: median sim s per CPU s, and {b}/{a} CPU per run")
    for strategy in (s for s in args.strategies.split(",") if s):
        first, second = paired(trees, strategy, args.pairs)
        ratios = [y / x for x, y in zip(first, second)]
        q1, _, q3 = statistics.quantiles(ratios, n=4)
        print(f"{strategy:10s} {a} {DURATION_S / statistics.median(first):8.0f}  {b} {DURATION_S / statistics.median(second):8.0f}"
              f"  {a} faster by {statistics.median(ratios):.3f}x (quartiles {q1:.3f}-{q3:.3f})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
