"""Two sections of ``summary.md`` (``stats.render_summary`` places them): the gap closed with its paired-seed
tests against naive (``experiments/gap.py``) and, when clairvoyant ran, whether it is a bound (issue 10: no
strategy facing the same poor robot may beat it on average), and patrolling_sim's node idleness metrics."""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

from trustpatrol.common.model.strategy import policy_for
from trustpatrol.experiments.gap import METRICS, Gap, by_seed, gap_closed, paired_vs_naive
from trustpatrol.experiments.grid import encode_value
from trustpatrol.experiments.grouping import groups, mean_std

__all__ = ["gap_section", "bound_line", "grid_overview", "idleness_section"]

#: The idleness columns of the table, in order, with their headings.
_IDLENESS = {"worst_avg_idleness_s": "worst avg", "graph_avg_idleness_s": "graph avg",
             "graph_median_idleness_s": "graph median", "graph_std_idleness_s": "graph sd",
             "global_avg_idleness_s": "global avg", "global_std_idleness_s": "global sd",
             "global_max_idleness_s": "global max"}


def _gap(gap: Gap | None) -> str:
    if gap is None or not gap.per_seed:
        return "-"
    return f"{gap.mean:.3f} ± {gap.std:.3f}" if math.isfinite(gap.std) else f"{gap.mean:.3f}"


def _pm(values: Any) -> str:
    mean, std, _ = mean_std(values)
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.1f} ± {std:.1f}" if math.isfinite(std) else f"{mean:.1f}"


def _p(value: float) -> str:
    if not math.isfinite(value):
        return "-"
    return "< 0.001" if value < 0.001 else f"{value:.3f}"


def gap_section(rows: Sequence[Mapping[str, Any]], h: str) -> list[str]:
    """The gap closed G (and G* when ``clairvoyant`` ran) per strategy, per seed and averaged, on M^R and on
    the worst average idleness, and the paired-seed comparison with naive; headings at level ``h``."""
    lines = [f"{h} Gap closed (paired by seed)", ""]
    strategies = {r["strategy"] for r in rows}
    if "naive" not in strategies:
        return lines + ["No naive runs: the gap closed is not computed.", ""]
    refs = [ref for ref in ("all-perform", "clairvoyant") if ref in strategies]
    if not refs:
        return lines + ["No all-perform or clairvoyant runs: the gap closed is not computed.", ""]
    name = {"all-perform": "G", "clairvoyant": "G*"}
    head = [f"{name[ref]} on {label}" for label in METRICS.values() for ref in refs]
    lines += ["| strategy | noise | " + " | ".join(head) + " | M^R - naive (s) | lower than naive | Wilcoxon p "
              "| paired t p |", "|---|---|" + "---|" * (len(head) + 4)]
    per_seed: list[str] = []
    for (strategy, noise) in groups(rows):
        if strategy == "naive":
            continue
        gaps = [gap_closed(rows, strategy, ref, metric=metric, noise=noise) for metric in METRICS for ref in refs]
        test = paired_vs_naive(rows, strategy, noise=noise)
        tail = ("- | - | - | - |" if test is None else
                f"{test.mean_diff:+.1f} | {test.lower}/{test.pairs} | {_p(test.wilcoxon_p)} | {_p(test.ttest_p)} |")
        lines.append(f"| {strategy} | {'yes' if noise else 'no'} | " + " | ".join(_gap(g) for g in gaps)
                     + f" | {tail}")
        main = [g for g in gaps[:len(refs)] if g is not None and g.per_seed]
        if main:
            seeds = sorted({seed for g in main for seed, _ in g.per_seed})
            values = {(g.reference, seed): v for g in main for seed, v in g.per_seed}
            cells = [f"seed {seed} " + " / ".join(f"{values[(g.reference, seed)]:.3f}" if (g.reference, seed)
                                                  in values else "-" for g in main) for seed in seeds]
            per_seed.append(f"- {strategy}{' (noise)' if noise else ''}, "
                            f"{' / '.join(name[g.reference] for g in main)} on M^R: " + "; ".join(cells))
    lines += ["", "G = (naive - s) / (naive - all-perform) and G* = (naive - s) / (naive - clairvoyant), computed "
              "per seed and averaged (mean ± sample std over the seeds; a seed where the reference equals naive "
              "has none), on M^R and on the node-based worst average idleness. M^R - naive: the mean paired "
              "difference; p-values of the two-sided Wilcoxon signed-rank test (no normality assumed; its "
              "smallest p with n seeds is 2/2^n, 0.0625 at 5) and of the paired t-test (can show a consistent "
              "difference at 5 seeds, assumes normal differences).", ""]
    if "clairvoyant" not in strategies:
        lines += ["No clairvoyant runs: G* is not computed.", ""]
    else:
        lines += [bound_line(rows, noise) for noise in sorted({bool(r["noise"]) for r in rows})] + [""]
    if per_seed:
        lines += ["Per seed:", "", *per_seed, ""]
    return lines


def bound_line(rows: Sequence[Mapping[str, Any]], noise: bool) -> str:
    """Whether clairvoyant is a bound: no strategy that faces the poor robot has a lower mean M^R than
    clairvoyant on the seeds both ran (all-perform, with no poor robot, is not compared)."""
    clair = by_seed(rows, "clairvoyant", noise, "running_max_mean_s")
    name = f"clairvoyant is a bound{' (noise)' if noise else ''}"
    if not clair:
        return f"- **{name}**: not checked — no clairvoyant run"
    margins = {}
    for (strategy, group_noise) in groups(rows):
        if group_noise != noise or strategy == "clairvoyant" or not policy_for(strategy).poor_active:
            continue
        own = by_seed(rows, strategy, noise, "running_max_mean_s")
        seeds = sorted(set(own) & set(clair))
        if seeds:
            margins[strategy] = statistics.fmean(own[s] - clair[s] for s in seeds)
    if not margins:
        return f"- **{name}**: not checked — no other strategy with the poor robot"
    closest = min(margins, key=lambda s: margins[s])
    verdict = "holds" if margins[closest] >= 0 else "fails (the bound is too weak)"
    return (f"- **{name}**: {verdict} — closest {closest}, mean M^R {margins[closest]:+.1f} s from clairvoyant's "
            "on the same seeds")


def grid_overview(fields: Sequence[str], cells: Sequence[Sequence[Mapping[str, Any]]]) -> list[str]:
    """One line per cell, strategy and noise: the headline numbers of a sweep at a glance."""
    lines = ["## Grid overview", "", "| cell | " + " | ".join(fields) + " | strategy | noise | runs | M^R (s) | "
             "G on M^R | worst avg idleness (s) | periods after onset | false untrusted |",
             "|---|" + "---|" * (len(fields) + 8)]
    for number, rows in enumerate(cells, 1):
        values = " | ".join(encode_value(rows[0][f]) for f in fields)
        for (strategy, noise), rs in groups(rows).items():
            gap = gap_closed(rows, strategy, "all-perform", noise=noise) if strategy != "naive" else None
            periods = _pm(r.get("detection_periods") for r in rs) if policy_for(strategy).poor_active else "-"
            lines.append(f"| {number} | {values} | {strategy} | {'yes' if noise else 'no'} | {len(rs)} | "
                         f"{_pm(r.get('running_max_mean_s') for r in rs)} | {_gap(gap)} | "
                         f"{_pm(r.get('worst_avg_idleness_s') for r in rs)} | {periods} | "
                         f"{sum(r.get('false_untrusted') or 0 for r in rs)} |")
    return lines + ["", "Per cell below: every table of an experiment, from that cell's runs only.", ""]


def idleness_section(rows: Sequence[Mapping[str, Any]], h: str) -> list[str]:
    """patrolling_sim's node idleness per strategy: mean ± sample std over the trials."""
    lines = [f"{h} Node idleness (patrolling_sim metrics)", ""]
    by_group = groups(rows)
    if not any(r.get("worst_avg_idleness_s") is not None for rs in by_group.values() for r in rs):
        return lines + ["No idleness metrics in these runs' summaries.", ""]
    lines += ["| strategy | noise | " + " | ".join(f"{v} (s)" for v in _IDLENESS.values())
              + " | complete patrol cycles |", "|---|---|" + "---|" * (len(_IDLENESS) + 1)]
    for (strategy, noise), rs in by_group.items():
        cells = [_pm(r.get(c) for r in rs) for c in (*_IDLENESS, "complete_patrol_cycles")]
        lines.append(f"| {strategy} | {'yes' if noise else 'no'} | " + " | ".join(cells) + " |")
    lines += ["", "Idleness of a node = time between two successive visits (patrolling_sim's `monitor.cpp`): "
              "worst avg = the largest per-node average, graph avg / median / sd over the per-node averages, "
              "global over every interval; complete patrol cycles = times every node was visited again. "
              "Per node in each run's `summary.json` (`idleness.per_vertex`).", ""]
    return lines
