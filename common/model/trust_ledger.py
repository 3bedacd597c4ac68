"""The trust authority's ledger: one beta-model record per robot, the trusted set and the Assistors (pure).

The records themselves (eq. 1-3, membership with hysteresis) are in ``trust.py``; the ledger keeps one per
robot, answers who is trusted, and keeps the Assistors set of paper Fig. 2 / Fig. 3 (an assisting robot
is not penalised for the longer refresh of its extra nodes).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Final

from trustpatrol.common.model.trust import (
    DEFAULT_DIMENSION, DEFAULT_OBSERVER, Transition, TrustError, TrustParams, TrustRecord, TrustSnapshot, UnknownRobotError,
)

logger = logging.getLogger(__name__)

_WHERE: Final = "common/model/trust_ledger.py"


class TrustLedger:
    """The trust authority's bookkeeping: one record per robot, the trusted/untrusted sets, the Assistors."""

    def __init__(self, robots: Iterable[str], params: TrustParams | None = None) -> None:
        """Create trusted records at the prior for every robot.

        Args:
            robots: Robot ids; kept in the given order for ``snapshots``.
            params: Trust parameters; defaults to ``TrustParams()``.

        Raises:
            TrustError: a robot id is empty, not a str, or repeated.
        """
        self.params = params if params is not None else TrustParams()
        self._records: dict[str, TrustRecord] = {}
        for robot in robots:
            if not isinstance(robot, str) or not robot:
                raise TrustError(f"{_WHERE}: robot id must be a non-empty str, got {robot!r}")
            if robot in self._records:
                raise TrustError(f"{_WHERE}: robot id {robot!r} is given twice")
            self._records[robot] = TrustRecord(robot, self.params)
        self._assisting: dict[str, set[str]] = {}
        #: how many observations the records took (a version of every record's evidence)
        self.taken = 0

    @property
    def robots(self) -> tuple[str, ...]:
        """All robot ids, in construction order."""
        return tuple(self._records)

    def _get(self, robot: str) -> TrustRecord:
        try:
            return self._records[robot]
        except (KeyError, TypeError):
            raise UnknownRobotError(
                f"{_WHERE}: unknown robot {robot!r} (known: {', '.join(self._records)})"
            ) from None

    def observe(
        self,
        robot: str,
        positive: bool,
        *,
        weight: float = 1.0,
        observer: str = DEFAULT_OBSERVER,
        dimension: str = DEFAULT_DIMENSION,
    ) -> Transition | None:
        """Record an observation of ``robot``.

        Returns:
            A ``Transition`` when the robot's membership changed, else None.

        Raises:
            UnknownRobotError: the robot is not in the ledger.
            TrustError: bad weight, dimension or observer.
        """
        record = self._get(robot)
        before = record.trusted
        record.observe(positive, weight=weight, observer=observer, dimension=dimension)
        self.taken += 1
        if record.trusted == before:
            return None
        snap = record.snapshot()
        state = "trusted" if snap.trusted else "untrusted"
        logger.info("%s became %s (tau=%.3f gamma=%.3f)", robot, state, snap.tau, snap.gamma)
        return Transition(robot=robot, to_trusted=snap.trusted, tau=snap.tau, gamma=snap.gamma)

    def trusted(self) -> frozenset[str]:
        """The trusted set T."""
        return frozenset(r for r, rec in self._records.items() if rec.trusted)

    def untrusted(self) -> frozenset[str]:
        """The untrusted set (Upsilon)."""
        return frozenset(r for r, rec in self._records.items() if not rec.trusted)

    def is_trusted(self, robot: str) -> bool:
        """Whether ``robot`` is in T. Raises UnknownRobotError for an unknown id."""
        return self._get(robot).trusted

    def tau(self, robot: str) -> float:
        """The trust value of ``robot`` (eq. 1). Raises UnknownRobotError for an unknown id."""
        record = self._records.get(robot) if type(robot) is str else None  # read per co-reporter of every observation
        return record.tau if record is not None else self._get(robot).tau

    def record(self, robot: str) -> TrustRecord:
        """The live record of ``robot``. Raises UnknownRobotError for an unknown id."""
        return self._get(robot)

    def snapshots(self) -> list[TrustSnapshot]:
        """Snapshots of every robot, in construction order."""
        return [rec.snapshot() for rec in self._records.values()]

    # --- Assistors (paper IV.D): an assisting robot is not penalised for its longer refresh ---

    def add_assistor(self, robot: str, assisted: str) -> None:
        """Note that ``robot`` assists ``assisted`` (idempotent); TrustError if they are the same."""
        self._get(robot)
        self._get(assisted)
        if robot == assisted:
            raise TrustError(f"{_WHERE}: robot {robot!r} cannot assist itself")
        self._assisting.setdefault(robot, set()).add(assisted)

    def remove_assistor(self, robot: str, assisted: str | None = None) -> None:
        """Stop ``robot`` assisting ``assisted``, or anyone when ``assisted`` is None (idempotent)."""
        self._get(robot)
        if assisted is not None:
            self._get(assisted)
        helped = self._assisting.get(robot)
        if helped is None:
            return
        if assisted is None:
            helped.clear()
        else:
            helped.discard(assisted)
        if not helped:
            del self._assisting[robot]

    def release_assisted(self, assisted: str) -> frozenset[str]:
        """End every robot's assistance of ``assisted`` (its tasks returned); returns those robots."""
        helpers = self.assisted_by(assisted)
        for robot in helpers:
            self.remove_assistor(robot, assisted)
        return helpers

    def assistors(self) -> frozenset[str]:
        """Robots currently assisting at least one other robot."""
        return frozenset(self._assisting)

    def is_assistor(self, robot: str) -> bool:
        """Whether ``robot`` assists anyone (``robot in assistors()`` without building the set)."""
        return robot in self._assisting

    def assisting(self, robot: str) -> frozenset[str]:
        """Whom ``robot`` assists."""
        self._get(robot)
        return frozenset(self._assisting.get(robot, ()))

    def assisted_by(self, robot: str) -> frozenset[str]:
        """Who assists ``robot``."""
        self._get(robot)
        if not self._assisting:  # nobody assists anyone: most of a run, and asked per trust entry
            return frozenset()
        return frozenset(r for r, helped in self._assisting.items() if robot in helped)
