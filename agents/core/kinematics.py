"""Unicycle kinematics of a patrol robot, computed in closed form (never stepped).

A robot has a maximum forward speed ``v`` and a maximum turn rate ``w``. To reach the next waypoint it
first turns in place to face it, the shortest way round (``|dtheta| / w`` seconds), then drives straight
at ``v``. Driving along a graph edge takes ``length / v``, where ``length`` is the edge's graph length;
the graph guarantees it is never shorter than the straight line, and when it is longer (a corridor that
bends around obstacles) the pose is still interpolated along the straight segment, only more slowly.
A waypoint at the robot's own position needs no turn (its heading is undefined) and is reached after
``length / v`` seconds of standing still.

A :class:`Leg` is the piecewise motion through a list of waypoints: alternating turn and drive phases,
each linear in time. ``pose_at(t)`` evaluates it at any time (clamped to the leg), so a driver can
sample poses at any rate without affecting the timing.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

logger = logging.getLogger(__name__)

__all__ = ["DWELL_ANGLE", "KinematicsError", "Pose2D", "Phase", "Leg", "plan_leg", "spin_leg", "wrap_angle"]

#: Below this straight-line distance (metres) a waypoint counts as "where the robot already is".
SAME_PLACE = 1e-9
#: A robot with a one-node route dwells on it by turning in place through this angle (a full
#: look-around) between two visits, so it re-visits the node every ``DWELL_ANGLE / turn_rate`` seconds.
DWELL_ANGLE = 2.0 * math.pi


class KinematicsError(ValueError):
    """Bad input to motion planning (non-positive speed or turn rate, bad length or time)."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi]."""
    return math.remainder(angle, 2.0 * math.pi)


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position in metres, heading in radians (0 = +x, counter-clockwise)."""

    x: float
    y: float
    theta: float


@dataclass(frozen=True, slots=True)
class Phase:
    """One piece of a leg, linear in time from ``start`` (at ``t_start``) to ``end`` (at ``t_end``).

    Attributes:
        kind: ``"turn"`` (position fixed, heading changes by ``dtheta``) or ``"drive"`` (heading fixed).
        dtheta: signed heading change of a turn (unwrapped; 0 for a drive).
    """

    kind: str
    t_start: float
    t_end: float
    start: Pose2D
    end: Pose2D
    dtheta: float = 0.0

    def pose_at(self, t: float) -> Pose2D:
        span = self.t_end - self.t_start
        frac = 1.0 if span <= 0.0 else min(max((t - self.t_start) / span, 0.0), 1.0)
        if self.kind == "turn":
            return Pose2D(self.start.x, self.start.y, wrap_angle(self.start.theta + frac * self.dtheta))
        return Pose2D(
            self.start.x + frac * (self.end.x - self.start.x),
            self.start.y + frac * (self.end.y - self.start.y),
            self.start.theta,
        )


@dataclass(frozen=True)
class Leg:
    """The motion from ``start_pose`` at ``t0`` through a list of waypoints.

    Attributes:
        start_pose: pose at ``t0``.
        t0: start time (sim seconds).
        phases: the turn and drive phases in time order (zero-length ones are left out).
        arrival: time the last waypoint is reached (``t0`` for an empty leg).
        end_pose: pose at ``arrival``.
        turn_time: total time spent turning.
        drive_time: total time spent driving (or standing on a zero-distance waypoint).
    """

    start_pose: Pose2D
    t0: float
    phases: tuple[Phase, ...]
    arrival: float
    end_pose: Pose2D
    turn_time: float = 0.0
    drive_time: float = 0.0
    _starts: list[float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", [p.t_start for p in self.phases])

    @property
    def duration(self) -> float:
        return self.arrival - self.t0

    def pose_at(self, t: float) -> Pose2D:
        """The pose at time ``t``, clamped to ``[t0, arrival]``."""
        if not self.phases or t <= self.t0:
            return self.start_pose
        if t >= self.arrival:
            return self.end_pose
        i = bisect.bisect_right(self._starts, t) - 1
        return self.phases[max(i, 0)].pose_at(t)

    def sample(self, times: Sequence[float]) -> list[tuple[float, float, float, float]]:
        """``(t, x, y, theta)`` for each of the non-decreasing ``times``: exactly ``pose_at``, without objects."""
        out: list[tuple[float, float, float, float]] = []
        phases, starts, n = self.phases, self._starts, len(self.phases)
        first, last = self.start_pose, self.end_pose
        i = 0
        for t in times:
            if not phases or t <= self.t0:
                out.append((t, first.x, first.y, first.theta))
                continue
            if t >= self.arrival:
                out.append((t, last.x, last.y, last.theta))
                continue
            while i + 1 < n and starts[i + 1] <= t:  # the last phase starting at or before t (bisect_right - 1)
                i += 1
            ph = phases[i]
            a = ph.start
            span = ph.t_end - ph.t_start
            frac = 1.0 if span <= 0.0 else min(max((t - ph.t_start) / span, 0.0), 1.0)
            if ph.kind == "turn":
                out.append((t, a.x, a.y, wrap_angle(a.theta + frac * ph.dtheta)))
            else:
                b = ph.end
                out.append((t, a.x + frac * (b.x - a.x), a.y + frac * (b.y - a.y), a.theta))
        return out


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise KinematicsError(f"kinematics.py: {name} must be a finite number > 0, got {value!r}")
    return value


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise KinematicsError(f"kinematics.py: {name} must be finite, got {value!r}")
    return value


def plan_leg(
    start_pose: Pose2D,
    waypoints: Sequence[tuple[float, float, float]],
    t0: float,
    speed: float,
    turn_rate: float,
) -> Leg:
    """Plan turn-then-drive motion through ``waypoints``.

    Args:
        start_pose: where the robot is, and its heading, at ``t0``.
        waypoints: ``(x, y, length)`` per waypoint, in order; ``length`` is the travel length from the
            previous waypoint (the start pose for the first), normally the graph edge length, >= 0.
            Typically the nodes of ``graph.path(u, v)`` after ``u``.
        t0: start time (sim seconds).
        speed: maximum forward speed (m/s), > 0.
        turn_rate: maximum turn rate (rad/s), > 0.

    Returns:
        The leg; ``arrival`` is when the last waypoint is reached, the robot then faces along the last
        segment (no final turn).

    Raises:
        KinematicsError: a non-positive or non-finite speed or turn rate, a negative or non-finite
            length or coordinate, or a non-finite ``t0``.
    """
    speed = _check_positive("speed", speed)
    turn_rate = _check_positive("turn_rate", turn_rate)
    t = _check_finite("t0", t0)
    pose = Pose2D(_check_finite("start_pose.x", start_pose.x), _check_finite("start_pose.y", start_pose.y),
                  wrap_angle(_check_finite("start_pose.theta", start_pose.theta)))
    first = pose
    phases: list[Phase] = []
    turn_total = drive_total = 0.0
    for i, wp in enumerate(waypoints):
        x, y, length = (float(v) for v in wp)
        _check_finite(f"waypoints[{i}].x", x)
        _check_finite(f"waypoints[{i}].y", y)
        if not math.isfinite(length) or length < 0.0:
            raise KinematicsError(f"kinematics.py: waypoints[{i}].length must be finite and >= 0, got {length!r}")
        dx, dy = x - pose.x, y - pose.y
        if math.hypot(dx, dy) > SAME_PLACE:
            dtheta = wrap_angle(math.atan2(dy, dx) - pose.theta)
            if dtheta != 0.0:
                turn = abs(dtheta) / turn_rate
                faced = Pose2D(pose.x, pose.y, wrap_angle(pose.theta + dtheta))
                phases.append(Phase("turn", t, t + turn, pose, faced, dtheta))
                t += turn
                turn_total += turn
                pose = faced
        drive = length / speed
        moved = Pose2D(x, y, pose.theta)
        if drive > 0.0:
            phases.append(Phase("drive", t, t + drive, pose, moved))
            t += drive
            drive_total += drive
        pose = moved
    return Leg(first, float(t0), tuple(phases), t, pose, turn_total, drive_total)


def spin_leg(start_pose: Pose2D, t0: float, angle: float, turn_rate: float) -> Leg:
    """Turn in place by ``angle`` radians (signed, may exceed pi: a full look-around is 2 pi).

    Raises:
        KinematicsError: a non-positive turn rate or non-finite input.
    """
    turn_rate = _check_positive("turn_rate", turn_rate)
    t0 = _check_finite("t0", t0)
    angle = _check_finite("angle", angle)
    if angle == 0.0:
        return Leg(start_pose, t0, (), t0, start_pose)
    turn = abs(angle) / turn_rate
    end = Pose2D(start_pose.x, start_pose.y, wrap_angle(start_pose.theta + angle))
    return Leg(start_pose, t0, (Phase("turn", t0, t0 + turn, start_pose, end, angle),), t0 + turn, end, turn, 0.0)
