"""Tests of common/trust.py; expected values come from hand arithmetic, quad integration and scipy.stats."""

from __future__ import annotations

import math

import pytest
from scipy import integrate, stats

from trustpatrol.common.model.trust import TrustError, TrustParams, TrustRecord, TrustSnapshot, Transition, UnknownRobotError, confidence, expected_trust
from trustpatrol.common.model.trust_ledger import TrustLedger


def gamma_quad(a: float, b: float, eps: float) -> float:
    """Eq. 3 literally: ratio of two integrals of the unnormalised pdf (moderate counts only)."""
    tau = a / (a + b)
    lo, hi = max(0.0, tau - eps), min(1.0, tau + eps)
    f = lambda x: x ** (a - 1) * (1 - x) ** (b - 1)  # noqa: E731
    num = integrate.quad(f, lo, hi, epsabs=1e-14, epsrel=1e-12, limit=200)[0]
    den = integrate.quad(f, 0.0, 1.0, epsabs=1e-14, epsrel=1e-12, limit=200)[0]
    return num / den


# --- expected_trust / confidence ----------------------------------------------------------------


@pytest.mark.parametrize(("a", "b", "want"), [(1, 1, 0.5), (1, 3, 0.25), (3, 1, 0.75), (2, 8, 0.2), (0.5, 0.5, 0.5)])
def test_expected_trust_fractions(a: float, b: float, want: float) -> None:
    assert expected_trust(a, b) == pytest.approx(want)


@pytest.mark.parametrize("bad", [(0, 1), (1, 0), (-1, 2), (2, -0.5), (math.inf, 1), (1, math.nan)])
def test_expected_trust_rejects_bad_counts(bad: tuple[float, float]) -> None:
    with pytest.raises(ValueError):
        expected_trust(*bad)


@pytest.mark.parametrize(
    ("a", "b", "eps"),
    [
        (1, 1, 0.1),
        (2, 5, 0.1),
        (11, 36, 0.1),
        (12, 36, 0.1),
        (40, 40, 0.05),
        (3, 7, 0.3),
        (1, 30, 0.1),  # window clipped at 0
        (30, 1, 0.1),  # window clipped at 1
        (2, 60, 0.2),
        (0.5, 0.5, 0.1),  # U-shaped density, singular at both ends
    ],
)
def test_confidence_matches_quadrature(a: float, b: float, eps: float) -> None:
    assert confidence(a, b, eps) == pytest.approx(gamma_quad(a, b, eps), abs=1e-7)


@pytest.mark.parametrize(("a", "b", "eps"), [(1, 30, 0.1), (30, 1, 0.1), (5, 9, 0.15), (200, 300, 0.02)])
def test_confidence_matches_beta_cdf(a: float, b: float, eps: float) -> None:
    tau = a / (a + b)
    want = stats.beta.cdf(min(1.0, tau + eps), a, b) - stats.beta.cdf(max(0.0, tau - eps), a, b)
    assert confidence(a, b, eps) == pytest.approx(want, abs=1e-10)


def test_confidence_clipped_windows_by_hand() -> None:
    # Beta(1, b) has cdf 1 - (1 - x)^b; the window [0, tau + eps] is clipped at 0.
    tau = 1 / 31
    assert confidence(1, 30, 0.1) == pytest.approx(1 - (1 - tau - 0.1) ** 30, abs=1e-12)
    # Beta(a, 1) has cdf x^a; window [tau - eps, 1] clipped at 1.
    tau = 30 / 31
    assert confidence(30, 1, 0.1) == pytest.approx(1 - (tau - 0.1) ** 30, abs=1e-12)
    # Uniform prior: mass of [0.4, 0.6] is 0.2.
    assert confidence(1, 1, 0.1) == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize(("a", "b"), [(1e6, 1e6), (1e6, 3e6), (2e6, 1e6), (1e7, 1e7), (540, 540), (600, 2000)])
def test_confidence_large_counts_is_finite(a: float, b: float) -> None:
    g = confidence(a, b, 0.1)
    assert math.isfinite(g) and 0.0 <= g <= 1.0
    assert g == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(("a", "b", "eps"), [(1e6, 1e6, 1e-4), (1e6, 3e6, 2e-4), (5e5, 2e6, 5e-4)])
def test_confidence_large_counts_normal_approximation(a: float, b: float, eps: float) -> None:
    n = a + b
    p = a / n
    sd = math.sqrt(p * (1 - p) / (n + 1))  # variance of Beta(a, b)
    want = math.erf(eps / sd / math.sqrt(2))
    assert confidence(a, b, eps) == pytest.approx(want, abs=2e-3)


@pytest.mark.parametrize("bad", [(0, 1, 0.1), (1, 0, 0.1), (-2, 1, 0.1), (1, -2, 0.1), (1, 1, 0), (1, 1, -0.1)])
def test_confidence_rejects_bad_input(bad: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError):
        confidence(*bad)


# --- parameters --------------------------------------------------------------------------------


def test_params_defaults_and_hashable() -> None:
    p = TrustParams()
    assert (p.eps, p.theta_tau, p.theta_gamma, p.recover_tau, p.prior_alpha, p.prior_beta) == (
        0.1,
        0.5,
        0.9,
        0.5,
        1.0,
        1.0,
    )
    assert p.weights() == {"refresh": 1.0}
    q = TrustParams(dimension_weights={"refresh": 3.0, "sensor": 1.0})
    assert hash(q) == hash(TrustParams(dimension_weights={"sensor": 1.0, "refresh": 3.0}))
    assert q.weights() == pytest.approx({"refresh": 0.75, "sensor": 0.25})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"eps": 0.0},
        {"eps": 1.5},
        {"theta_tau": 0.0},
        {"theta_gamma": 1.0},
        {"recover_tau": 0.4},  # below theta_tau
        {"recover_tau": 1.0},
        {"prior_alpha": 0.0},
        {"prior_beta": -1.0},
        {"dimension_weights": {}},
        {"dimension_weights": {"refresh": -1.0}},
        {"dimension_weights": {"refresh": 0.0}},
        {"dimension_weights": {"refresh": math.nan}},
    ],
)
def test_params_reject_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        TrustParams(**kwargs)


# --- records ----------------------------------------------------------------------------------


def test_record_starts_trusted_at_prior() -> None:
    rec = TrustRecord("r1")
    assert (rec.alpha, rec.beta, rec.tau) == (1.0, 1.0, 0.5)
    assert rec.gamma == pytest.approx(0.2)
    assert rec.trusted and not rec.untrusted_condition()
    snap = rec.snapshot()
    assert snap == TrustSnapshot("r1", 1.0, 1.0, 0.5, snap.gamma, True)


def test_weighted_observations() -> None:
    rec = TrustRecord("r1")
    rec.observe(True, weight=2.5)
    rec.observe(False, weight=0.5)
    rec.observe(False)
    assert rec.alpha == pytest.approx(1 + 2.5)
    assert rec.beta == pytest.approx(1 + 0.5 + 1)
    assert rec.tau == pytest.approx(3.5 / 6)
    assert rec.gamma == pytest.approx(gamma_quad(3.5, 2.5, 0.1), abs=1e-7)
    assert rec.n_observations == 3
    for w in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            rec.observe(True, weight=w)
    assert rec.n_observations == 3


def test_dimension_weights_mix() -> None:
    params = TrustParams(dimension_weights={"refresh": 3.0, "sensor": 1.0})
    rec = TrustRecord("r2", params)
    rec.observe(False, dimension="refresh")
    rec.observe(False, dimension="refresh")
    rec.observe(True, dimension="sensor", weight=4.0)
    rec.observe(False, dimension="sensor")
    # normalised weights 0.75 / 0.25
    assert rec.alpha == pytest.approx(1 + 0.25 * 4.0)
    assert rec.beta == pytest.approx(1 + 0.75 * 2 + 0.25 * 1)
    with pytest.raises(ValueError):
        rec.observe(True, dimension="speed")


def test_zero_weight_dimension_is_recorded_but_inert() -> None:
    rec = TrustRecord("r1", TrustParams(dimension_weights={"refresh": 1.0, "debug": 0.0}))
    rec.observe(False, dimension="debug", weight=10)
    assert (rec.alpha, rec.beta) == (1.0, 1.0)
    assert rec.counts(dimension="debug") == (0.0, 10.0)


def test_per_observer_counts() -> None:
    rec = TrustRecord("r3")
    rec.observe(False, observer="r1")
    rec.observe(False, observer="r1", weight=2)
    rec.observe(True, observer="r2")
    rec.observe(True)
    assert rec.observers() == frozenset({"r1", "r2", "authority"})
    assert rec.counts(observer="r1") == (0.0, 3.0)
    assert rec.counts(observer="r2") == (1.0, 0.0)
    assert rec.counts(observer="authority", dimension="refresh") == (1.0, 0.0)
    assert rec.counts() == (2.0, 3.0)
    assert (rec.alpha, rec.beta) == (3.0, 4.0)
    with pytest.raises(ValueError):
        rec.observe(True, observer="")


def test_cells_are_each_observers_counts_in_order_of_first_report() -> None:
    rec = TrustRecord("r3", TrustParams(dimension_weights={"refresh": 2.0, "debug": 1.0}))
    for observer, positive, dimension, weight in [("r2", True, "refresh", 1.0), ("r1", False, "debug", 2.0),
                                                  ("r1", False, "refresh", 0.5), ("r2", False, "refresh", 3.0),
                                                  ("r4", True, "debug", 1.0), ("r1", True, "refresh", 1.5)]:
        rec.observe(positive, observer=observer, dimension=dimension, weight=weight)
        assert rec.tau == expected_trust(rec.alpha, rec.beta)  # the kept tau follows every observation
        for dim in ("refresh", "debug"):
            assert all((p, n) == rec.counts(observer=o, dimension=dim) for o, p, n in rec.cells(dim))
            assert [(o, *cell) for o, cell in rec.cell_map(dim).items()] == rec.cells(dim)  # judge's evidence
    assert rec.cells("refresh") == [("r2", 1.0, 3.0), ("r1", 1.5, 0.5)]  # r2 reported on refresh first
    assert rec.cells("debug") == [("r1", 0.0, 2.0), ("r4", 1.0, 0.0)]
    assert rec.cells("other") == [] and dict(rec.cell_map("other")) == {}


# --- membership and hysteresis ------------------------------------------------------------------


def test_paper_counterexample_values() -> None:
    g11 = gamma_quad(11, 36, 0.1)
    g12 = gamma_quad(12, 36, 0.1)
    assert g11 > 0.9 > g12
    assert confidence(11, 36, 0.1) == pytest.approx(g11, abs=1e-9)
    assert confidence(12, 36, 0.1) == pytest.approx(g12, abs=1e-9)
    assert 12 / 48 == 0.25  # tau after the positive, far below 0.5


def test_first_untrusted_after_negatives_only() -> None:
    # By hand with quad: with (1, 1 + n), find the first n where tau < 0.5 and gamma > 0.9.
    n_expected = next(n for n in range(1, 100) if 1 / (2 + n) < 0.5 and gamma_quad(1, 1 + n, 0.1) > 0.9)
    # Closed form check: Beta(1, m) mass of [0, tau + eps] is 1 - (1 - tau - eps)^m.
    closed = next(n for n in range(1, 100) if 1 - (1 - 1 / (2 + n) - 0.1) ** (1 + n) > 0.9)
    assert n_expected == closed == 11
    ledger = TrustLedger(["r1", "r2"], TrustParams())
    for i in range(1, n_expected):
        assert ledger.observe("r1", False) is None, i
        assert ledger.is_trusted("r1")
    tr = ledger.observe("r1", False)
    assert tr is not None and tr.robot == "r1" and tr.to_trusted is False
    assert tr.tau == pytest.approx(1 / 13)
    assert tr.gamma == pytest.approx(gamma_quad(1, 12, 0.1), abs=1e-9)
    assert ledger.untrusted() == frozenset({"r1"})
    assert ledger.trusted() == frozenset({"r2"})


def _walk(sequence: list[bool]) -> list[int]:
    """Independent oracle of the hysteresis rule with quad-based gamma; returns indices of transitions."""
    a, b, trusted, changes = 1.0, 1.0, True, []
    for i, pos in enumerate(sequence):
        if pos:
            a += 1
        else:
            b += 1
        tau = a / (a + b)
        new = (not (tau < 0.5 and gamma_quad(a, b, 0.1) > 0.9)) if trusted else tau >= 0.5
        if new != trusted:
            changes.append(i)
        trusted = new
    return changes


def test_hysteresis_keeps_robot_untrusted_after_one_positive() -> None:
    # 10 positives, then 35 negatives: reaches (11, 36).
    seq = [True] * 10 + [False] * 35
    ledger = TrustLedger(["r1", "r2", "r3"])
    got = [i for i, pos in enumerate(seq) if ledger.observe("r1", pos) is not None]
    assert got == _walk(seq)
    assert len(got) == 1  # became untrusted somewhere on the way
    rec = ledger.record("r1")
    assert (rec.alpha, rec.beta) == (11.0, 36.0)
    assert not ledger.is_trusted("r1")
    # One positive: (12, 36); the plain AND rule would clear it, hysteresis does not.
    assert ledger.observe("r1", True) is None
    assert not rec.untrusted_condition()
    assert not ledger.is_trusted("r1")
    # Recovery needs tau >= 0.5: (36, 36), i.e. 24 more positives.
    for _ in range(23):
        assert ledger.observe("r1", True) is None
    tr = ledger.observe("r1", True)
    assert tr == Transition("r1", True, 0.5, tr.gamma)
    assert tr.gamma == pytest.approx(gamma_quad(36, 36, 0.1), abs=1e-9)
    assert ledger.is_trusted("r1")


def test_transitions_match_oracle_on_mixed_sequence() -> None:
    pattern = [False, False, True, False, False, False, True, False] * 6 + [True, True, True, False] * 12
    ledger = TrustLedger(["r1"])
    got = [i for i, pos in enumerate(pattern) if ledger.observe("r1", pos) is not None]
    want = _walk(pattern)
    assert got == want
    assert len(want) >= 2  # the sequence goes down and back up


def test_recover_tau_above_theta() -> None:
    params = TrustParams(recover_tau=0.6)
    ledger = TrustLedger(["r1"], params)
    for _ in range(11):
        ledger.observe("r1", False)
    assert not ledger.is_trusted("r1")  # (1, 12)
    for _ in range(11):
        assert ledger.observe("r1", True) is None  # (12, 12): tau 0.5 < 0.6
    assert ledger.observe("r1", True) is None  # (13, 12): tau 0.52
    for _ in range(4):
        assert ledger.observe("r1", True) is None  # up to (17, 12): tau 0.567
    tr = ledger.observe("r1", True)  # (18, 12): tau 0.6
    assert tr is not None and tr.to_trusted and tr.tau == pytest.approx(0.6)
    assert ledger.is_trusted("r1")


# --- ledger ------------------------------------------------------------------------------------


def test_ledger_basics_and_errors() -> None:
    ledger = TrustLedger(["r1", "r2", "r3"])
    assert ledger.robots == ("r1", "r2", "r3")
    assert ledger.trusted() == frozenset({"r1", "r2", "r3"}) and ledger.untrusted() == frozenset()
    assert [s.robot for s in ledger.snapshots()] == ["r1", "r2", "r3"]
    ledger.observe("r2", True, weight=3, observer="r1")
    assert ledger.record("r2").alpha == 4.0
    assert ledger.snapshots()[1].tau == pytest.approx(0.8)
    with pytest.raises(UnknownRobotError) as exc:
        ledger.observe("r9", True)
    assert isinstance(exc.value, KeyError) and isinstance(exc.value, ValueError)
    assert "r9" in str(exc.value) and "\n" not in str(exc.value)
    for call in (lambda: ledger.is_trusted("r9"), lambda: ledger.record("r9")):
        with pytest.raises(UnknownRobotError):
            call()
    with pytest.raises(TrustError):
        TrustLedger(["r1", "r1"])


def test_assistors_bookkeeping() -> None:
    ledger = TrustLedger(["r1", "r2", "r3", "r4"])
    assert ledger.assistors() == frozenset()
    ledger.add_assistor("r1", "r3")
    ledger.add_assistor("r2", "r3")
    ledger.add_assistor("r1", "r4")
    ledger.add_assistor("r1", "r3")  # idempotent
    assert ledger.assistors() == frozenset({"r1", "r2"})
    assert ledger.assisting("r1") == frozenset({"r3", "r4"})
    assert ledger.assisted_by("r3") == frozenset({"r1", "r2"})
    assert ledger.assisted_by("r1") == frozenset()
    ledger.remove_assistor("r1", "r3")
    assert ledger.assisting("r1") == frozenset({"r4"})
    assert ledger.assisted_by("r3") == frozenset({"r2"})
    ledger.remove_assistor("r1")
    assert ledger.assistors() == frozenset({"r2"})
    ledger.remove_assistor("r1")  # nothing left: no error
    ledger.add_assistor("r4", "r3")
    assert ledger.release_assisted("r3") == frozenset({"r2", "r4"})
    assert ledger.assistors() == frozenset()
    with pytest.raises(TrustError):
        ledger.add_assistor("r1", "r1")
    with pytest.raises(UnknownRobotError):
        ledger.add_assistor("r1", "r9")
    with pytest.raises(UnknownRobotError):
        ledger.assisting("r9")
