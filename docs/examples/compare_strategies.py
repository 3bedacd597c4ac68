"""Compare strategies over five seeds with the Python API and draw the paper's Fig. 13 from the rows.

    .venv/bin/python docs/examples/compare_strategies.py --out runs/compare      # about 10 s in-process

Every strategy's trial k runs with seed k, so the strategies face the same poor-performer draws; the bar
is the mean of the team's running max refresh M_k^R over the trials, the error bar one standard deviation.
G is the gap closed, (naive - s) / (naive - all-perform) per seed, averaged (``summary.md`` of
``trustpatrol experiment`` has it with paired tests).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import trustpatrol as tp  # noqa: E402

STRATEGIES = ["naive", "central", "local", "all-perform"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/compare"), help="folder for the figure and the rows")
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--duration", type=float, default=1800.0, help="sim seconds per run")
    args = parser.parse_args(argv)

    scenario = tp.Scenario.museum(duration_s=args.duration)
    rows = tp.experiment(scenario, strategies=STRATEGIES, trials=args.trials, seed=1, driver="inprocess")
    values = {s: np.array([r["running_max_mean_s"] for r in rows if r["strategy"] == s]) for s in STRATEGIES}
    # gap closed per seed (the rows come trial by trial, so index k is seed k + 1 for every strategy)
    gap = {s: (values["naive"] - v) / (values["naive"] - values["all-perform"]) for s, v in values.items()}
    for strategy, v in values.items():
        print(f"{strategy:12s} M^R {v.mean():7.1f} ± {v.std(ddof=1) if len(v) > 1 else 0.0:5.1f} s  "
              f"G {gap[strategy].mean():.3f}  ({len(v)} seeds)")

    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    means = [values[s].mean() for s in STRATEGIES]
    errors = [values[s].std(ddof=1) if len(values[s]) > 1 else 0.0 for s in STRATEGIES]
    ax.bar(STRATEGIES, means, yerr=errors, capsize=4, color="#4c72b0")
    ax.set_ylabel("running max refresh $M_k^R$ (s)")
    ax.set_title(f"museum, r3 poor, {args.trials} seeds")
    fig.tight_layout()
    figure = args.out / "fig13_running_max.png"
    fig.savefig(figure, dpi=120)
    print(f"figure: {figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
