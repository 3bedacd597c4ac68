"""Instructions per in-process museum run, counted by callgrind: a figure that the machine's load does not move.

    python -m bench.inprocess_instructions [--strategies central,local,adaptive] [--gc] [--tree NAME=PATH] ...

``bench.inprocess_speed`` times CPU seconds, which on a shared 2-core machine moved by a third between
two samples of the same tree (this tree against itself: 1.36x). Here every sample is the number of
instructions one run executes (valgrind's callgrind, ``Ir``): the difference between an interpreter that
builds and warms up the run and then runs it twice more, and one that stops after the warm-up, halved.
Repeatable to about 0.1 %: OpenBLAS's worker threads are kept to one (idle, they spin, and their
spinning was counted), hash randomisation and address randomisation are off, and the garbage collector
is off after the warm-up (its collections fall wherever the heap crosses a threshold; what they cost is
measured by ``gc.callbacks`` instead, see ``deploy/inprocess.py``). ``--gc`` leaves it on and counts its
collections too: what a run costs, repeatable as long as the runs' collections fall alike. A sample takes
about half a minute of one core. Needs ``valgrind`` on the PATH.

A tree is ``NAME=PATH`` and runs with ``PATH/.venv/bin/python`` (its editable install maps ``trustpatrol.*``
to its own folders). Default: this tree alone; name others with ``--tree NAME=PATH``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.measuring import build_of

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = """
import gc, sys
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun
s = override(load_scenario(default_scenario_path()), {"strategy": sys.argv[1]})
InProcessRun(s).run()
gc.collect()
if sys.argv[3] == "off":
    gc.disable()
for _ in range(int(sys.argv[2])):
    InProcessRun(s).run()
"""
RUNS = 2


def instructions(python: str, folder: Path, script: Path, *args: object) -> int:
    """Instructions of one interpreter running ``script`` with ``args`` (here: warm up, then make ``runs`` runs)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
    cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", python, str(script), *map(str, args)]
    if shutil.which("setarch"):
        cmd = ["setarch", "-R", *cmd]
    out = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True)
    for line in out.stderr.splitlines():
        if "Collected :" in line:
            return int(line.split()[-1])
    raise SystemExit(f"inprocess_instructions: {folder} {list(args)}: no callgrind total: {out.stderr.strip()[-300:]}")


def per_run(python: str, folder: Path, strategy: str, script: Path, gc: str = "off") -> float:
    """Million instructions per run: (warm-up + RUNS runs - warm-up alone) / RUNS (``gc``: "on" or "off")."""
    runs = instructions(python, folder, script, strategy, RUNS, gc)
    return (runs - instructions(python, folder, script, strategy, 0, gc)) / RUNS / 1e6


def parse_tree(spec: str) -> tuple[str, Path, str]:
    name, _, path = spec.partition("=")
    folder = Path(path)
    python = folder / ".venv" / "bin" / "python"
    if not name or not folder.is_dir() or not python.exists():
        raise SystemExit(f"inprocess_instructions: --tree {spec!r}: expected NAME=PATH of a tree with .venv/bin/python")
    return name, folder, str(python)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--strategies", default="central,local,adaptive")
    p.add_argument("--tree", action="append", default=[], help="NAME=PATH; repeatable")
    p.add_argument("--gc", action="store_true", help="leave the garbage collector on and count its collections")
    args = p.parse_args(argv)
    if not shutil.which("valgrind"):
        raise SystemExit("inprocess_instructions: valgrind is not on the PATH (apt-get install valgrind)")
    trees = [parse_tree(s) for s in (args.tree or [f"this={ROOT}"])]
    strategies = [s for s in args.strategies.split(",") if s]
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "runs.py"
        script.write_text(SCRIPT)
        gc = "on" if args.gc else "off"
        table = {(name, s): per_run(python, folder, s, script, gc) for s in strategies for name, folder, python in trees}
        print(f"  measured {len(table)} cells", file=sys.stderr)
    head, refs = trees[0][0], [t[0] for t in trees[1:]]
    print("builds: " + ", ".join(f"{name} {build_of(python, folder)}" for name, folder, python in trees))
    print(f"museum, 8 robots, 1800 sim s: million instructions per in-process run (callgrind Ir, gc {gc})")
    ratio_width = max([14] + [len(head) + len(r) + 3 for r in refs])  # as bench.inprocess_speed's: labels fit
    print(f"{'strategy':10s}" + "".join(f"{t[0]:>12s}" for t in trees)
          + "".join(f"{head + '/' + r:>{ratio_width}s}" for r in refs))
    for s in strategies:
        print(f"{s:10s}" + "".join(f"{table[(t[0], s)]:12.1f}" for t in trees)
              + "".join(f"{table[(head, s)] / table[(r, s)]:{ratio_width}.3f}" for r in refs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
