"""The one channel table: what travels where, who publishes it, who hears it, and how it is delivered (pure).

Everything else that routes messages is derived from :data:`CHANNELS`, :data:`ASKS` and
:data:`LIVELINESS`: the key expressions and their parsing (``keys.py``), the check that a message's type
fits its key (:func:`types_for_kind`, used by ``runtime/message_bus.py``), the validation of a core's
``Send`` and ``Ask`` (``contract.py``), the channel a retransmission goes on (``reliable.py``), who
receives what in the in-process driver (:func:`receivers`), what each process of the Zenoh driver
subscribes to (``keys.subscriptions``) and the router's access-control rules (``deploy/security.py``).

Audiences name who hears a channel: ``authority``; ``robots`` (every robot but the sender);
``local_monitors`` (every other robot, when the strategy runs local monitors); ``receiver`` (the
addressee of a directed message, which must be of a role in ``addressed_to``). A directed channel the
authority hears besides its receiver lists both (``task``: the authority mirrors every node move into
its owner table).

A reliable broadcast is resent to the one receiver whose acknowledgement is missing, on the directed
channel its ``resend`` names, never broadcast again: a late acknowledgement then costs one message to the
authority, not one to every local monitor. The resend carries the original message unchanged, so the
receiver treats it exactly as the original (and its de-duplication drops it if the original arrived).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final, Literal

from trustpatrol.common.model.strategy import StrategyPolicy
from trustpatrol.common.wire.messages import (
    Ack, AssistClaim, AssistGrant, Assignment, AssistingNeighbour, Heartbeat, JoinRequest, Message, Pose,
    ReassignTask, ReturnAllTasks, RunStart, TourTask, TrustAnswer, TrustObservation, TrustQuery, TrustReport,
    VisitReport, Welcome,
)

Role = Literal["authority", "robot"]
Audience = Literal["authority", "robots", "local_monitors", "receiver"]

AUTHORITY_ID: Final = "authority"


@dataclass(frozen=True, slots=True)
class Channel:
    """One channel of the table.

    Attributes:
        name: the channel's name; also the last chunk of its key expressions.
        types: the message types it carries (a message of another type on its key is malformed).
        directed: published to one named receiver (``from/<sender>/to/<receiver>/<name>``), else a
            broadcast (``from/<sender>/<name>``).
        reliable: the sender keeps it until ``acked_by`` acknowledges it, resending on a timeout.
        acked_by: who acknowledges a reliable message: ``authority`` or ``receiver``.
        publishers: the roles that may publish on it.
        audience: who hears it (see the module docstring).
        summary: one line for the docs.
        addressed_to: the roles a directed message may be addressed to (empty for a broadcast).
        resend: the directed channel a reliable broadcast's retransmissions go on ("" if none).
    """

    name: str
    types: tuple[type[Message], ...]
    directed: bool
    reliable: bool
    acked_by: Literal["authority", "receiver", ""]
    publishers: frozenset[Role]
    audience: tuple[Audience, ...]
    summary: str
    addressed_to: frozenset[Role] = frozenset()
    resend: str = ""


@dataclass(frozen=True, slots=True)
class AskTarget:
    """A request/response served by the authority.

    A ``run`` ask is a Zenoh queryable at ``<run>/authority/<name>``; a ``deployment`` ask one at
    ``@join/<deployment>/<asker>`` (keys.py): asked before the asker knows the run.
    """

    name: str
    request: type[Message]
    answer: type[Message]
    askers: frozenset[Role]
    summary: str
    scope: Literal["run", "deployment"] = "run"


@dataclass(frozen=True, slots=True)
class Liveliness:
    """Liveliness tokens: every participant of a role in ``declarers`` declares ``alive/<its id>``."""

    declarers: frozenset[Role]
    followers: frozenset[Role]
    summary: str


_ROBOT: frozenset[Role] = frozenset({"robot"})
_AUTHORITY: frozenset[Role] = frozenset({"authority"})
_ANY: frozenset[Role] = frozenset({"robot", "authority"})

CHANNELS: dict[str, Channel] = {c.name: c for c in (
    Channel("visit", (VisitReport,), directed=False, reliable=True, acked_by="authority", publishers=_ROBOT,
            audience=("authority", "local_monitors"), summary="a robot reached a node", resend="resend"),
    Channel("heartbeat", (Heartbeat,), directed=False, reliable=False, acked_by="", publishers=_ROBOT,
            audience=("authority", "local_monitors"),
            summary="an idle robot's watermark: no visit of it stamped earlier is still to come"),
    Channel("pose", (Pose,), directed=False, reliable=False, acked_by="", publishers=_ROBOT,
            audience=(), summary="a robot's pose samples (for observers; no core listens)"),
    Channel("observation", (TrustObservation,), directed=False, reliable=True, acked_by="authority",
            publishers=_ROBOT, audience=("authority",), summary="a local monitor's trust observations of one check",
            resend="resend"),
    Channel("resend", (VisitReport, TrustObservation), directed=True, reliable=True, acked_by="receiver",
            publishers=_ROBOT, audience=("receiver",), addressed_to=_AUTHORITY,
            summary="a reliable broadcast again, to the authority only, until it acknowledges it"),
    Channel("task", (ReassignTask, ReturnAllTasks, TourTask), directed=True, reliable=True, acked_by="receiver",
            publishers=_ANY, audience=("receiver", "authority"), addressed_to=_ROBOT,
            summary="a node moves to another robot, or a robot's whole route changes (a shared tour)"),
    Channel("assist", (AssistingNeighbour,), directed=True, reliable=True, acked_by="receiver",
            publishers=_ROBOT, audience=("receiver",), addressed_to=_AUTHORITY,
            summary="a robot tells the authority it assists"),
    Channel("ack", (Ack,), directed=True, reliable=False, acked_by="", publishers=_ANY,
            audience=("receiver",), addressed_to=_ANY, summary="acknowledges one reliable message"),
    Channel("assignment", (Assignment,), directed=False, reliable=False, acked_by="", publishers=_AUTHORITY,
            audience=("robots",), summary="the owner table, versioned, on every change and every period"),
    Channel("control", (RunStart,), directed=False, reliable=True, acked_by="receiver", publishers=_AUTHORITY,
            audience=("robots",), summary="the run start, resent until every robot acknowledged it"),
    Channel("trust_report", (TrustReport,), directed=False, reliable=False, acked_by="", publishers=_AUTHORITY,
            audience=(), summary="every robot's trust, the membership changes and node moves, each period (for observers)"),
)}

ASKS: dict[str, AskTarget] = {a.name: a for a in (
    AskTarget("trust", TrustQuery, TrustAnswer, _ROBOT, summary="a local monitor asks for its neighbours' trust"),
    AskTarget("assist", AssistClaim, AssistGrant, _ROBOT, summary="a robot claims the right to assist"),
    AskTarget("join", JoinRequest, Welcome, _ROBOT, scope="deployment",
              summary="a robot process starting (or restarting) gets its run, scenario, route and sequence base"),
)}

#: The asks under a run's prefix (the cores' ``Ask`` targets); the others are asked by the processes themselves.
RUN_ASKS = tuple(name for name, a in ASKS.items() if a.scope == "run")

LIVELINESS = Liveliness(declarers=_ANY, followers=_AUTHORITY,
                        summary="each process is alive while its token is; the authority follows them all")

BROADCAST = frozenset(name for name, c in CHANNELS.items() if not c.directed)
DIRECTED = frozenset(name for name, c in CHANNELS.items() if c.directed)


def channel(name: str) -> Channel:
    """The channel called ``name``.

    Raises:
        ValueError: no such channel.
    """
    try:
        return CHANNELS[name]
    except KeyError:
        raise ValueError(f"unknown channel {name!r} (expected one of {sorted(CHANNELS)})") from None


def types_for_kind(kind: str) -> tuple[type[Message], ...] | None:
    """The message types a key of ``kind`` may carry; None for a kind that is no channel (queryables, tokens)."""
    chan = CHANNELS.get(kind)
    return chan.types if chan is not None else None


def role_of(participant: str) -> Role:
    """``authority`` for the authority's id, ``robot`` for every other participant."""
    return "authority" if participant == AUTHORITY_ID else "robot"


def hears(participant: str, name: str, policy: StrategyPolicy, *, to: str | None = None) -> bool:
    """Whether ``participant`` hears a message on channel ``name`` addressed to ``to`` (directed channels).

    With ``to=None`` on a directed channel: whether it hears the channel whoever the message is addressed to.
    """
    chan = CHANNELS[name]
    if participant == to and "receiver" in chan.audience and role_of(participant) in chan.addressed_to:
        return True
    if participant == AUTHORITY_ID:
        return "authority" in chan.audience
    return "robots" in chan.audience or ("local_monitors" in chan.audience and policy.local_monitor)


def receivers(name: str, sender: str, to: str | None, robots: Iterable[str], policy: StrategyPolicy) -> list[str]:
    """Everyone who receives a message ``sender`` published on ``name`` (never the sender itself).

    The in-process driver delivers by this; the Zenoh shells subscribe by the same rules
    (``keys.subscriptions``), so both drivers run the cores on the same message flow.
    """
    first = [to] if to is not None and to != sender and hears(to, name, policy, to=to) else []
    rest = [p for p in (AUTHORITY_ID, *robots) if p not in (sender, to) and hears(p, name, policy, to=to)]
    return first + rest  # the receiver first: delivery order is part of the in-process driver's determinism


def markdown_table() -> str:
    """The channel table and the asks as Markdown rows, for ``docs/architecture.md``."""
    lines = ["| channel | carries | published by | heard by | directed to | reliable | what |",
             "|---|---|---|---|---|---|---|"]
    for chan in CHANNELS.values():
        reliable = f"acked by {chan.acked_by}" if chan.reliable else "no"
        if chan.resend:
            reliable += f", resent on {chan.resend}"
        lines.append(f"| {chan.name} | {', '.join(t.__name__ for t in chan.types)} | "
                     f"{', '.join(sorted(chan.publishers))} | {', '.join(chan.audience) or 'nobody'} | "
                     f"{', '.join(sorted(chan.addressed_to)) or '-'} | {reliable} | {chan.summary} |")
    for ask in ASKS.values():
        to = "authority" if ask.scope == "run" else "authority (a deployment's key, outside the runs)"
        lines.append(f"| ask {ask.name} | {ask.request.__name__} -> {ask.answer.__name__} | "
                     f"{', '.join(sorted(ask.askers))} | authority | {to} | answered | {ask.summary} |")
    return "\n".join(lines) + "\n"
