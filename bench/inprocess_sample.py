"""Where an in-process museum run spends its time, by sampling: each function's share of the samples.

    python -m bench.inprocess_sample [--strategy local] [--runs 30] [--top 40]

cProfile times every call, which inflates code made of many small calls several times over (a local run:
~0.5 s profiled for ~0.16 s plain) and so misstates shares. Here a ``SIGPROF`` timer interrupts the runs
(process CPU time, every 0.5 ms asked; the kernel's tick sets the real rate, about 4 ms) and each sample
counts the function running (exclusive) and every function on its stack once (inclusive). Shares are of the
samples of ``--runs`` runs after one warm-up run; a few hundred samples give shares to about 1 % of the run.
Functions are named ``file:function``; ``<string>:__init__`` is a dataclass's generated constructor, and
``<string>:<lambda>`` a NamedTuple's.
"""

from __future__ import annotations

import argparse
import collections
import signal
import time
from types import FrameType

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun


class Sampler:
    """Counts, per sample, the running function and every function on its stack."""

    def __init__(self) -> None:
        self.inclusive: collections.Counter[str] = collections.Counter()
        self.exclusive: collections.Counter[str] = collections.Counter()
        self.samples = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.samples += 1
        seen: set[str] = set()
        first = True
        while frame is not None:
            code = frame.f_code
            name = f"{code.co_filename.rsplit('/', 1)[-1]}:{code.co_name}"
            if first:
                self.exclusive[name] += 1
                first = False
            if name not in seen:
                self.inclusive[name] += 1
                seen.add(name)
            frame = frame.f_back


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--strategy", default="local")
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--top", type=int, default=40)
    args = p.parse_args(argv)
    scenario = override(load_scenario(default_scenario_path()), {"strategy": args.strategy})
    InProcessRun(scenario).run()
    sampler = Sampler()
    signal.signal(signal.SIGPROF, sampler)
    signal.setitimer(signal.ITIMER_PROF, 0.0005, 0.0005)
    start = time.process_time()
    for _ in range(args.runs):
        InProcessRun(scenario).run()
    signal.setitimer(signal.ITIMER_PROF, 0.0, 0.0)
    cpu_ms = (time.process_time() - start) / args.runs * 1000.0
    total = max(sampler.samples, 1)
    print(f"{args.strategy}: {cpu_ms:.1f} ms CPU per run, {sampler.samples} samples over {args.runs} runs")
    for title, counts in (("inclusive", sampler.inclusive), ("exclusive", sampler.exclusive)):
        print(f"--- {title}")
        for name, count in counts.most_common(args.top):
            print(f"{100.0 * count / total:5.1f} %  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
