"""The statistics of an experiment's rows and the paper's claims, as pure functions of rows.

A *row* is one run (``experiments/rows.py``: its columns, built from a run's ``summary.json``, written to and
read back from ``results.csv``). Everything here takes rows and returns numbers, verdicts or Markdown, so
tests can feed known rows.

Conventions (stated in ``summary.md`` as well):

* mean ± std over the trials of one (strategy, noise) group; std is the sample standard deviation (n - 1),
  undefined ("-") for a single trial. The paper's Fig. 13 error bars are "one standard deviation".
* ``running_max_mean_s`` (the team's running max refresh M_k^R averaged over the patrol periods) is the
  Fig. 13 quantity; ``max_refresh_s`` (the largest refresh of the run) is reported beside it.
* A *false untrusted event* is a transition to untrusted of a robot that is not a poor performer in that run
  (under a strategy whose policy has ``poor_active`` off, all-perform, nobody is a poor performer).
* Claims are checked on the runs without noise; the noise comparison uses both.
* The node idleness columns are patrolling_sim's metrics of the run (``summary.json`` ``idleness``,
  ``common/model/idleness.py``); summary.md also reports the gap closed G / G* and paired-seed tests against
  naive (``experiments/gap.py``).
* With a grid (``experiments/grid.py``) every row has a column per grid field (first in results.csv) and
  summary.md has every section once per cell.
* ``faithful`` is the run's verdict on its timing (``summary.json``, ``deploy/summary.py``): false for a
  real-process run that did not keep its time scale, empty when unknown. Such runs stay in the statistics
  and are marked in ``summary.md`` (a "not faithful" column, shown when a run needs it, and a note
  naming them). ``reruns``: how many times ``--retry-unfaithful`` ran the row's run again because it was
  not faithful (the row is the last one's; 0 when it was not needed).
"""

from __future__ import annotations

import logging
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from trustpatrol.common.model.strategy import POLICIES, policy_for
from trustpatrol.experiments import report
from trustpatrol.experiments.grid import Grid, decode_value, encode_value
from trustpatrol.experiments.grouping import groups, mean_std
from trustpatrol.experiments.grouping import ok as _ok
from trustpatrol.experiments.grouping import strategy_key as _strategy_key

logger = logging.getLogger(__name__)

__all__ = [
    "BETA_STRATEGIES", "ACTING_BETA", "Claim", "GroupStats", "NoiseLine", "TimingNoise", "mean_std", "groups",
    "group_stats", "check_claims", "noise_comparison", "noise_claim", "timing_noise", "render_summary",
]

#: Strategies whose trust decisions come from the beta model on the paper's statistics (threshold is the reference
#: [10] baseline; the clairvoyant bound is no strategy to make claims about).
BETA_STRATEGIES = tuple(name for name, p in POLICIES.items() if p.judge == "beta" and not p.searched_plan)
#: Beta strategies that act on their trust decisions (the central monitor moves tasks, or local monitors assist).
ACTING_BETA = tuple(name for name in BETA_STRATEGIES if POLICIES[name].central_acts or POLICIES[name].local_monitor)


# ------------------------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class GroupStats:
    """The statistics of one (strategy, noise) group of runs."""

    strategy: str
    noise: bool
    runs: int
    running_max: tuple[float, float]
    max_refresh: tuple[float, float]
    detected: int
    with_poor: int
    detection: tuple[float, float]
    detection_periods: tuple[float, float]
    reassignments: float
    false_untrusted: int
    wall: float

    @property
    def false_per_run(self) -> float:
        return self.false_untrusted / self.runs if self.runs else math.nan


def group_stats(rows: Iterable[Mapping[str, Any]]) -> list[GroupStats]:
    """One :class:`GroupStats` per (strategy, noise), in the paper's strategy order, no-noise first."""
    out = []
    for (strategy, noise), rs in groups(rows).items():
        rm, rs_std, _ = mean_std(r["running_max_mean_s"] for r in rs)
        mx, mx_std, _ = mean_std(r["max_refresh_s"] for r in rs)
        det, det_std, n_det = mean_std(r["poor_untrusted_s"] for r in rs)
        with_poor = len(rs) if policy_for(strategy).poor_active else 0
        out.append(GroupStats(
            strategy=strategy, noise=noise, runs=len(rs), running_max=(rm, rs_std), max_refresh=(mx, mx_std),
            detected=n_det, with_poor=with_poor, detection=(det, det_std),
            detection_periods=mean_std(r.get("detection_periods") for r in rs)[:2],
            reassignments=statistics.fmean(r["reassignments"] or 0 for r in rs),
            false_untrusted=sum(r["false_untrusted"] or 0 for r in rs),
            wall=mean_std(r["wall_s"] for r in rs)[0],
        ))
    return out


# ------------------------------------------------------------------------------------------- claims

@dataclass(frozen=True)
class Claim:
    """One claim of the paper checked against the runs: verdict is "holds", "fails" or "not checked"."""

    name: str
    verdict: str
    evidence: str


def _fmt(x: float, unit: str = " s") -> str:
    return "-" if not math.isfinite(x) else f"{x:.1f}{unit}"


def _pm(pair: tuple[float, float]) -> str:
    m, s = pair
    if not math.isfinite(m):
        return "-"
    return f"{m:.1f} ± {s:.1f}" if math.isfinite(s) else f"{m:.1f}"


def _pm2(pair: tuple[float, float]) -> str:
    m, s = pair
    if not math.isfinite(m):
        return "-"
    return f"{m:.2f} ± {s:.2f}" if math.isfinite(s) else f"{m:.2f}"


def _paired_lower(rows: Sequence[Mapping[str, Any]], a: str, b: str) -> tuple[int, int]:
    """In how many trials (same seed) ``a``'s running max is below ``b``'s: ``(lower, pairs)``."""
    by = {(r["strategy"], r["trial"]): r["running_max_mean_s"] for r in rows}
    pairs = [(by[(a, t)], by[(b, t)]) for (s, t) in by if s == a and (b, t) in by
             and by[(a, t)] is not None and by[(b, t)] is not None]
    return sum(1 for x, y in pairs if x < y), len(pairs)


def check_claims(rows: Iterable[Mapping[str, Any]]) -> list[Claim]:
    """The paper's qualitative claims, one by one, on the runs without noise."""
    clean = [r for r in _ok(rows) if not r["noise"]]
    stats = {g.strategy: g for g in group_stats(clean)}
    claims: list[Claim] = []

    trust = [s for s in ACTING_BETA if s in stats]
    if "naive" in stats and trust:
        naive = stats["naive"].running_max[0]
        parts, holds = [], True
        for s in trust:
            lower, pairs = _paired_lower(clean, s, "naive")
            holds = holds and stats[s].running_max[0] < naive
            parts.append(f"{s} {_pm(stats[s].running_max)} s vs naive {_pm(stats['naive'].running_max)} s "
                         f"(lower in {lower}/{pairs} same-seed trials)")
        claims.append(Claim("trust strategies below naive", "holds" if holds else "fails", "; ".join(parts)))
    else:
        claims.append(Claim("trust strategies below naive", "not checked", "needs naive and central or local runs"))

    if "all-perform" in stats and len(stats) > 1:
        ap = stats["all-perform"].running_max[0]
        others = {s: g.running_max[0] for s, g in stats.items() if s != "all-perform"}
        low = min(others, key=lambda s: others[s])
        holds = all(ap < v for v in others.values())
        claims.append(Claim("all-perform lowest", "holds" if holds else "fails",
                            f"all-perform {_pm(stats['all-perform'].running_max)} s; next lowest {low} "
                            f"{_pm(stats[low].running_max)} s"))
    else:
        claims.append(Claim("all-perform lowest", "not checked", "needs all-perform and another strategy"))

    # the clairvoyant bound is told who is poor and judges nobody: not a detector
    poor = [g for g in stats.values() if g.with_poor and not POLICIES[g.strategy].searched_plan]
    if poor:
        holds = all(g.detected == g.with_poor for g in poor)
        ev = "; ".join(f"{g.strategy} {g.detected}/{g.with_poor} runs (at {_pm(g.detection)} s)" for g in poor)
        claims.append(Claim("poor performer detected", "holds" if holds else "fails", ev))
    else:
        claims.append(Claim("poor performer detected", "not checked", "no run with a poor performer"))

    beta = [g for g in stats.values() if g.strategy in BETA_STRATEGIES]
    if beta:
        total = sum(g.false_untrusted for g in beta)
        ev = "; ".join(f"{g.strategy} {g.false_untrusted} in {g.runs} runs" for g in beta)
        if "threshold" in stats:
            ev += f" (threshold baseline: {stats['threshold'].false_untrusted} in {stats['threshold'].runs} runs)"
        claims.append(Claim("good robots not falsely untrusted", "holds" if total == 0 else "fails", ev))
    else:
        claims.append(Claim("good robots not falsely untrusted", "not checked", "no beta-model run"))
    return claims


@dataclass(frozen=True)
class NoiseLine:
    """False untrusted events per run of one strategy, without and with slowdown noise (NaN: not run)."""

    strategy: str
    runs_clean: int
    false_clean: float
    runs_noisy: int
    false_noisy: float


def noise_comparison(rows: Iterable[Mapping[str, Any]]) -> list[NoiseLine]:
    """Per strategy: false untrusted events per run without and with noise."""
    stats = {(g.strategy, g.noise): g for g in group_stats(rows)}
    lines = []
    for strategy in sorted({s for s, _ in stats}, key=_strategy_key):
        clean, noisy = stats.get((strategy, False)), stats.get((strategy, True))
        lines.append(NoiseLine(
            strategy,
            clean.runs if clean else 0, clean.false_per_run if clean else math.nan,
            noisy.runs if noisy else 0, noisy.false_per_run if noisy else math.nan,
        ))
    return lines


def noise_claim(lines: Sequence[NoiseLine]) -> Claim:
    """The paper's Section VI.C: the beta model is more robust to noise than a threshold.

    Holds when, in the noisy runs, the threshold baseline has more false untrusted events per run than every
    beta-model strategy that was run with noise.
    """
    name = "beta model more robust to noise than a threshold"
    by = {line.strategy: line for line in lines if line.runs_noisy}
    beta = [s for s in BETA_STRATEGIES if s in by]
    if "threshold" not in by or not beta:
        return Claim(name, "not checked", "needs threshold and a beta-model strategy run with noise (--noise)")
    thr = by["threshold"].false_noisy
    holds = all(by[s].false_noisy < thr for s in beta)
    ev = f"with noise, false untrusted per run: threshold {thr:.2f}; " + ", ".join(
        f"{s} {by[s].false_noisy:.2f}" for s in beta)
    return Claim(name, "holds" if holds else "fails", ev)


# ------------------------------------------------------------------------------------------- timing noise

@dataclass(frozen=True)
class TimingNoise:
    """How far real-process runs are from their in-process twins (same scenario, same seed)."""

    pairs: int
    running_max_abs: tuple[float, float]
    running_max_rel_max: float
    detection_abs: tuple[float, float]
    detection_pairs: int
    same_events: int


def timing_noise(rows: Iterable[Mapping[str, Any]], twins: Iterable[Mapping[str, Any]]) -> TimingNoise | None:
    """Compare each run with its in-process twin (matched by strategy, noise and trial); None without twins.

    ``running_max_abs``: mean and max of |M^R(zenoh) - M^R(in-process)|; ``running_max_rel_max``: the largest
    such difference relative to the in-process value; ``detection_abs``: mean and max |difference| of the time
    the poor performer became untrusted (pairs where both detected it); ``same_events``: pairs with the same
    number of reassignments and false untrusted events.
    """
    twin = {(t["strategy"], bool(t["noise"]), t["trial"]): t for t in _ok(twins)}
    diffs, rel, det, same = [], [], [], 0
    for r in _ok(rows):
        t = twin.get((r["strategy"], bool(r["noise"]), r["trial"]))
        if t is None or r["running_max_mean_s"] is None or t["running_max_mean_s"] is None:
            continue
        d = abs(r["running_max_mean_s"] - t["running_max_mean_s"])
        diffs.append(d)
        if t["running_max_mean_s"] > 0:
            rel.append(d / t["running_max_mean_s"])
        if r["poor_untrusted_s"] is not None and t["poor_untrusted_s"] is not None:
            det.append(abs(r["poor_untrusted_s"] - t["poor_untrusted_s"]))
        same += (r["reassignments"], r["false_untrusted"]) == (t["reassignments"], t["false_untrusted"])
    if not diffs:
        return None
    return TimingNoise(
        pairs=len(diffs), running_max_abs=(statistics.fmean(diffs), max(diffs)),
        running_max_rel_max=max(rel, default=math.nan),
        detection_abs=(statistics.fmean(det), max(det)) if det else (math.nan, math.nan),
        detection_pairs=len(det), same_events=same,
    )


# ------------------------------------------------------------------------------------------- markdown

def render_summary(
    rows: Sequence[Mapping[str, Any]],
    twins: Sequence[Mapping[str, Any]] = (),
    meta: Mapping[str, Any] | None = None,
    grid_fields: Sequence[str] = (),
) -> str:
    """``summary.md``: the table, the gap closed, the node idleness, the claims, the noise comparison and the
    timing noise; with ``grid_fields`` an overview of the cells, then all of it once per grid cell (cells in
    the order of the rows)."""
    meta = dict(meta or {})
    lines = ["# Experiment summary", ""]
    if meta:
        lines.append(", ".join(f"{k} {v}" for k, v in meta.items()))
        lines.append("")
    failed = [r for r in rows if r.get("error")]
    if failed:
        lines.append(f"{len(failed)} run(s) failed and are left out: "
                     + "; ".join(f"{r['folder']}: {r['error']}" for r in failed))
        lines.append("")
    if not grid_fields:
        return "\n".join(lines + _render_cell(rows, twins, "##"))
    grid = Grid(tuple(grid_fields))

    def key(row: Mapping[str, Any]) -> tuple[str, ...]:
        return tuple(encode_value(row[f]) for f in grid_fields)

    cells: dict[tuple[str, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        cells.setdefault(key(row), []).append(row)
    lines += report.grid_overview(grid_fields, list(cells.values()))
    for number, (cell, cell_rows) in enumerate(cells.items(), 1):
        label = grid.label(dict(zip(grid_fields, (decode_value(v) for v in cell))))
        lines += [f"## Cell {number}: {label}", ""]
        lines += _render_cell(cell_rows, [t for t in twins if key(t) == cell], "###")
    return "\n".join(lines)


def _render_cell(rows: Sequence[Mapping[str, Any]], twins: Sequence[Mapping[str, Any]], h: str) -> list[str]:
    """The sections of one cell's runs, headings at level ``h``."""
    ok = _ok(rows)
    lines: list[str] = []
    unfaithful = [r for r in ok if r.get("faithful") is False]
    extra = (" not faithful |", "---|") if unfaithful else ("", "")  # the column only when a run needs it
    lines += [
        "| strategy | noise | runs | running max M^R (s) | max refresh (s) | poor untrusted at (s) | "
        f"periods after onset | reassignments | false untrusted | wall (s) |{extra[0]}",
        f"|---|---|---|---|---|---|---|---|---|---|{extra[1]}",
    ]
    for g in group_stats(ok):
        det = f"{_pm(g.detection)} ({g.detected}/{g.with_poor})" if g.with_poor else "-"
        marked = sum(1 for r in unfaithful if (r["strategy"], bool(r["noise"])) == (g.strategy, g.noise))
        periods = _pm2(g.detection_periods) if g.with_poor else "-"
        lines.append(f"| {g.strategy} | {'yes' if g.noise else 'no'} | {g.runs} | {_pm(g.running_max)} | "
                     f"{_pm(g.max_refresh)} | {det} | {periods} | {g.reassignments:.1f} | {g.false_untrusted} | "
                     f"{_fmt(g.wall, '')} |" + (f" {marked} |" if unfaithful else ""))
    lines += ["", "mean ± sample std over the trials; running max M^R = the team's running max refresh averaged "
              "over the patrol periods (the paper's Fig. 13); periods after onset = (poor untrusted at - "
              "robots.poor_onset_s) / P; reassignments = tasks moved away per run "
              "(returns not counted); false untrusted = transitions to untrusted of good robots, total.", ""]
    if unfaithful:
        lines += [f"Not faithful to the time scale ({len(unfaithful)} run(s), kept in the numbers above): "
                  + "; ".join(f"{r['strategy']}{' noise' if r['noise'] else ''} trial {r['trial']} "
                              f"(`{r['folder']}/summary.json`: `faithful_reason`)" for r in unfaithful)
                  + ". Their processes ran timers or got messages later than the bounds allow; re-run them at "
                    "the summary's `fitting_time_scale` or on a quieter machine.", ""]
    lines += report.gap_section(ok, h) + report.idleness_section(ok, h)
    lines += [f"{h} The paper's claims", ""]
    for c in check_claims(ok):
        lines.append(f"- **{c.name}**: {c.verdict} — {c.evidence}")
    lines += ["", f"{h} Noise robustness (transient slowdowns of any robot)", ""]
    comparison = noise_comparison(ok)
    if any(line.runs_noisy for line in comparison):
        lines += ["| strategy | false untrusted per run, no noise | with noise |", "|---|---|---|"]
        for line in comparison:
            a = f"{line.false_clean:.2f} ({line.runs_clean} runs)" if line.runs_clean else "-"
            b = f"{line.false_noisy:.2f} ({line.runs_noisy} runs)" if line.runs_noisy else "-"
            lines.append(f"| {line.strategy} | {a} | {b} |")
        lines.append("")
    else:
        lines += ["No runs with noise (run with `--noise` to compare).", ""]
    c = noise_claim(comparison)
    lines += [f"- **{c.name}**: {c.verdict} — {c.evidence}", "", f"{h} Timing noise of real processes", ""]
    tn = timing_noise(ok, twins)
    if tn is None:
        lines.append("No in-process twins (the runs were in-process, or twins were switched off): in-process "
                     "runs are deterministic, the same command gives the same table.")
    else:
        lines.append(
            f"Every real-process run was repeated in virtual time (in-process driver, same scenario and seed). "
            f"Over {tn.pairs} pairs, |M^R(real) - M^R(in-process)| is {tn.running_max_abs[0]:.2f} s on average "
            f"and at most {tn.running_max_abs[1]:.2f} s ({100 * tn.running_max_rel_max:.1f} % of the value); "
            f"the time the poor performer became untrusted differs by {_fmt(tn.detection_abs[0])} on average, "
            f"at most {_fmt(tn.detection_abs[1])} ({tn.detection_pairs} pairs); {tn.same_events}/{tn.pairs} "
            "pairs have the same numbers of reassignments and false untrusted events. The same command gives "
            "the same table up to differences of this size.")
    lines.append("")
    return lines
