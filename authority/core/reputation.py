"""Trust-weighted reputation (the paper's Section VI.A extension), pure: how much a reporter's word counts.

With ``local.reporter_weighting`` on, the authority scales every observation's weight by its reporter's
credibility ``c(r) = min(1, 2 tau_perf(r)) * min(1, 2 tau_report(r))``:

- ``tau_perf(r)`` is the reporter's own expected trust (eq. 1) in the ledger: a robot that is itself
  distrusted counts less -- the extension as the paper states it. A reporter at or above tau = 1/2 (the
  paper's theta_tau) counts fully, below it in proportion (an untrusted poor performer at tau 0.05
  counts 0.1);
- ``tau_report(r) = (1 + agree) / (2 + agree + disagree)`` is the expected value of a Beta record of the
  reporter's *reports*: each report is compared, when it arrives, with the consensus of the **other**
  reporters about the same subject (each other reporter's share of positive evidence so far, averaged
  with their credibility as weights); a report on the same side as the consensus (a positive one when
  the consensus is >= 1/2) counts as an agreement, the opposite side as a disagreement, and a subject
  nobody else reports on leaves the record unchanged.

Why the second factor: a liar that patrols well keeps a high ``tau_perf`` (its neighbours honestly
report it positive), so ``tau_perf`` alone cannot discount its lies; ``tau_report`` falls for a robot
that contradicts everybody else (after n contradictions and no agreement its weight is 2 / (n + 2)).
Why ``min(1, 2 x)``: both priors are 1/2, so plain products would start every reporter at weight 1/4
and slow every detection; with the cap a team of honest, trusted reporters gets exactly the paper's
unweighted model. Numbers for the museum are in ``tests/test_reporter_weighting.py``. The weight never
reaches 0 (both factors are Beta means), so a lone reporter is still heard.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

__all__ = ["ReporterCredibility"]


class ReporterCredibility:
    """Agreement records of every reporter and the credibility they yield."""

    def __init__(self) -> None:
        self._agree: dict[str, float] = {}
        self._disagree: dict[str, float] = {}
        self.verdicts = 0  # how many reports were judged (each changed a record)
        # (reporter, evidence, ledger version, verdicts) after the latest judge_report, and its consensus
        self._kept: tuple[tuple[str, object, int, int], float | None] | None = None

    def report_trust(self, reporter: str) -> float:
        """``tau_report``: the Beta(1 + agree, 1 + disagree) mean."""
        a, d = self._agree.get(reporter, 0.0), self._disagree.get(reporter, 0.0)
        return (1.0 + a) / (2.0 + a + d)

    def credibility(self, reporter: str, tau_perf: float) -> float:
        """``min(1, 2 tau_perf) * min(1, 2 tau_report)``, in (0, 1] whenever ``tau_perf`` is in (0, 1)."""
        perf, report = 2.0 * tau_perf, 2.0 * self.report_trust(reporter)  # min(1, x) as conditionals: per co-reporter
        return (perf if perf < 1.0 else 1.0) * (report if report < 1.0 else 1.0)

    def judge(
        self,
        reporter: str,
        positive: bool,
        evidence: Mapping[str, Sequence[float]],
        tau_perf: Callable[[str], float],
    ) -> bool | None:
        """Record whether one report agrees with the other reporters; returns the verdict (None: nobody else).

        Args:
            reporter: who sent the report.
            positive: the report's sign.
            evidence: reporter -> (positive, negative) evidence of every reporter of the same subject so far (the
                reporter itself is skipped; ``TrustRecord.cell_map``, read in place: no list built per report).
            tau_perf: each reporter's own expected trust.
        """
        return self.verdict(reporter, positive, self.consensus(reporter, evidence, tau_perf))

    def judge_report(self, reporter: str, positive: bool, evidence: Mapping[str, Sequence[float]],
                     tau_perf: Callable[[str], float], version: int) -> bool | None:
        """:meth:`judge` of a report that the ledger takes next, at ``version`` (its count of observations taken):
        the consensus of the reporter's previous report is used again if it was on the same ``evidence`` (the live
        cells of one subject and dimension) and nothing was judged or taken since (a check's observations of one
        owner come one after the other; the reporter's own cell and record are not read)."""
        kept = self._kept
        if kept is not None and kept[0][0] == reporter and kept[0][1] is evidence and kept[0][2:] == (
                version, self.verdicts):
            consensus = kept[1]
        else:
            consensus = self.consensus(reporter, evidence, tau_perf)
        verdict = self.verdict(reporter, positive, consensus)
        self._kept = ((reporter, evidence, version + 1, self.verdicts), consensus)  # as after the ledger takes it
        return verdict

    def consensus(self, reporter: str, evidence: Mapping[str, Sequence[float]],
                  tau_perf: Callable[[str], float]) -> float | None:
        """The other reporters' share of positive evidence, averaged with their credibility as weights (None: nobody
        else); :meth:`judge`'s arguments."""
        num = den = 0.0
        for other, (pos, neg) in evidence.items():
            if other == reporter or pos + neg <= 0.0:
                continue
            c = self.credibility(other, tau_perf(other))
            num += c * pos / (pos + neg)
            den += c
        return None if den <= 0.0 else num / den

    def verdict(self, reporter: str, positive: bool, consensus: float | None) -> bool | None:
        """Record whether a report agrees with ``consensus`` (:meth:`consensus`); returns the verdict (None: nobody
        else, nothing recorded)."""
        if consensus is None:
            return None
        agrees = positive == (consensus >= 0.5)
        book = self._agree if agrees else self._disagree
        book[reporter] = book.get(reporter, 0.0) + 1.0
        self.verdicts += 1
        return agrees

    def snapshot(self) -> dict[str, dict[str, float]]:
        """Per reporter: agree, disagree and tau_report (for the run records)."""
        names = sorted(set(self._agree) | set(self._disagree))
        return {r: {"agree": self._agree.get(r, 0.0), "disagree": self._disagree.get(r, 0.0),
                    "tau_report": self.report_trust(r)} for r in names}
