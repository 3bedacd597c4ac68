"""Gap closed and paired-seed comparisons with naive: how much of the poor performer's damage a strategy undoes.

Per seed (the runs of one trial share their seed, so their random draws: ``experiments/runner.py``), on a
metric ``m`` where lower is better:

* G  = (m(naive) - m(s)) / (m(naive) - m(all-perform)): 0 = no better than doing nothing, 1 = as if no robot
  were poor;
* G* = (m(naive) - m(s)) / (m(naive) - m(clairvoyant)): the share of what the clairvoyant bound (told at
  t = 0 who is poor) achieves, when a ``clairvoyant`` strategy is in the experiment.

Both are computed per seed, then averaged over the seeds (mean ± sample std); a seed whose denominator is
0 (the reference is no better than naive) has no value. The metrics: ``running_max_mean_s`` (M_k^R averaged
over the periods, the paper's Fig. 13) and the node-based ``worst_avg_idleness_s`` (patrolling_sim's worst
average idleness, which a plan cannot improve by moving the bottleneck out of M_k^R's view).

Paired comparison with naive, on ``running_max_mean_s``: the per-seed differences s - naive, their mean, the
Wilcoxon signed-rank test (scipy.stats.wilcoxon, two-sided, zero differences dropped: no assumption on the
shape of the differences, which hinge on when detection happens and are far from normal) and, beside it,
the paired t-test (scipy.stats.ttest_rel), because with n seeds the smallest two-sided Wilcoxon p is
2 / 2^n (0.0625 at the paper's 5 trials) while the t-test can show a consistent difference at n = 5.
"""

from __future__ import annotations

import logging
import math
import statistics
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

log = logging.getLogger(__name__)

__all__ = ["METRICS", "Gap", "Paired", "by_seed", "gap_closed", "paired_vs_naive"]

#: The metrics a gap is computed on: results.csv column -> its name in summary.md.
METRICS = {"running_max_mean_s": "M^R", "worst_avg_idleness_s": "worst avg idleness"}
_EPS = 1e-9


def by_seed(rows: Iterable[Mapping[str, object]], strategy: str, noise: bool, metric: str) -> dict[int, float]:
    """Seed -> the metric of ``strategy``'s run on that seed (runs without a value left out)."""
    out: dict[int, float] = {}
    for r in rows:
        if r.get("strategy") == strategy and bool(r.get("noise")) == noise and not r.get("error"):
            value = r.get(metric)
            if value is not None and math.isfinite(float(value)):  # type: ignore[arg-type]
                out[int(r["seed"])] = float(value)  # type: ignore[arg-type]
    return out


@dataclass(frozen=True)
class Gap:
    """One strategy's gap closed towards a reference, per seed and averaged."""

    strategy: str
    reference: str
    metric: str
    per_seed: tuple[tuple[int, float], ...]

    @property
    def mean(self) -> float:
        return statistics.fmean(g for _, g in self.per_seed) if self.per_seed else math.nan

    @property
    def std(self) -> float:
        return statistics.stdev(g for _, g in self.per_seed) if len(self.per_seed) > 1 else math.nan


def gap_closed(rows: Sequence[Mapping[str, object]], strategy: str, reference: str, *,
               metric: str = "running_max_mean_s", noise: bool = False) -> Gap | None:
    """``strategy``'s gap closed towards ``reference`` (``all-perform``: G, ``clairvoyant``: G*).

    Returns:
        None when naive or the reference did not run; else the per-seed values on the seeds all three share.
    """
    naive = by_seed(rows, "naive", noise, metric)
    ref = by_seed(rows, reference, noise, metric)
    if not naive or not ref:
        return None
    own = by_seed(rows, strategy, noise, metric)
    values = []
    for seed in sorted(set(naive) & set(ref) & set(own)):
        denominator = naive[seed] - ref[seed]
        if abs(denominator) > _EPS:
            values.append((seed, (naive[seed] - own[seed]) / denominator))
    return Gap(strategy, reference, metric, tuple(values))


@dataclass(frozen=True)
class Paired:
    """``strategy`` against naive on the same seeds: differences s - naive and the two tests' p-values."""

    strategy: str
    pairs: int
    lower: int
    mean_diff: float
    wilcoxon_p: float
    ttest_p: float


def paired_vs_naive(rows: Sequence[Mapping[str, object]], strategy: str, *, metric: str = "running_max_mean_s",
                    noise: bool = False) -> Paired | None:
    """The paired-seed comparison of ``strategy`` with naive (None without naive or without shared seeds).

    ``wilcoxon_p`` is 1 when every difference is 0 and NaN for fewer than 2 pairs; ``ttest_p`` is NaN when
    the differences do not vary (the t statistic is undefined) or for fewer than 2 pairs.
    """
    from scipy import stats as sps

    naive = by_seed(rows, "naive", noise, metric)
    own = by_seed(rows, strategy, noise, metric)
    seeds = sorted(set(naive) & set(own))
    if not seeds:
        return None
    diffs = [own[s] - naive[s] for s in seeds]
    nonzero = [d for d in diffs if abs(d) > _EPS]
    wil = tt = math.nan
    if len(diffs) >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            wil = float(sps.wilcoxon(nonzero).pvalue) if nonzero else 1.0
            if statistics.pstdev(diffs) > _EPS:
                tt = float(sps.ttest_rel([own[s] for s in seeds], [naive[s] for s in seeds]).pvalue)
    return Paired(strategy, len(seeds), sum(1 for d in diffs if d < -_EPS), statistics.fmean(diffs), wil, tt)
