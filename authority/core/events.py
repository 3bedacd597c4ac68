"""What the authority core is told that is not a wire message, and the error it raises on a bad setup.

``RobotLost`` and ``RobotBack`` come from the driver's view of the robots' liveliness tokens; the driver
feeds them through ``AuthorityCore.on_message`` like any message, so the input log replays them in order.
They live in this leaf module so that the components reacting to them import no core.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["AuthorityError", "RobotBack", "RobotLost"]


@dataclass(frozen=True, slots=True)
class RobotLost:
    """Not a wire message: the shell saw ``robot``'s liveliness token disappear (fed via ``on_message``)."""

    robot: str


@dataclass(frozen=True, slots=True)
class RobotBack:
    """Not a wire message: the liveliness token of a robot declared failed came back (fed via ``on_message``)."""

    robot: str


class AuthorityError(ValueError):
    """A graph, partition or scenario the authority cannot work with."""
