"""Beta-model trust (paper Section IV.B, eq. 1-3; the mechanism of TRAVOS).

Each robot has a record of positive and negative observations. The record's evidence defines a
Beta(alpha, beta) belief about the robot behaving well; its trust value is the expected value
``tau = alpha / (alpha + beta)`` (eq. 1-2) and its confidence ``gamma`` is the probability mass of
that Beta distribution within ``tau +- eps`` (eq. 3), the window clipped to [0, 1].

Confidence is computed with the regularized incomplete beta function,
``betainc(a, b, hi) - betainc(a, b, lo)``. This equals eq. 3 (the normalising integral of eq. 3 is
the complete beta function B(a, b)) but, unlike the literal ratio of two integrals, it does not
overflow: the literal form gives NaN from about alpha = beta = 540, this one stays finite for counts
beyond 1e9.

Dimensions (paper IV.B, last paragraph, and IV.C: "a mixture of weights for each"). Observations are
filed under a dimension (only ``"refresh"`` in this project). The weights of
``TrustParams.dimension_weights`` are normalised to sum to 1 over the dimensions of that map, and the
record's Beta parameters pool the weighted evidence::

    alpha = prior_alpha + sum_d w_d * positive_d
    beta  = prior_beta  + sum_d w_d * negative_d      (sum_d w_d = 1)

This keeps a single Beta distribution, so tau and gamma keep their meaning (a linear mix of per-dimension
tau values would have no confidence), and with one dimension it is exactly the paper's model. A
dimension's weight scales how much one of its observations counts as evidence; a dimension with
weight 0 is recorded (for reporting) but does not move trust. Observing a dimension that is not in the
weights map is an error, so a misspelt dimension cannot silently carry no weight.

Membership with hysteresis. The paper's rule (untrusted iff tau < theta_tau and gamma > theta_gamma)
applied at every observation lets one positive observation clear a robot whose trust is still far below
the threshold, only because the extra observation moves tau and so lowers gamma: from
(alpha, beta) = (11, 36), eps 0.1, theta_gamma 0.9, gamma is 0.902 at tau 0.234; one positive gives
(12, 36), tau 0.25 and gamma 0.897 < 0.9, so the AND rule would call the robot trusted again. The paper
says instead that "a succession of positive observations" moves an untrusted agent back. This module
therefore keeps a membership state per robot and moves it as follows:

* trusted -> untrusted when ``tau < theta_tau and gamma > theta_gamma`` (the paper's condition);
* untrusted -> trusted only when ``tau >= recover_tau`` (default 0.5 = theta_tau), whatever gamma is.

So confidence is needed to condemn a robot but not to keep it condemned; getting back requires the
evidence itself to turn (with the defaults, as many positive as negative observations in all).
``recover_tau`` must be at least ``theta_tau``, otherwise a robot could recover while it still meets
the condemning condition. Every robot starts trusted with the prior (1, 1) (tau 0.5, gamma 0.2).

Per-observer counts are kept beside the pooled ones (who reported what), for reporting and for a later
trust-weighted reputation; they do not change alpha and beta.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Final, NamedTuple

from scipy.special import betainc

from trustpatrol.common.model.model_errors import TrustError, UnknownRobotError

logger = logging.getLogger(__name__)

_WHERE: Final = "common/trust.py"
_NO_CELLS: Final[Mapping[str, list[float]]] = MappingProxyType({})  # the cell_map of a dimension nobody reported on

DEFAULT_DIMENSION: Final = "refresh"
DEFAULT_OBSERVER: Final = "authority"


def _positive_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise TrustError(f"{_WHERE}: {name} must be finite and > 0, got {value!r}")
    return value


def expected_trust(alpha: float, beta: float) -> float:
    """Trust value tau = alpha / (alpha + beta) (eq. 1); TrustError unless both are finite and > 0."""
    a = _positive_finite("alpha", alpha)
    b = _positive_finite("beta", beta)
    return a / (a + b)


def confidence(alpha: float, beta: float, eps: float) -> float:
    """Confidence gamma: the Beta(alpha, beta) mass within tau +- eps, limits clipped to [0, 1] (eq. 3).

    Computed as ``betainc(alpha, beta, hi) - betainc(alpha, beta, lo)``; finite for counts of 1e6 and more.

    Raises:
        TrustError: alpha, beta or eps is not finite or not > 0.
    """
    return _confidence(_positive_finite("alpha", alpha), _positive_finite("beta", beta), _positive_finite("eps", eps))


@functools.lru_cache(maxsize=1 << 16)
def _confidence(a: float, b: float, e: float) -> float:
    """:func:`confidence` of checked values; kept: a run asks for the same few counts over and over."""
    tau = a / (a + b)
    lo = max(0.0, tau - e)
    hi = min(1.0, tau + e)
    upper = 1.0 if hi >= 1.0 else float(betainc(a, b, hi))
    lower = 0.0 if lo <= 0.0 else float(betainc(a, b, lo))
    gamma = upper - lower
    if not math.isfinite(gamma):  # pragma: no cover - betainc is finite on (0, 1) for finite a, b
        raise TrustError(f"{_WHERE}: confidence is not finite for alpha={a!r}, beta={b!r}, eps={e!r}")
    return min(1.0, max(0.0, gamma))


def _normalise_weights(
    weights: Mapping[str, float] | Iterable[tuple[str, float]],
) -> tuple[tuple[str, float], ...]:
    pairs = list(weights.items()) if isinstance(weights, Mapping) else [tuple(p) for p in weights]
    if not pairs:
        raise TrustError(f"{_WHERE}: dimension_weights must name at least one dimension")
    seen: dict[str, float] = {}
    for name, w in pairs:
        if not isinstance(name, str) or not name:
            raise TrustError(f"{_WHERE}: dimension_weights has a bad dimension name {name!r}")
        if name in seen:
            raise TrustError(f"{_WHERE}: dimension_weights names {name!r} twice")
        w = float(w)  # type: ignore[arg-type]  # a bad value raises here
        if not math.isfinite(w) or w < 0.0:
            raise TrustError(f"{_WHERE}: dimension_weights[{name!r}] must be finite and >= 0, got {w!r}")
        seen[name] = w
    if sum(seen.values()) <= 0.0:
        raise TrustError(f"{_WHERE}: dimension_weights must have a positive sum")
    return tuple(sorted(seen.items()))


@dataclass(frozen=True)
class TrustParams:
    """Parameters of the trust model.

    Attributes:
        eps: Half-width of the confidence window around tau (eq. 3), in (0, 1).
        theta_tau: Trust threshold; untrusted requires tau < theta_tau (paper: 0.5).
        theta_gamma: Confidence threshold; untrusted requires gamma > theta_gamma, in [0, 1).
        recover_tau: An untrusted robot is trusted again once tau >= recover_tau; in [theta_tau, 1).
        prior_alpha: Prior positive count (paper: uniform prior, 1).
        prior_beta: Prior negative count (paper: uniform prior, 1).
        dimension_weights: Weight per trust dimension; a Mapping is accepted and stored as a sorted
            tuple of (name, weight) pairs so that the parameters stay hashable. See ``weights``.
    """

    eps: float = 0.1
    theta_tau: float = 0.5
    theta_gamma: float = 0.9
    recover_tau: float = 0.5
    prior_alpha: float = 1.0
    prior_beta: float = 1.0
    dimension_weights: Mapping[str, float] | tuple[tuple[str, float], ...] = field(
        default=((DEFAULT_DIMENSION, 1.0),)
    )

    def __post_init__(self) -> None:
        for name, lo, hi, lo_open in (
            ("eps", 0.0, 1.0, True),
            ("theta_tau", 0.0, 1.0, True),
            ("theta_gamma", 0.0, 1.0, False),
            ("recover_tau", float(self.theta_tau), 1.0, False),
        ):
            value = float(getattr(self, name))
            if not (lo < value < hi if lo_open else lo <= value < hi):
                span = f"{'(' if lo_open else '['}{lo!r}, {hi!r})"
                raise TrustError(f"{_WHERE}: TrustParams.{name} must be in {span}, got {value!r}")
            object.__setattr__(self, name, value)
        for name in ("prior_alpha", "prior_beta"):
            object.__setattr__(self, name, _positive_finite(f"TrustParams.{name}", getattr(self, name)))
        object.__setattr__(self, "dimension_weights", _normalise_weights(self.dimension_weights))

    def weights(self) -> dict[str, float]:
        """The dimension weights normalised to sum to 1."""
        pairs: tuple[tuple[str, float], ...] = self.dimension_weights  # type: ignore[assignment]
        total = sum(w for _, w in pairs)
        return {name: w / total for name, w in pairs}


class TrustSnapshot(NamedTuple):
    """One robot's trust state at one moment (a NamedTuple: read per robot per period and per trust entry)."""

    robot: str
    alpha: float
    beta: float
    tau: float
    gamma: float
    trusted: bool


@dataclass(frozen=True)
class Transition:
    """A change of membership: ``to_trusted`` is True for untrusted -> trusted."""

    robot: str
    to_trusted: bool
    tau: float
    gamma: float


class TrustRecord:
    """One robot's evidence and its trusted/untrusted membership (with hysteresis, see module doc)."""

    def __init__(self, robot: str, params: TrustParams | None = None) -> None:
        """Start a record at the prior, trusted.

        Args:
            robot: Robot id (``r1`` .. ``rN``).
            params: Trust parameters; defaults to ``TrustParams()``.
        """
        self.robot = robot
        self.params = params if params is not None else TrustParams()
        self._weights = self.params.weights()
        # (observer, dimension) -> [positive weight, negative weight]
        self._counts: dict[tuple[str, str], list[float]] = {}
        self._by_dimension: dict[str, dict[str, list[float]]] = {}  # dimension -> observer -> the same cells
        self._n = 0
        self._trusted = True
        self._ab: tuple[float, float] | None = None  # (alpha, beta) until the next observation
        self._tau: tuple[tuple[float, float], float] | None = None  # ((alpha, beta), tau of them)
        self._gamma: tuple[tuple[float, float], float] | None = None  # ((alpha, beta), gamma of them)

    def observe(
        self,
        positive: bool,
        *,
        weight: float = 1.0,
        observer: str = DEFAULT_OBSERVER,
        dimension: str = DEFAULT_DIMENSION,
    ) -> None:
        """Add one observation and update membership.

        Args:
            positive: True adds to the positive (alpha) count, False to the negative (beta) count.
            weight: Evidence carried by this observation, finite and > 0.
            observer: Who made the observation (kept for reporting and reputation).
            dimension: Trust dimension; must be a key of ``params.dimension_weights``.

        Raises:
            TrustError: bad weight, unknown dimension or empty observer.
        """
        w = float(weight)
        if not math.isfinite(w) or w <= 0.0:
            raise TrustError(f"{_WHERE}: observation weight for {self.robot} must be finite and > 0, got {w!r}")
        if dimension not in self._weights:
            raise TrustError(
                f"{_WHERE}: unknown trust dimension {dimension!r} for {self.robot} "
                f"(known: {', '.join(sorted(self._weights))})"
            )
        if not isinstance(observer, str) or not observer:
            raise TrustError(f"{_WHERE}: observer of an observation of {self.robot} must be a non-empty str")
        cells = self._by_dimension.get(dimension)
        if cells is None:
            cells = self._by_dimension[dimension] = {}
        cell = cells.get(observer)
        if cell is None:
            cell = cells[observer] = self._counts[(observer, dimension)] = [0.0, 0.0]
        cell[0 if positive else 1] += w
        self._n += 1
        self._ab = None
        if self._trusted:  # membership, with hysteresis (see the module doc)
            if self.untrusted_condition():
                self._trusted = False
        elif self.tau >= self.params.recover_tau:
            self._trusted = True

    def counts(self, *, dimension: str | None = None, observer: str | None = None) -> tuple[float, float]:
        """Raw (positive, negative) observation weight, optionally restricted to a dimension and/or observer.

        These are the sums of observation weights before dimension weighting and without the prior.
        """
        pos = neg = 0.0
        for (obs, dim), (p, n) in self._counts.items():
            if (dimension is None or dim == dimension) and (observer is None or obs == observer):
                pos += p
                neg += n
        return pos, neg

    def observers(self) -> frozenset[str]:
        """Everyone who has reported an observation of this robot."""
        return frozenset(obs for obs, _ in self._counts)

    def cells(self, dimension: str) -> list[tuple[str, float, float]]:
        """(observer, positive, negative) of every observer of ``dimension``, in order of first report: the
        ``counts(observer=o, dimension=dimension)`` of each ``o`` without a pass over every cell per observer."""
        return [(obs, p, n) for obs, (p, n) in self._by_dimension.get(dimension, {}).items()]

    def cell_map(self, dimension: str) -> Mapping[str, list[float]]:
        """observer -> [positive, negative] of ``dimension``, in order of first report: :meth:`cells` as the record's
        own (live) table, to be read, not changed."""
        return self._by_dimension.get(dimension, _NO_CELLS)

    @property
    def n_observations(self) -> int:
        """Number of observations recorded (regardless of weight)."""
        return self._n

    def _alpha_beta(self) -> tuple[float, float]:
        if self._ab is None:  # read far more often than observed: the sums are kept until the next observation
            weights, pos, neg = self._weights, 0.0, 0.0
            for (_, dim), (p, n) in self._counts.items():  # both pooled sums in one pass, in the cells' order
                pos += weights[dim] * p
                neg += weights[dim] * n
            self._ab = (self.params.prior_alpha + pos, self.params.prior_beta + neg)
        return self._ab

    @property
    def alpha(self) -> float:
        """prior_alpha + sum over dimensions of normalised weight x positive count."""
        return self._alpha_beta()[0]

    @property
    def beta(self) -> float:
        """prior_beta + sum over dimensions of normalised weight x negative count."""
        return self._alpha_beta()[1]

    @property
    def tau(self) -> float:
        """Trust value (eq. 1), kept with the (alpha, beta) it is of (a reporter's credibility reads it per report).
        Not checked again: both are a checked prior plus checked weights (``expected_trust``'s checks, skipped)."""
        ab = self._ab if self._ab is not None else self._alpha_beta()  # read per co-reporter of every observation
        if self._tau is None or self._tau[0] is not ab:
            self._tau = (ab, ab[0] / (ab[0] + ab[1]))
        return self._tau[1]

    @property
    def gamma(self) -> float:
        """Confidence in tau (eq. 3) with ``params.eps`` (checked as alpha and beta are: ``tau``), kept like tau."""
        ab = self._alpha_beta()
        if self._gamma is None or self._gamma[0] is not ab:
            self._gamma = (ab, _confidence(ab[0], ab[1], self.params.eps))
        return self._gamma[1]

    @property
    def trusted(self) -> bool:
        """Current membership (hysteresis applied)."""
        return self._trusted

    def untrusted_condition(self) -> bool:
        """The paper's condition: tau < theta_tau and gamma > theta_gamma (membership may differ)."""
        return self.tau < self.params.theta_tau and self.gamma > self.params.theta_gamma

    def snapshot(self) -> TrustSnapshot:
        """The current state as an immutable value."""
        a, b = self._alpha_beta()
        return TrustSnapshot(self.robot, a, b, self.tau, self.gamma, self._trusted)
