"""A lying reporter (robots.liars) and trust-weighted reputation (local.reporter_weighting), in virtual time.

The museum's neighbour sets: r4 observes r2 and r6; r6 is observed only by r4 and r7. A liar r4 that
reports every neighbour negative gives r6 one unit of negative evidence per patrol period, honest r7 one
unit of positive: in the paper's unweighted model r6's alpha and beta grow alike, tau stays at 1/2 and its
confidence gamma passes 0.9 once alpha + beta is about 65 (sd of Beta(n/2, n/2) = 1/(2 sqrt(n + 1)) < 0.1 /
1.645), i.e. after ~33 periods of 60.4 s, ~2000 s: from then the first tau below 1/2 makes r6 untrusted.
With the weighting, r4 contradicts r7 (about r6) and r3 and r7 (about r2) on every report, so its
report trust falls as 1/(n + 2) and its weight with it.
"""

from __future__ import annotations

import pytest

from trustpatrol.authority.core.reputation import ReporterCredibility
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun

BASE = load_scenario(default_scenario_path())


def _run(*, liars: list[str], poor: list[str], weighting: bool, duration: float, seed: int = 1):
    scenario = override(BASE, {"strategy": "local", "robots.liars": liars, "robots.poor": poor,
                               "local.reporter_weighting": weighting, "duration_s": duration, "seed": seed})
    return InProcessRun(scenario).run().authority


def _first_untrusted(authority, robot: str) -> float | None:
    return next((tr.t for tr in authority.records.transitions if tr.robot == robot and not tr.to_trusted), None)


def test_credibility_by_hand() -> None:
    rep = ReporterCredibility()
    assert rep.credibility("r1", 0.9) == 1.0  # trusted, no record yet: full weight (the paper's model)
    assert rep.credibility("r1", 0.05) == pytest.approx(0.1)  # distrusted reporter: 2 x 0.05
    counts = {"r2": (3.0, 1.0), "r3": (1.0, 1.0)}  # shares 3/4 and 1/2, equal weight: consensus 5/8, positive

    def judge(positive: bool) -> bool | None:
        return rep.judge("r1", positive, {"r1": (5.0, 0.0), **counts}, lambda r: 0.9)

    assert judge(False) is False
    assert judge(True) is True
    assert rep.report_trust("r1") == pytest.approx(2 / 4)  # Beta(1 + 1, 1 + 1)
    rep2 = ReporterCredibility()
    for _ in range(3):  # three contradictions of a lone positive other reporter
        assert rep2.judge("liar", False, {"r7": (1.0, 0.0)}, lambda r: 0.9) is False
    assert rep2.report_trust("liar") == pytest.approx(1 / 5)
    assert rep2.credibility("liar", 0.98) == pytest.approx(2 / 5)
    assert rep2.judge("liar", False, {"liar": (0.0, 1.0)}, lambda r: 0.9) is None  # nobody else


def test_lone_liar_flips_a_good_neighbour_only_without_weighting() -> None:
    plain = _run(liars=["r4"], poor=[], weighting=False, duration=2400.0)
    weighted = _run(liars=["r4"], poor=[], weighting=True, duration=2400.0)
    # the paper's model: r6, observed only by the liar r4 and honest r7, is declared untrusted
    assert _first_untrusted(plain, "r6") is not None
    assert plain.ledger.record("r6").tau == pytest.approx(0.5, abs=0.02)
    # weighted: nobody is ever untrusted, r6 keeps a high trust, the liar's word is worth almost nothing
    assert [tr for tr in weighted.records.transitions if not tr.to_trusted] == []
    assert weighted.ledger.record("r6").tau > 0.85
    assert weighted.reporters.report_trust("r4") < 0.05
    assert weighted.reporters.report_trust("r7") > 0.5  # the honest co-observer keeps full weight
    assert weighted.ledger.record("r4").tau > 0.9  # the liar patrols well: tau_perf alone could not catch it


@pytest.mark.parametrize("liars", [[], ["r4"], ["r3"]])
def test_weighting_keeps_detection_of_the_poor_performer(liars: list[str]) -> None:
    plain = _run(liars=liars, poor=["r3"], weighting=False, duration=1200.0)
    weighted = _run(liars=liars, poor=["r3"], weighting=True, duration=1200.0)
    t_plain, t_weighted = _first_untrusted(plain, "r3"), _first_untrusted(weighted, "r3")
    assert t_plain is not None and t_weighted is not None
    assert t_weighted <= t_plain + weighted.period + 1e-6  # at most one patrol period later
    assert not weighted.ledger.is_trusted("r3")
    assert weighted.ledger.trusted() == frozenset(weighted.robots) - {"r3"}  # nobody else is condemned


def test_judge_weighs_each_co_reporter_by_its_credibility() -> None:
    """judge's inlined weights are credibility's: agreement records and tau_perf both move the verdict."""
    import random

    rng = random.Random(5)
    names = [f"r{i}" for i in range(1, 7)]
    for _ in range(300):
        rep = ReporterCredibility()
        for r in names:
            rep._agree[r], rep._disagree[r] = float(rng.randint(0, 4)), float(rng.randint(0, 6))
        taus = {r: rng.choice([0.05, 0.3, 0.49, 0.5, 0.8]) for r in names}
        evidence = [(r, float(rng.randint(0, 3)), float(rng.randint(0, 3))) for r in names]
        positive = rng.random() < 0.5
        num = den = 0.0
        for r, p, n in evidence:
            if r != "r1" and p + n > 0.0:
                c = rep.credibility(r, taus[r])
                num, den = num + c * p / (p + n), den + c
        expected = None if den <= 0.0 else positive == (num / den >= 0.5)
        assert rep.judge("r1", positive, {r: (p, n) for r, p, n in evidence}, taus.__getitem__) is expected


def test_a_kept_consensus_judges_as_a_fresh_one() -> None:
    """judge_report reuses the consensus of a reporter's previous report on the same subject only while no report was
    judged and no observation taken since: the same verdicts and records as judge on every report (fails with either
    condition left out)."""
    import random

    from trustpatrol.common.model.trust_ledger import TrustLedger

    rng = random.Random(11)
    robots = ["r1", "r2", "r3", "r4", "r5"]
    kept, fresh = (ReporterCredibility(), TrustLedger(robots)), (ReporterCredibility(), TrustLedger(robots))
    reporter, subject, reused = "r1", "r2", 0
    for _ in range(600):
        if rng.random() < 0.4:  # a new (reporter, subject) pair; otherwise the run of one check's owner goes on
            reporter = rng.choice(robots)
            subject = rng.choice([r for r in robots if r != reporter])
        positive = rng.random() < (0.2 if subject == "r3" else 0.8)
        verdicts = []
        for reporters, ledger in (kept, fresh):
            weight = reporters.credibility(reporter, ledger.tau(reporter))
            evidence = ledger.record(subject).cell_map("refresh")
            if reporters is kept[0]:
                before = reporters._kept
                verdicts.append(reporters.judge_report(reporter, positive, evidence, ledger.tau, ledger.taken))
                reused += before is not None and before[1] is reporters._kept[1] and before[0][1] is evidence
                used = reporters._kept[1]
            else:
                assert reporters.consensus(reporter, evidence, ledger.tau) == used  # the kept one is the fresh one
                verdicts.append(reporters.judge(reporter, positive, evidence, ledger.tau))
            ledger.observe(subject, positive, weight=weight, observer=reporter)
        assert verdicts[0] == verdicts[1]
        if rng.random() < 0.15:  # an observation taken without judge_report: judged by judge, or not at all
            other, good, judged = rng.choice(robots), rng.random() < 0.5, rng.random() < 0.5
            observer = rng.choice([r for r in robots if r != other])
            for reporters, ledger in (kept, fresh):
                if judged:  # a verdict the ledger does not take
                    reporters.judge(observer, good, ledger.record(other).cell_map("refresh"), ledger.tau)
                else:
                    ledger.observe(other, good, observer=observer)
    assert kept[0].snapshot() == fresh[0].snapshot()
    assert [s.tau for s in kept[1].snapshots()] == [s.tau for s in fresh[1].snapshots()]
    assert reused > 100
