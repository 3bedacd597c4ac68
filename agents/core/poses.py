"""Pose samples of one robot: its trajectory at ``robots.pose_rate_hz`` and the Pose messages (pure).

Sample ``k`` is taken at ``t_start + k / pose_rate_hz`` from the run start on; a rate of 0 takes none.
Normally each sample is a timer event of the robot and a ``Pose`` message on the ``pose`` channel.

``record_only`` is a concession to a driver, kept here so the rest of the core does not know about it:
a driver in which nobody hears poses (the in-process one) sets it, and the samples are then neither
timer events nor messages. When the robot next runs (before a message, or in time order with its next
other event) the samples due meanwhile take their sequence numbers, so every later message is stamped as
in a run with pose messages, and the leg they fall on is noted; their poses are computed from that leg
only when the trajectory is read (the same floats as taking them one by one).
"""

from __future__ import annotations

import logging
import math

from trustpatrol.agents.core.kinematics import Leg, Pose2D
from trustpatrol.common.wire.contract import Send, Stamper
from trustpatrol.common.wire.messages import Pose

logger = logging.getLogger(__name__)

__all__ = ["PoseSampler"]


class PoseSampler:
    """The robot's pose samples: sent one by one, or only recorded (``record_only``)."""

    def __init__(self, rate_hz: float, stamper: Stamper) -> None:
        """Sample at ``rate_hz`` (0: never); ``stamper`` is the robot's (the samples take its numbers)."""
        self.stamper = stamper
        self.dt = 1.0 / rate_hz if rate_hz > 0 else None
        self.t_start = 0.0
        self.k = 0  # index of the next sample
        #: when sample k is due (inf: never): record_before has nothing to do before it
        self.next_at = math.inf if self.dt is None else 0.0
        self._trajectory: list[tuple[float, float, float, float]] = []
        #: record-only samples not computed yet: (t_start, first k, end k, leg or None, rest pose)
        self._pending: list[tuple[float, int, int, Leg | None, Pose2D]] = []
        #: set by a driver in which nobody hears poses: record the samples, send no message, ask no timer
        self.record_only = False
        #: samples recorded without a message
        self.recorded_only = 0

    @property
    def trajectory(self) -> list[tuple[float, float, float, float]]:
        """(t, x, y, theta) of every pose sample so far."""
        if self._pending:
            out = self._trajectory
            dt = self.dt
            for t_start, k0, k1, leg, rest in self._pending:
                times = [t_start + k * dt for k in range(k0, k1)]  # type: ignore[operator]
                if leg is not None:
                    out += leg.sample(times)
                else:
                    out += [(tk, rest.x, rest.y, rest.theta) for tk in times]
            self._pending.clear()
        return self._trajectory

    def start(self, t_start: float) -> None:
        """The run starts at ``t_start``: the first sample is due then."""
        self.t_start = t_start
        self.k = 0
        self._moved()

    def next_time(self) -> float | None:
        """When the next sample is due (None: no samples)."""
        if self.dt is None:
            return None
        return self.t_start + self.k * self.dt

    def emit(self, t: float, pose: Pose2D) -> Send:
        """Take the sample due at ``t`` (the robot is at ``pose``) and return its Pose message."""
        self.trajectory.append((t, pose.x, pose.y, pose.theta))  # after any pending samples
        self.k += 1
        self._moved()
        return Send("pose", self.stamper.make(Pose, t=t, x=pose.x, y=pose.y, theta=pose.theta))

    def due(self, t: float, until: float, bound: float, leg: Leg | None, rest: Pose2D) -> list[Send]:
        """The sample due at ``t`` has come in the robot's event loop, which runs to ``until``.

        Normally it is taken and sent. In ``record_only`` mode every sample before ``bound`` (the robot's
        next other event, which wins a tie) is recorded at once, or up to and including ``until`` if that
        comes first; nothing is sent.
        """
        if not self.record_only:
            return [self.emit(t, leg.pose_at(t) if leg is not None else rest)]
        self.record_before(bound if bound <= until else until, leg, rest, inclusive=bound > until)
        return []

    def record_before(self, until: float, leg: Leg | None, rest: Pose2D, *, inclusive: bool = False) -> None:
        """Record every sample before ``until`` (or at it, if ``inclusive``), in ``record_only`` mode.

        Args:
            until: the samples due before this time are taken.
            leg: the leg under way, which holds for all of them (no arrival lies in between).
            rest: where the robot stands if no leg is under way.
            inclusive: take a sample due exactly at ``until`` too.
        """
        if self.dt is None:
            return
        t_start, dt, k0 = self.t_start, self.dt, self.k
        first = t_start + k0 * dt
        if first > until or (first == until and not inclusive):
            return  # the common case (the robot runs more often than it samples): nothing due

        # sample k is due if t_start + k dt (non-decreasing in k) is before until, or at it when inclusive
        k = max(k0 + 1, int((until - t_start) / dt))  # a guess, then stepped to the first sample not due
        while (t := t_start + k * dt) < until or (inclusive and t == until):
            k += 1
        while k - 1 > k0 and not ((t := t_start + (k - 1) * dt) < until or (inclusive and t == until)):
            k -= 1
        self._pending.append((t_start, k0, k, leg, rest))
        self.stamper.skip(k - k0)  # the sequence numbers the pose messages would take
        self.recorded_only += k - k0
        self.k = k
        self.next_at = t_start + k * dt  # _moved(), inlined

    def _moved(self) -> None:
        """The next sample changed: when it is due (:attr:`next_at`)."""
        self.next_at = math.inf if self.dt is None else self.t_start + self.k * self.dt
