"""Injected message loss: a seeded, per-process drop decision for published messages (pure).

TCP between Zenoh nodes is reliable per hop, so the acknowledgement scheme is only exercised when loss
is injected. :class:`LossModel` decides, for every message a process is about to publish, whether it is
dropped instead: with probability ``loss_ack`` for an :class:`~common.wire.messages.Ack` and ``loss_data`` for
every other message (visit reports, poses, observations, task messages, assignments, RunStart, ...).

* Deterministic per process: the generator is seeded from the scenario seed and the process id
  (``random.Random("<seed>:<process>")``, a stable string seed, independent of ``PYTHONHASHSEED``), so a
  run with the same seed drops the same n-th message of each process.
* Applies to publications (pub/sub) only, never to queries and their replies (trust queries and assist
  claims): a lost query is already a failed ask that the robot retries at its next period.
* A dropped broadcast is lost for every receiver at once (the drop happens before publishing).
"""

from __future__ import annotations

import logging
import math
import random
from dataclasses import dataclass, field
from typing import Any

from trustpatrol.common.wire.messages import Ack

log = logging.getLogger(__name__)

__all__ = ["LossError", "LossModel"]

_WHERE = "common/loss.py"


class LossError(ValueError):
    """A drop probability outside [0, 1)."""


def _probability(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise LossError(f"{_WHERE}: {name} must be a probability in [0, 1), got {value!r}")
    return value


@dataclass
class LossModel:
    """Drops published messages at random: ``loss_data`` for data, ``loss_ack`` for acknowledgements."""

    loss_data: float = 0.0
    loss_ack: float = 0.0
    seed: int = 0
    process: str = ""
    dropped_data: int = 0
    dropped_ack: int = 0
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.loss_data = _probability("loss_data", self.loss_data)
        self.loss_ack = _probability("loss_ack", self.loss_ack)
        self._rng = random.Random(f"{int(self.seed)}:{self.process}")

    @classmethod
    def for_process(cls, scenario: Any, process: str) -> LossModel | None:
        """The loss model of ``process`` in ``scenario`` (its ``[network]`` section); None without loss."""
        net = scenario.network
        if net.loss_data <= 0.0 and net.loss_ack <= 0.0:
            return None
        return cls(net.loss_data, net.loss_ack, seed=scenario.seed, process=process)

    @property
    def active(self) -> bool:
        return self.loss_data > 0.0 or self.loss_ack > 0.0

    @property
    def dropped(self) -> int:
        """Messages dropped so far (data and acknowledgements)."""
        return self.dropped_data + self.dropped_ack

    def drop(self, msg: Any) -> bool:
        """True if ``msg`` is to be dropped instead of published (and counts it).

        One random draw per message, whether or not its probability is 0, so the decisions for one kind
        do not shift when the other kind's probability changes.
        """
        is_ack = isinstance(msg, Ack)
        p = self.loss_ack if is_ack else self.loss_data
        if self._rng.random() >= p:
            return False
        if is_ack:
            self.dropped_ack += 1
        else:
            self.dropped_data += 1
        return True
