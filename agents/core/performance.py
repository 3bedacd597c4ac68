"""How fast one robot really drives: the poor performer's speed draws and transient slowdowns (pure).

* Poor performer (``robot_id in robots.poor`` where the strategy policy lets poor performers perform
  poorly): its max speed is resampled from N(poor_speed_mean, poor_speed_std) and clipped to
  [poor_speed_min, poor_speed_max] after each visit at ``t >= poor_onset_s``, and once at the start if
  the onset is 0. Clipping is needed: a normal sample is near zero or negative with a few per cent
  probability, which would stall or reverse the robot (see ``common/model/scenarios/museum.toml``). The turn
  rate is not affected.
* Transient slowdowns (any robot, ``slowdown_rate_per_h`` > 0): a Poisson process of onsets over the run
  is drawn from the robot's generator at the RunStart; each lasts ``slowdown_duration_s``. A leg that
  starts inside a slowdown is driven at ``speed * slowdown_factor`` for its whole length (a leg is one
  node-to-node trip, short against a slowdown). The turn rate is not affected.
* Random streams: ``numpy.random.default_rng([seed, robot index])``, the index being the number in
  ``r<i>`` (:func:`robot_index`). The order of the draws is part of the behaviour: the slowdowns first,
  at the RunStart, then one speed draw at the start (onset 0) and one after each visit.
"""

from __future__ import annotations

import logging
import re
from typing import Any, Final

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["PerformanceModel", "robot_index"]

_ROBOT_ID: Final = re.compile(r"^r(\d+)$")
#: Speed draws taken from the generator at once. The generator draws nothing else after the slowdowns (the order
#: of the module docstring), so a batch gives the draws one by one would: a scalar draw is 3.6 k instructions.
_NORMAL_BATCH: Final = 64


def robot_index(robot_id: str, team: list[str]) -> int:
    """The number of the robot's random stream: ``i`` of ``r<i>``, else its 1-based place in ``team``."""
    match = _ROBOT_ID.match(robot_id)
    return int(match.group(1)) if match else team.index(robot_id) + 1


class PerformanceModel:
    """One robot's max forward speed over time, drawn from its own random stream."""

    def __init__(self, robots: Any, rng: np.random.Generator, *, poor: bool) -> None:
        """Set up a robot at nominal speed.

        Args:
            robots: the scenario's ``[robots]`` section (``RobotsConfig``).
            rng: the robot's random generator (used only here).
            poor: the robot is a poor performer in this run.
        """
        self.config = robots
        self.rng = rng
        self.poor = poor
        self.nominal_speed = float(robots.speed)
        self.speed = self.nominal_speed  # current max forward speed
        #: (t, max speed) of every speed change of a poor performer (and the start)
        self.speed_log: list[tuple[float, float]] = []
        #: (onset, end) of every slowdown of the run
        self.slowdowns: list[tuple[float, float]] = []
        self._normals: list[float] = []  # the poor performer's next speed draws, the next one last

    def start(self, t_start: float, duration: float) -> None:
        """Draw the run's slowdowns, then the poor performer's first speed if its onset has come."""
        self.slowdowns = self._sample_slowdowns(t_start, duration)
        if self.poor and self.config.poor_onset_s <= t_start:
            self._resample_speed(t_start)
        else:
            self.speed_log.append((t_start, self.speed))

    def after_visit(self, t: float) -> None:
        """A visit at ``t``: a poor performer past its onset draws a new speed."""
        if self.poor and t >= self.config.poor_onset_s:
            self._resample_speed(t)

    def leg_speed(self, t: float) -> float:
        """The max forward speed of a leg starting at ``t``."""
        slowed = bool(self.slowdowns) and any(a <= t < b for a, b in self.slowdowns)
        return self.speed * (self.config.slowdown_factor if slowed else 1.0)

    def _resample_speed(self, t: float) -> None:
        rc = self.config
        if not self._normals:  # drawn _NORMAL_BATCH at a time: the same numbers as one by one, in the same order
            self._normals = self.rng.normal(rc.poor_speed_mean, rc.poor_speed_std, _NORMAL_BATCH).tolist()[::-1]
        sample = self._normals.pop()
        self.speed = float(min(max(sample, rc.poor_speed_min), rc.poor_speed_max))  # np.clip without its ~5 us
        self.speed_log.append((t, self.speed))

    def _sample_slowdowns(self, t_start: float, duration: float) -> list[tuple[float, float]]:
        rc = self.config
        if rc.slowdown_rate_per_h <= 0.0 or rc.slowdown_duration_s <= 0.0:
            return []
        mean_gap = 3600.0 / rc.slowdown_rate_per_h
        out: list[tuple[float, float]] = []
        t = t_start
        while True:
            t += float(self.rng.exponential(mean_gap))
            if t >= duration:
                return out
            out.append((t, t + rc.slowdown_duration_s))
