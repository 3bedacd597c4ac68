"""The threshold-trust baseline of the paper's reference [10], as a pure rule.

Every patrol period the rule compares each robot's running max refresh M_k^r with the team's

    theta = mean(M_k^r over the team) + std(M_k^r over the team)

and a robot is *untrusted* as soon as ``M_k^r > theta``; it is trusted again as soon as ``M_k^r < theta``
(``M_k^r == theta`` keeps the current state). There is no evidence history: one noisy period is enough,
which is what the paper's Section VI.C contrasts its beta trust model with.

Choices where the paper and [10] are silent:

* "The team" is every robot of the team, the judged robot included and untrusted robots included (the
  plain team average; the beta model's monitor uses leave-one-out thresholds over the trusted robots).
* The standard deviation is the population one by default (``ddof`` 0, like the museum scenario's
  ``monitor.sigma_ddof``); no floor, so a team of identical robots with tiny jitter still has a threshold
  at a fraction of a second above its mean.
* Fewer than two robots: no threshold, nobody changes state.
* An *excused* robot (an assistor, or a former assistor whose window still holds its assisting time: the
  same set the central monitor excuses) is never made untrusted by the rule; it can become trusted again.
  Without this the helper that took a node would be condemned for helping, as in the beta model's case.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from trustpatrol.common.model.partition import robot_sort_key

logger = logging.getLogger(__name__)

__all__ = ["ThresholdJudgement", "ThresholdReport", "ThresholdTransition", "ThresholdTrust", "team_threshold"]


@dataclass(frozen=True, slots=True)
class ThresholdTransition:
    """A membership change decided by the rule (``to_trusted`` True: untrusted -> trusted)."""

    robot: str
    to_trusted: bool
    max_refresh_s: float
    threshold_s: float


@dataclass(frozen=True, slots=True)
class ThresholdJudgement:
    """One robot in one period: its M, whether it is over the threshold, excused, and trusted afterwards."""

    robot: str
    max_refresh_s: float
    over: bool
    excused: bool
    trusted: bool


@dataclass(frozen=True, slots=True)
class ThresholdReport:
    """One period of the rule: the team statistics (None without a threshold), judgements, transitions."""

    mean_s: float | None
    std_s: float | None
    threshold_s: float | None
    judgements: tuple[ThresholdJudgement, ...]
    transitions: tuple[ThresholdTransition, ...]


def team_threshold(values: Iterable[float], *, ddof: int = 0) -> tuple[float, float, float] | None:
    """``(mean, std, mean + std)`` of the team's running max values; None for fewer than two finite values.

    Args:
        values: M_k^r of every robot of the team.
        ddof: 0 for the population standard deviation, 1 for the sample one.
    """
    xs = [float(v) for v in values if math.isfinite(v)]
    if len(xs) < 2 or len(xs) - ddof <= 0:
        return None
    mean = sum(xs) / len(xs)
    std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - ddof))
    return mean, std, mean + std


class ThresholdTrust:
    """The trusted set of the threshold rule (see the module docstring)."""

    def __init__(self, robots: Iterable[str], *, ddof: int = 0) -> None:
        """Every robot starts trusted.

        Args:
            robots: the team.
            ddof: passed to :func:`team_threshold`.
        """
        self.robots = sorted(set(robots), key=robot_sort_key)
        if ddof not in (0, 1):
            raise ValueError(f"authority/core/threshold.py: ddof must be 0 or 1, got {ddof!r}")
        self.ddof = ddof
        self._untrusted: set[str] = set()

    def trusted(self) -> frozenset[str]:
        """The robots the rule trusts now."""
        return frozenset(r for r in self.robots if r not in self._untrusted)

    def is_trusted(self, robot: str) -> bool:
        """Whether the rule trusts ``robot`` now."""
        return robot not in self._untrusted

    def update(self, max_refresh: Mapping[str, float], *, excused: Iterable[str] = ()) -> ThresholdReport:
        """Judge one period and apply it.

        Args:
            max_refresh: M_k^r of every robot of the team (robots missing here are not judged and do not
                count in the team statistics).
            excused: robots that may not be made untrusted this period.

        Returns:
            The statistics, one judgement per judged robot (team order) and the transitions (team order).
        """
        judged = [r for r in self.robots if r in max_refresh]
        stats = team_threshold((max_refresh[r] for r in judged), ddof=self.ddof)
        if stats is None:
            judgements = tuple(
                ThresholdJudgement(r, float(max_refresh[r]), False, False, self.is_trusted(r)) for r in judged
            )
            return ThresholdReport(None, None, None, judgements, ())
        mean, std, theta = stats
        skip = frozenset(excused)
        judgements_list: list[ThresholdJudgement] = []
        transitions: list[ThresholdTransition] = []
        for r in judged:
            m = float(max_refresh[r])
            over = m > theta
            excused_now = over and r in skip
            if over and not excused_now and self.is_trusted(r):
                self._untrusted.add(r)
                transitions.append(ThresholdTransition(r, False, m, theta))
            elif m < theta and not self.is_trusted(r):
                self._untrusted.discard(r)
                transitions.append(ThresholdTransition(r, True, m, theta))
            judgements_list.append(ThresholdJudgement(r, m, over, excused_now, self.is_trusted(r)))
        for change in transitions:
            logger.debug("threshold: %s %s (M %.1f s, theta %.1f s)", change.robot,
                         "trusted again" if change.to_trusted else "untrusted", change.max_refresh_s, theta)
        return ThresholdReport(mean, std, theta, tuple(judgements_list), tuple(transitions))
