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
from dataclasses import dataclass
from typing import Final, final

logger = logging.getLogger(__name__)

__all__ = ["DWELL_ANGLE", "KinematicsError", "Pose2D", "Phase", "Leg", "LegShape", "leg_shape", "plan_leg", "spin_leg",
           "spin_shape", "wrap_angle"]

#: Below this straight-line distance (metres) a waypoint counts as "where the robot already is".
SAME_PLACE: Final = 1e-9
#: A robot with a one-node route dwells on it by turning in place through this angle (a full
#: look-around) between two visits, so it re-visits the node every ``DWELL_ANGLE / turn_rate`` seconds.
DWELL_ANGLE: Final = 2.0 * math.pi


class KinematicsError(ValueError):
    """Bad input to motion planning (non-positive speed or turn rate, bad length or time)."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi]."""
    return math.remainder(angle, 2.0 * math.pi)


@final
class Pose2D:
    """A planar pose: position in metres, heading in radians (0 = +x, counter-clockwise). Immutable.

    A plain class, not a frozen dataclass: a dataclass's ``__init__`` stays interpreted in the compiled build
    (``docs/compiled.md``), and every leg builds several poses (0.5 us against 0.02 us compiled). ``Final``
    makes the fields read-only to mypy, and to everyone in the compiled build.
    """

    __slots__ = ("x", "y", "theta")
    x: Final[float]
    y: Final[float]
    theta: Final[float]

    def __init__(self, x: float, y: float, theta: float) -> None:
        self.x = x
        self.y = y
        self.theta = theta

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose2D):
            return NotImplemented
        return self.x == other.x and self.y == other.y and self.theta == other.theta

    def __hash__(self) -> int:
        return hash((self.x, self.y, self.theta))

    def __repr__(self) -> str:
        return f"Pose2D(x={self.x!r}, y={self.y!r}, theta={self.theta!r})"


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


#: One phase of a :class:`LegShape`: (kind, duration, start, end, dtheta).
Step = tuple[str, float, Pose2D, Pose2D, float]


@final
class LegShape:
    """The time-free part of a leg: where it starts and ends and its pieces, without clock times. Immutable.

    A leg's motion depends on its start pose, waypoints, speed and turn rate only, so a robot that drives
    the same route at the same speed can reuse the shape of each of its legs (``Leg(shape, t0)``). A plain
    class for :class:`Pose2D`'s reason.

    Attributes:
        start_pose: pose at the start.
        end_pose: pose at the arrival.
        steps: ``(kind, duration, start, end, dtheta)`` per phase, in order (zero-length ones left out).
        turn_time: total time spent turning.
        drive_time: total time spent driving (or standing on a zero-distance waypoint).
    """

    __slots__ = ("start_pose", "end_pose", "steps", "turn_time", "drive_time")
    start_pose: Final[Pose2D]
    end_pose: Final[Pose2D]
    steps: Final[tuple[Step, ...]]
    turn_time: Final[float]
    drive_time: Final[float]

    def __init__(self, start_pose: Pose2D, end_pose: Pose2D, steps: tuple[Step, ...], turn_time: float = 0.0,
                 drive_time: float = 0.0) -> None:
        self.start_pose = start_pose
        self.end_pose = end_pose
        self.steps = steps
        self.turn_time = turn_time
        self.drive_time = drive_time

    def _fields(self) -> tuple[Pose2D, Pose2D, tuple[Step, ...], float, float]:
        return self.start_pose, self.end_pose, self.steps, self.turn_time, self.drive_time

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LegShape):
            return NotImplemented
        return self._fields() == other._fields()

    def __hash__(self) -> int:
        return hash(self._fields())

    def __repr__(self) -> str:
        return (f"LegShape(start_pose={self.start_pose!r}, end_pose={self.end_pose!r}, steps={self.steps!r}, "
                f"turn_time={self.turn_time!r}, drive_time={self.drive_time!r})")


class Leg:
    """The motion from ``start_pose`` at ``t0`` through a list of waypoints: a :class:`LegShape` placed in time.

    Only ``arrival`` is computed up front; the phases (with their clock times) are built when a pose is
    first asked for.

    Attributes:
        shape: the time-free motion.
        t0: start time (sim seconds).
        arrival: time the last waypoint is reached (``t0`` for an empty leg).
    """

    __slots__ = ("shape", "t0", "arrival", "_phases", "_starts")

    def __init__(self, shape: LegShape, t0: float) -> None:
        self.shape = shape
        self.t0 = t0
        t = t0
        for step in shape.steps:  # the same additions, in the same order, as the phases' clock times
            t += step[1]
        self.arrival = t
        self._phases: tuple[Phase, ...] | None = None
        self._starts: list[float] = []

    @property
    def start_pose(self) -> Pose2D:
        return self.shape.start_pose

    @property
    def end_pose(self) -> Pose2D:
        return self.shape.end_pose

    @property
    def turn_time(self) -> float:
        return self.shape.turn_time

    @property
    def drive_time(self) -> float:
        return self.shape.drive_time

    @property
    def duration(self) -> float:
        return self.arrival - self.t0

    @property
    def phases(self) -> tuple[Phase, ...]:
        """The turn and drive phases in time order, with their clock times."""
        if self._phases is None:
            phases = []
            t = self.t0
            for kind, span, start, end, dtheta in self.shape.steps:
                phases.append(Phase(kind, t, t + span, start, end, dtheta))
                t += span
            self._phases = tuple(phases)
            self._starts = [p.t_start for p in phases]
        return self._phases

    def pose_at(self, t: float) -> Pose2D:
        """The pose at time ``t``, clamped to ``[t0, arrival]``."""
        phases = self.phases
        if not phases or t <= self.t0:
            return self.start_pose
        if t >= self.arrival:
            return self.end_pose
        i = bisect.bisect_right(self._starts, t) - 1
        return phases[max(i, 0)].pose_at(t)

    def sample(self, times: Sequence[float]) -> list[tuple[float, float, float, float]]:
        """``(t, x, y, theta)`` for each of the non-decreasing ``times``: exactly ``pose_at``, without objects.

        The phase in use is unpacked into locals once, not read per sample (the run's trajectory, 14,400
        samples of a museum run, is computed here when its result files are written)."""
        out: list[tuple[float, float, float, float]] = []
        append = out.append
        phases = self.phases
        t0, arrival, starts, n = self.t0, self.arrival, self._starts, len(phases)
        first, last = self.start_pose, self.end_pose
        i = -1  # the phase unpacked below (none yet)
        turn = False
        ts = span = ax = ay = ath = dth = dx = dy = 0.0
        for t in times:
            if not phases or t <= t0:
                append((t, first.x, first.y, first.theta))
                continue
            if t >= arrival:
                append((t, last.x, last.y, last.theta))
                continue
            j = i if i >= 0 else 0
            while j + 1 < n and starts[j + 1] <= t:  # the last phase starting at or before t (bisect_right - 1)
                j += 1
            if j != i:
                i, ph = j, phases[j]
                a, turn, ts, dth = ph.start, ph.kind == "turn", ph.t_start, ph.dtheta
                span, ax, ay, ath = ph.t_end - ts, a.x, a.y, a.theta
                dx, dy = ph.end.x - ax, ph.end.y - ay
            if span <= 0.0:
                frac = 1.0
            else:  # min(max(x, 0.0), 1.0) written out: the same float for every x (-0.0 and NaN pass through)
                frac = (t - ts) / span
                if frac < 0.0:
                    frac = 0.0
                elif frac > 1.0:
                    frac = 1.0
            if turn:
                append((t, ax, ay, wrap_angle(ath + frac * dth)))
            else:
                append((t, ax + frac * dx, ay + frac * dy, ath))
        return out


#: ``-_INF < x < _INF`` is ``math.isfinite(x)`` without a call (the compiled build calls a module function slowly).
_INF: Final = math.inf


def _finite(value: float) -> bool:
    return -_INF < value < _INF


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not _finite(value) or value <= 0.0:
        raise KinematicsError(f"kinematics.py: {name} must be a finite number > 0, got {value!r}")
    return value


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not _finite(value):
        raise KinematicsError(f"kinematics.py: {name} must be finite, got {value!r}")
    return value


def plan_leg(
    start_pose: Pose2D,
    waypoints: Sequence[tuple[float, float, float]],
    t0: float,
    speed: float,
    turn_rate: float,
) -> Leg:
    """Plan turn-then-drive motion through ``waypoints``, starting at ``t0`` (:func:`leg_shape` placed in time).

    Raises:
        KinematicsError: bad input (see :func:`leg_shape`) or a non-finite ``t0``.
    """
    return Leg(leg_shape(start_pose, waypoints, speed, turn_rate), _check_finite("t0", t0))


def leg_shape(
    start_pose: Pose2D,
    waypoints: Sequence[tuple[float, float, float]],
    speed: float,
    turn_rate: float,
) -> LegShape:
    """The turn-then-drive motion through ``waypoints``, without clock times.

    Args:
        start_pose: where the robot is, and its heading, at the start.
        waypoints: ``(x, y, length)`` per waypoint, in order; ``length`` is the travel length from the
            previous waypoint (the start pose for the first), normally the graph edge length, >= 0.
            Typically the nodes of ``graph.path(u, v)`` after ``u``.
        speed: maximum forward speed (m/s), > 0.
        turn_rate: maximum turn rate (rad/s), > 0.

    Returns:
        The shape; at its end the robot faces along the last segment (no final turn).

    Raises:
        KinematicsError: a non-positive or non-finite speed or turn rate, or a negative or non-finite
            length or coordinate.
    """
    speed = _check_positive("speed", speed)
    turn_rate = _check_positive("turn_rate", turn_rate)
    pose = Pose2D(_check_finite("start_pose.x", start_pose.x), _check_finite("start_pose.y", start_pose.y),
                  wrap_angle(_check_finite("start_pose.theta", start_pose.theta)))
    first = pose
    steps: list[Step] = []
    turn_total = drive_total = 0.0
    for i, wp in enumerate(waypoints):
        x, y, length = (float(v) for v in wp)
        if not _finite(x) or not _finite(y):  # the message (a formatted name) only when it fails
            _check_finite(f"waypoints[{i}].x", x)
            _check_finite(f"waypoints[{i}].y", y)
        if not _finite(length) or length < 0.0:
            raise KinematicsError(f"kinematics.py: waypoints[{i}].length must be finite and >= 0, got {length!r}")
        dx, dy = x - pose.x, y - pose.y
        if math.hypot(dx, dy) > SAME_PLACE:
            dtheta = wrap_angle(math.atan2(dy, dx) - pose.theta)
            if dtheta != 0.0:
                turn = abs(dtheta) / turn_rate
                faced = Pose2D(pose.x, pose.y, wrap_angle(pose.theta + dtheta))
                steps.append(("turn", turn, pose, faced, dtheta))
                turn_total += turn
                pose = faced
        drive = length / speed
        moved = Pose2D(x, y, pose.theta)
        if drive > 0.0:
            steps.append(("drive", drive, pose, moved, 0.0))
            drive_total += drive
        pose = moved
    return LegShape(first, pose, tuple(steps), turn_total, drive_total)


def spin_leg(start_pose: Pose2D, t0: float, angle: float, turn_rate: float) -> Leg:
    """Turn in place by ``angle`` radians (signed, may exceed pi: a full look-around is 2 pi).

    Raises:
        KinematicsError: a non-positive turn rate or non-finite input.
    """
    return Leg(spin_shape(start_pose, angle, turn_rate), _check_finite("t0", t0))


def spin_shape(start_pose: Pose2D, angle: float, turn_rate: float) -> LegShape:
    """:func:`spin_leg`'s shape, without clock times (a dwelling robot repeats it).

    Raises:
        KinematicsError: a non-positive turn rate or non-finite input.
    """
    turn_rate = _check_positive("turn_rate", turn_rate)
    angle = _check_finite("angle", angle)
    if angle == 0.0:
        return LegShape(start_pose, start_pose, ())
    turn = abs(angle) / turn_rate
    end = Pose2D(start_pose.x, start_pose.y, wrap_angle(start_pose.theta + angle))
    return LegShape(start_pose, end, (("turn", turn, start_pose, end, angle),), turn, 0.0)
