"""Which robots are alive, from their liveliness tokens; tells a dead robot from a router restart (pure).

The authority's shell feeds :class:`Liveliness` the token events it follows (a robot's token appeared
or disappeared) and timer calls when :meth:`Liveliness.next_deadline` has come; it returns the core
inputs ``RobotLost`` / ``RobotBack`` to feed, in order, to ``AuthorityCore.on_message``. Its ``now`` is
in **wall seconds** (the shell's monotonic clock), not sim time: its windows measure the network (how
long Zenoh takes to drop or redeclare tokens), which does not scale with the run's time scale.

Rules:

* A token that disappears is confirmed ``lost_window`` s later: if by then *every* robot's token is gone,
  it is the authority's link to the router that broke (a router restart drops all tokens at once), not
  the robots; those robots are only suspects, and a suspect whose token is not back ``grace`` s after
  the tokens start coming back (the first token to reappear) is reported lost. Otherwise each robot
  still missing is reported lost.
* A robot reported lost whose token comes back is reported back (``RobotBack``).
* Only while armed (:meth:`arm`, from the run's announcement to its end) are robots reported; before and
  after it the component only tracks who is alive (at the end of a run the robots leave on purpose).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

from trustpatrol.authority.core.events import RobotBack, RobotLost

logger = logging.getLogger(__name__)

__all__ = ["LOST_WINDOW_S", "Liveliness"]

#: Wall seconds between a token's disappearance and the check whether its robot (or the router) is gone.
LOST_WINDOW_S = 0.05


class Liveliness:
    """The authority's view of the robots' liveliness tokens (see the module docstring).

    Args:
        robots: the team; tokens of other participants are ignored.
        grace: wall seconds a suspect (its token vanished with all the others) has to come back once the
            tokens return, before it is reported lost.
        lost_window: wall seconds from a token's disappearance to its check.
    """

    def __init__(self, robots: Iterable[str], *, grace: float = 3.0, lost_window: float = LOST_WINDOW_S) -> None:
        self.robots = frozenset(robots)
        self.grace = grace
        self.lost_window = lost_window
        self.armed = False
        self._alive: set[str] = set()
        self._reported: set[str] = set()  # reported lost and not back
        self._gone: set[str] = set()  # disappeared since the pending check was set
        self._suspects: set[str] = set()
        self._confirm_at: float | None = None
        self._suspect_checks: list[float] = []

    # -- state -----------------------------------------------------------------------------------
    @property
    def alive(self) -> frozenset[str]:
        """The robots whose token is present."""
        return frozenset(self._alive)

    def everyone_alive(self) -> bool:
        """Whether every robot's token is present."""
        return self._alive >= self.robots

    def next_deadline(self) -> float | None:
        """The wall time of the next check (None: none pending)."""
        times = [*self._suspect_checks, *([self._confirm_at] if self._confirm_at is not None else [])]
        return min(times, default=None)

    # -- phases ----------------------------------------------------------------------------------
    def arm(self) -> None:
        """From now on report robots lost and back (the run was announced)."""
        self.armed = True

    def disarm(self) -> None:
        """Stop reporting (the run is over: robots leave on purpose); pending checks then report nothing."""
        self.armed = False

    def resume(self, failed: Iterable[str]) -> list[RobotLost]:
        """Arm a resumed authority: robots already ``failed`` stay reported; a robot of the rest whose token
        is missing now died while the authority was away and is reported lost."""
        failed = set(failed)
        self._reported |= failed
        out = [self._report(rid) for rid in sorted(self.robots - failed - self._alive)]
        self.arm()
        return out

    # -- inputs ----------------------------------------------------------------------------------
    def on_token(self, robot: str, alive: bool, now: float) -> list[RobotLost | RobotBack]:
        """``robot``'s token appeared (``alive``) or disappeared at wall time ``now``."""
        if robot not in self.robots:
            return []
        was_alive = robot in self._alive
        if alive:
            self._alive.add(robot)
        else:
            self._alive.discard(robot)
        if not self.armed:
            return []
        if was_alive and not alive:
            if not self._gone:
                self._confirm_at = now + self.lost_window
            self._gone.add(robot)
        elif alive and self._suspects and len(self._alive) == 1:  # the link is back
            self._suspect_checks.append(now + self.grace)
        if alive and robot in self._reported:
            self._reported.discard(robot)
            return [RobotBack(robot)]
        return []

    def on_timer(self, now: float) -> list[RobotLost]:
        """Run the checks due at wall time ``now``, earliest first."""
        out: list[RobotLost] = []
        while (at := self.next_deadline()) is not None and at <= now:
            if self._confirm_at == at:
                self._confirm_at = None
                out += self._confirm()
            else:
                self._suspect_checks.remove(at)
                out += self._confirm_suspects()
        return out

    # -- checks ----------------------------------------------------------------------------------
    def _confirm(self) -> list[RobotLost]:
        missing, self._gone = self._gone - self._alive, set()
        if not missing or not self.armed:
            return []
        if not self._alive:  # every token vanished together: the router, not the robots
            logger.warning("every robot token vanished at once (%s): waiting for the router", sorted(missing))
            self._suspects |= missing
            return []
        return [self._report(rid) for rid in sorted(missing)]

    def _confirm_suspects(self) -> list[RobotLost]:
        missing, self._suspects = self._suspects - self._alive, set()
        if not self.armed:
            return []
        return [self._report(rid) for rid in sorted(missing)]

    def _report(self, robot: str) -> RobotLost:
        self._reported.add(robot)
        return RobotLost(robot)
