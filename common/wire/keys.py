"""Every Zenoh key expression of trustpatrol, built and parsed in one place (pure).

The scheme, under ``trustpatrol/@v1/<run_id>``:

- ``from/<sender>/<kind>``: broadcasts, kind in :data:`BROADCAST_KINDS` (the authority's ``control``
  and ``assignment`` live under ``from/authority/``);
- ``from/<sender>/to/<receiver>/<kind>``: directed messages, kind in :data:`DIRECT_KINDS`;
- ``authority/<kind>``: the authority's queryables, kind in :data:`QUERY_KINDS`;
- ``alive/<sender>``: liveliness tokens.

The kinds are the channel table's names (``channels.py``); so are the keys each participant may put on,
subscribe to, query, serve and declare (:func:`publications`, :func:`subscriptions`, :func:`asks`,
:func:`served`, :func:`tokens`, :func:`followed`), which the shells and the router's access control use.
Every publisher writes only under its own ``from/<sender>/`` prefix, so access control can allow a
robot its own keys and nothing else. The run id is in every key, so parallel runs never hear each other.
``@v1`` is a Zenoh *verbatim* chunk: ``*`` and ``**`` never match it, so a subscriber of a future ``@v2``
scheme cannot hear ``@v1`` traffic by accident (and vice versa).

Ids (run ids, sender and receiver ids) must be non-empty, must not contain ``/ * $ # ?`` (path
separator and Zenoh wildcard / selector characters) and must not start with ``@`` (a verbatim chunk
would not be matched by the ``*`` of the subscriber patterns).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

from trustpatrol.common.wire import channels

if TYPE_CHECKING:
    from trustpatrol.common.model.strategy import StrategyPolicy

PREFIX = "trustpatrol/@v1"
AUTHORITY_ID = channels.AUTHORITY_ID

#: Kinds published as ``from/<sender>/<kind>``: the table's broadcast channels.
BROADCAST_KINDS = channels.BROADCAST
#: Kinds published as ``from/<sender>/to/<receiver>/<kind>``: the table's directed channels.
DIRECT_KINDS = channels.DIRECTED
#: Queryables served by the authority, at ``authority/<kind>``: the table's asks.
QUERY_KINDS = frozenset(channels.ASKS)
#: The kind reported by :func:`parse` for a liveliness key.
ALIVE_KIND = "alive"

#: In place of a run id, builds the pattern of that key in every run (a run id never is ``*``): the access
#: control of a deployment (``trustpatrol secure init``) is written before any run id exists.
ANY_RUN = "*"

_FORBIDDEN = frozenset("/*$#?")
_PREFIX_PARTS = tuple(PREFIX.split("/"))


@dataclass(frozen=True, slots=True)
class KeyInfo:
    """What a concrete key says: run, sender, kind and (directed keys only) receiver.

    For the authority's queryable keys the sender is :data:`AUTHORITY_ID` (the replier) and the kind
    is ``"trust"`` or ``"assist"``; for liveliness keys the kind is :data:`ALIVE_KIND`.
    """

    run: str
    sender: str
    kind: str
    receiver: str | None = None


def validate_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is usable as one key chunk.

    Raises:
        ValueError: empty, not a str, contains one of ``/ * $ # ?`` or starts with ``@``.
    """
    if not isinstance(value, str) or not value:
        raise ValueError(f"common/keys.py: {what} must be a non-empty str, got {value!r}")
    bad = sorted(set(value) & _FORBIDDEN)
    if bad:
        raise ValueError(f"common/keys.py: {what} {value!r} contains forbidden character(s) {''.join(bad)!r}")
    if value.startswith("@"):
        raise ValueError(f"common/keys.py: {what} {value!r} must not start with '@'")
    return value


def _kind(kind: str, allowed: frozenset[str], what: str) -> str:
    if kind not in allowed:
        raise ValueError(f"common/keys.py: unknown {what} kind {kind!r} (expected one of {sorted(allowed)})")
    return kind


def run_prefix(run: str) -> str:
    """``trustpatrol/@v1/<run>``; :data:`ANY_RUN` gives the pattern of every run (``trustpatrol/@v1/*``)."""
    return f"{PREFIX}/{run if run == ANY_RUN else validate_id(run, 'run id')}"


def run_all(run: str) -> str:
    """Pattern matching every key of one run: ``trustpatrol/@v1/<run>/**``."""
    return f"{run_prefix(run)}/**"


def broadcast(run: str, sender: str, kind: str) -> str:
    """``.../from/<sender>/<kind>`` for kind in :data:`BROADCAST_KINDS`."""
    return f"{run_prefix(run)}/from/{validate_id(sender, 'sender')}/{_kind(kind, BROADCAST_KINDS, 'broadcast')}"


def visit(run: str, sender: str) -> str:
    """Visit reports of ``sender``."""
    return broadcast(run, sender, "visit")


def pose(run: str, sender: str) -> str:
    """Pose updates of ``sender``."""
    return broadcast(run, sender, "pose")


def observation(run: str, sender: str) -> str:
    """Neighbour observations published by ``sender``."""
    return broadcast(run, sender, "observation")


def control(run: str) -> str:
    """The run start, published by the authority."""
    return broadcast(run, AUTHORITY_ID, "control")


def assignment(run: str) -> str:
    """Task assignment broadcasts of the authority."""
    return broadcast(run, AUTHORITY_ID, "assignment")


def direct(run: str, sender: str, receiver: str, kind: str) -> str:
    """``.../from/<sender>/to/<receiver>/<kind>`` for kind in :data:`DIRECT_KINDS`."""
    return (
        f"{run_prefix(run)}/from/{validate_id(sender, 'sender')}/to/{validate_id(receiver, 'receiver')}"
        f"/{_kind(kind, DIRECT_KINDS, 'direct')}"
    )


def authority_query(run: str, kind: str) -> str:
    """``.../authority/<kind>``, the authority's queryable for kind in :data:`QUERY_KINDS`."""
    return f"{run_prefix(run)}/{AUTHORITY_ID}/{_kind(kind, QUERY_KINDS, 'query')}"


def trust_query(run: str) -> str:
    """The authority's trust queryable."""
    return authority_query(run, "trust")


def assist_claim(run: str) -> str:
    """The authority's assist-claim queryable."""
    return authority_query(run, "assist")


def alive(run: str, sender: str) -> str:
    """The liveliness token of ``sender``."""
    return f"{run_prefix(run)}/{ALIVE_KIND}/{validate_id(sender, 'sender')}"


def all_from(run: str, kind: str) -> str:
    """Subscriber pattern for one broadcast kind from every sender: ``.../from/*/<kind>``."""
    return f"{run_prefix(run)}/from/*/{_kind(kind, BROADCAST_KINDS, 'broadcast')}"


def to_me(run: str, receiver: str, kind: str) -> str:
    """Subscriber pattern for directed messages to ``receiver``: ``.../from/*/to/<receiver>/<kind>``."""
    return (
        f"{run_prefix(run)}/from/*/to/{validate_id(receiver, 'receiver')}/{_kind(kind, DIRECT_KINDS, 'direct')}"
    )


def all_direct(run: str, kind: str) -> str:
    """Subscriber pattern for one directed kind between any two parties: ``.../from/*/to/*/<kind>``."""
    return f"{run_prefix(run)}/from/*/to/*/{_kind(kind, DIRECT_KINDS, 'direct')}"


def alive_all(run: str) -> str:
    """Liveliness pattern for every participant of a run: ``.../alive/*``."""
    return f"{run_prefix(run)}/{ALIVE_KIND}/*"


@functools.lru_cache(maxsize=4096)  # a run has few distinct keys; every received message parses one
def parse(key: str) -> KeyInfo:
    """Parse a concrete key of the scheme.

    Raises:
        ValueError: the key is not a str, lies outside the scheme, names an unknown kind or carries
            an invalid id (including wildcards: only concrete keys parse).
    """
    if not isinstance(key, str):
        raise ValueError(f"common/keys.py: key must be a str, got {type(key).__name__}")
    parts = key.split("/")
    n = len(_PREFIX_PARTS)
    if tuple(parts[:n]) != _PREFIX_PARTS or len(parts) < n + 3:
        raise ValueError(f"common/keys.py: key {key!r} is outside the {PREFIX}/<run>/... scheme")
    try:
        run = validate_id(parts[n], "run id")
        rest = parts[n + 1 :]
        if rest[0] == "from" and len(rest) == 3:
            return KeyInfo(run, validate_id(rest[1], "sender"), _kind(rest[2], BROADCAST_KINDS, "broadcast"))
        if rest[0] == "from" and len(rest) == 5 and rest[2] == "to":
            return KeyInfo(
                run,
                validate_id(rest[1], "sender"),
                _kind(rest[4], DIRECT_KINDS, "direct"),
                validate_id(rest[3], "receiver"),
            )
        if rest[0] == AUTHORITY_ID and len(rest) == 2:
            return KeyInfo(run, AUTHORITY_ID, _kind(rest[1], QUERY_KINDS, "query"))
        if rest[0] == ALIVE_KIND and len(rest) == 2:
            return KeyInfo(run, validate_id(rest[1], "sender"), ALIVE_KIND)
    except ValueError as exc:
        raise ValueError(f"common/keys.py: key {key!r}: {str(exc).removeprefix('common/keys.py: ')}") from None
    raise ValueError(f"common/keys.py: key {key!r} has an unknown layout after the run id")


def subscriptions(run: str, me: str, policy: StrategyPolicy) -> list[str]:
    """The key expressions participant ``me`` subscribes to, derived from the channel table.

    A broadcast only the authority publishes is heard on the authority's own key (``from/authority/<name>``,
    which access control can grant exactly); any other broadcast on ``from/*/<name>``; a directed channel on
    ``from/*/to/<me>/<name>``, or on ``from/*/to/*/<name>`` when ``me`` hears it whoever it is addressed to.
    """
    out: list[str] = []
    for name, chan in channels.CHANNELS.items():
        if chan.directed:
            if channels.hears(me, name, policy):
                out.append(all_direct(run, name))
            elif channels.hears(me, name, policy, to=me):
                out.append(to_me(run, me, name))
        elif channels.hears(me, name, policy):
            out.append(broadcast(run, AUTHORITY_ID, name) if chan.publishers == {"authority"} else all_from(run, name))
    return out


def publications(run: str, me: str) -> list[str]:
    """The key expressions participant ``me`` may publish on: its own keys of the channels its role publishes.

    A directed channel addressed to the authority only is granted as ``from/<me>/to/authority/<name>``,
    any other as ``from/<me>/to/*/<name>``.
    """
    role = channels.role_of(validate_id(me, "sender"))
    out: list[str] = []
    for name, chan in channels.CHANNELS.items():
        if role not in chan.publishers:
            continue
        if not chan.directed:
            out.append(broadcast(run, me, name))
        else:
            receiver = AUTHORITY_ID if chan.addressed_to == {"authority"} else "*"
            out.append(f"{run_prefix(run)}/from/{me}/to/{receiver}/{name}")
    return out


def asks(run: str, me: str) -> list[str]:
    """The queryables participant ``me`` may query."""
    role = channels.role_of(me)
    return [authority_query(run, name) for name, ask in channels.ASKS.items() if role in ask.askers]


def served(run: str, me: str) -> list[str]:
    """The queryables participant ``me`` serves (the authority serves every ask)."""
    return [authority_query(run, name) for name in channels.ASKS] if me == AUTHORITY_ID else []


def tokens(run: str, me: str) -> list[str]:
    """The liveliness tokens participant ``me`` may declare: its own, if its role declares one."""
    return [alive(run, me)] if channels.role_of(me) in channels.LIVELINESS.declarers else []


def followed(run: str, me: str) -> list[str]:
    """The liveliness patterns participant ``me`` follows (subscribes to and queries)."""
    return [alive_all(run)] if channels.role_of(me) in channels.LIVELINESS.followers else []
