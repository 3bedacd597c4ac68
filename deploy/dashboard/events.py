"""The event log's rows, the same in replay and live: ``[t, kind, robot, text]``.

Kinds: ``untrusted``, ``trusted`` (trusted again), ``moved`` (a node changed owner), ``assisting`` (a
neighbour took a node of an untrusted robot, local strategy), ``returned`` (nodes went back to their
owner), ``failed`` and ``back`` (a robot's process was lost and came back), ``run`` (start and end).
``robot`` is the robot the event is about (the one that lost or got back trust, or the node's old owner).
"""

from __future__ import annotations

from typing import Any

Event = list[Any]


def transition(t: float, robot: str, to_trusted: bool, tau: float, gamma: float) -> Event:
    """A trust transition of ``robot`` (into T, or out of it)."""
    if to_trusted:
        return [t, "trusted", robot, f"{robot} trusted again (tau {tau:.2f}, gamma {gamma:.2f})"]
    return [t, "untrusted", robot, f"{robot} became untrusted (tau {tau:.2f}, gamma {gamma:.2f})"]


def move(t: float, node: int, giver: str, taker: str, reason: str) -> Event:
    """Node ``node`` moved from ``giver`` to ``taker`` for ``reason`` (a ``reassignments.csv`` reason, or "")."""
    match reason:
        case "local":
            return [t, "assisting", giver, f"{taker} assists {giver}: takes node {node}"]
        case "return":
            return [t, "returned", giver, f"{giver} gives node {node} back to {taker}"]
        case "returned":
            return [t, "returned", taker, f"node {node} back to {taker} (from {giver})"]
        case "failed":
            return [t, "moved", giver, f"node {node} moved {giver} -> {taker} ({giver} failed; {taker} assists)"]
        case "untrusted":
            return [t, "moved", giver, f"node {node} moved {giver} -> {taker} (untrusted; {taker} assists)"]
        case "":
            return [t, "moved", giver, f"node {node} moved {giver} -> {taker}"]
        case _:
            return [t, "moved", giver, f"node {node} moved {giver} -> {taker} ({reason})"]


def failed(t: float, robot: str) -> Event:
    """``robot`` was found dead (its liveliness token vanished)."""
    return [t, "failed", robot, f"{robot} failed (process lost)"]


def back(t: float, robot: str) -> Event:
    """``robot``, declared failed, is alive again."""
    return [t, "back", robot, f"{robot} is back"]


def run(t: float, text: str) -> Event:
    """The run started or ended."""
    return [t, "run", "", text]
