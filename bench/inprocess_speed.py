"""In-process speed of this tree against reference trees: median sim s per CPU s, and the ratios.

    python -m bench.inprocess_speed [--runs 5] [--strategies central,local,adaptive,naive,threshold]
                                    [--tree NAME=PATH[:PYTHON][@old]] ...

Every sample is one fresh interpreter that builds and runs the 30-minute museum (8 robots, the paper's
poor performer) once to warm up and then ``--inner`` times, timed by ``time.process_time`` (CPU time of
the process: less sensitive than wall time to the other processes of a shared machine), construction
included; the sample is the median of those. Trees and strategies alternate (run 1 of every tree, then
run 2, ...), so a change in the machine's load hits every tree alike. The table gives per strategy the
median over ``--runs`` samples of each tree and its ratio to every reference tree.

A tree is ``NAME=PATH``: its own ``PATH/.venv/bin/python`` runs it when that exists (an editable
install maps ``trustpatrol.*`` to its own folders), else this interpreter with ``PATH`` on
``PYTHONPATH``. ``@old`` marks a tree from before the ``trustpatrol.`` namespace (``common.config``,
``deploy.inprocess``). Default: this tree alone (its absolute figures); name the others to compare with, e.g.
``--tree this=. --tree base=../base`` (a ``git worktree`` of the commit to compare).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from bench.measuring import build_of
from trustpatrol.common.runtime.blas_threads import one_blas_thread

ROOT = Path(__file__).resolve().parent.parent
NEW_IMPORTS = ("from trustpatrol.common.model.config import default_scenario_path, load_scenario, override\n"
               "from trustpatrol.deploy.inprocess import InProcessRun\n")
OLD_IMPORTS = ("from common.config import default_scenario_path, load_scenario, override\n"
               "from deploy.inprocess import InProcessRun\n")
BODY = """
import statistics, time
s = override(load_scenario(default_scenario_path()), {{"strategy": {strategy!r}}})
InProcessRun(s).run()
cpu = []
for _ in range({inner}):
    t = time.process_time(); InProcessRun(s).run(); cpu.append(time.process_time() - t)
print(s.duration_s / statistics.median(cpu))
"""


@dataclass(frozen=True)
class Tree:
    """A source tree to time: its name, folder, interpreter and import style."""

    name: str
    path: Path
    python: str
    old: bool

    @classmethod
    def parse(cls, spec: str) -> Tree:
        """``NAME=PATH[:PYTHON][@old]`` (see the module docstring)."""
        name, _, rest = spec.partition("=")
        if not name or not rest:
            raise SystemExit(f"inprocess_speed: --tree {spec!r}: expected NAME=PATH[:PYTHON][@old]")
        old = rest.endswith("@old")
        rest = rest.removesuffix("@old")
        path, _, python = rest.partition(":")
        folder = Path(path)
        if not folder.is_dir():
            raise SystemExit(f"inprocess_speed: --tree {spec!r}: {folder} is not a folder")
        own = folder / ".venv" / "bin" / "python"
        return cls(name, folder, python or (str(own) if own.exists() and not old else sys.executable), old)

    def sample(self, strategy: str, inner: int) -> float:
        """One fresh interpreter's median sim s per CPU s."""
        code = (OLD_IMPORTS if self.old else NEW_IMPORTS) + BODY.format(strategy=strategy, inner=inner)
        env = dict(os.environ)
        env["PYTHONPATH"] = str(self.path) if self.old or self.python == sys.executable else ""
        out = subprocess.run([self.python, "-c", code], cwd=self.path, capture_output=True, text=True, env=env)
        if out.returncode:  # e.g. a tree from before that strategy: its column says n/a
            print(f"inprocess_speed: {self.name} {strategy}: {out.stderr.strip()[-300:]}", file=sys.stderr)
            return math.nan
        return float(out.stdout.split()[-1])


def _cell(value: float, width: int, spec: str) -> str:
    return f"{'n/a':>{width}s}" if math.isnan(value) else f"{value:{width}{spec}}"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="fresh interpreters per tree and strategy (>= 1)")
    p.add_argument("--inner", type=int, default=3, help="timed runs per interpreter (their median is the sample)")
    p.add_argument("--strategies", default="central,local,adaptive,naive,threshold")
    p.add_argument("--tree", action="append", default=[], help="NAME=PATH[:PYTHON][@old]; repeatable")
    args = p.parse_args(argv)
    if args.runs < 1 or args.inner < 1:
        p.error("--runs and --inner must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()  # the samples run as the trustpatrol command does (common/runtime/blas_threads.py)
    args = parse_args(argv)
    specs = args.tree or [f"this={ROOT}"]
    trees = [Tree.parse(s) for s in specs]
    strategies = [s for s in args.strategies.split(",") if s]
    samples: dict[tuple[str, str], list[float]] = {(t.name, s): [] for t in trees for s in strategies}
    for i in range(args.runs):
        for strategy in strategies:
            for tree in trees if i % 2 == 0 else reversed(trees):
                samples[(tree.name, strategy)].append(tree.sample(strategy, args.inner))
        print(f"  run {i + 1}/{args.runs} done", file=sys.stderr)
    head, refs = trees[0], trees[1:]
    print("builds: " + ", ".join(f"{t.name} {'pure' if t.old else build_of(t.python, t.path)}" for t in trees))
    print(f"museum, 8 robots, 1800 sim s: median of {args.runs} interpreters x median of {args.inner} runs, "
          "sim s per CPU s")
    ratio_width = max([14] + [len(head.name) + len(r.name) + 3 for r in refs])
    print(f"{'strategy':10s}" + "".join(f"{t.name:>12s}" for t in trees)
          + "".join(f"{head.name + '/' + r.name:>{ratio_width}s}" for r in refs))
    for strategy in strategies:
        med = {t.name: statistics.median(samples[(t.name, strategy)]) for t in trees}
        print(f"{strategy:10s}" + "".join(_cell(med[t.name], 12, ".0f") for t in trees)
              + "".join(_cell(med[head.name] / med[r.name], ratio_width, ".2f") for r in refs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
