"""Router access control keyed on certificate names: each process may speak only for itself.

The router (``trustpatrol router --config router.json5``, written by ``trustpatrol secure init``,
``deploy/secure_init.py``) accepts only mutual-TLS links from certificates of the deployment's own CA
and applies :func:`access_control`, whose subjects are the certificates' common names
(``cert_common_names``): the process ids ``authority``, ``r1``..``rN`` and the read-only observers.

The rules (default deny, enforced by the router on what it *receives* from each client) are derived from
the channel table (``common/wire/channels.py``) through ``common/wire/keys.py``, per process:

- put (and delete) only :func:`~trustpatrol.common.wire.keys.publications`: its own keys
  (``from/<id>/...``) of the channels its role publishes;
- subscribe only to :func:`~trustpatrol.common.wire.keys.subscriptions`: what the run's strategy makes it
  hear (without a policy, what any strategy would);
- query only the authority's queryables its role may ask (:func:`~trustpatrol.common.wire.keys.asks`);
  the authority alone declares and replies on them (:func:`~trustpatrol.common.wire.keys.served`);
- declare only its own liveliness token ``alive/<id>``; follow ``alive/*`` only if its role follows
  liveliness (the authority);
- what the router *sends* to an authenticated client inside the run (``egress``) is allowed: a client
  only gets what it subscribed to, and the declarations the router forwards keep publisher matching
  working.

The rules name one run, or every run with ``run=keys.ANY_RUN`` (a deployment's files are written before
its first run id exists). A client holding r1's certificate is thus stopped at the router when it puts
on r2's keys or the authority's; inside r1's own prefix the receivers' sender check
(``common/runtime/message_bus.py``: key sender == message sender, else "sender mismatch") stops it from
naming another sender.

Why no Zenoh login (``usrpwd``) any more: a per-process certificate already names the process, the
router's access control keys on it, and TLS also encrypts the links; a password file on top would be a
second secret per host that adds nothing.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from trustpatrol.common.model.strategy import POLICIES, StrategyPolicy
from trustpatrol.common.wire import keys

__all__ = ["access_control"]

INGRESS_PUT = ["put", "delete"]
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def _rule(rid: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs}


def _grants(run: str, user: str, policy: StrategyPolicy | None) -> dict[str, tuple[list[str], list[str]]]:
    """Rule suffix -> (messages, key expressions) of one process, each rule only if it grants something."""
    hearing = [policy] if policy is not None else list(POLICIES.values())
    subscribe = list(dict.fromkeys(k for p in hearing for k in keys.subscriptions(run, user, p)))
    grants = {
        "put": (INGRESS_PUT, keys.publications(run, user)),
        "subscribe": (["declare_subscriber"], subscribe),
        "query": (["query"], keys.asks(run, user)),
        "serve": (["declare_queryable", "reply"], keys.served(run, user)),
        "token": (["liveliness_token"], keys.tokens(run, user)),
        "liveliness": (["declare_liveliness_subscriber", "liveliness_query"], keys.followed(run, user)),
    }
    return {name: grant for name, grant in grants.items() if grant[1]}


def access_control(run: str, robots: Iterable[str], extra_robot_users: Iterable[str] = (),
                   policy: StrategyPolicy | None = None, observers: Iterable[str] = ()) -> dict[str, Any]:
    """The router's ``access_control`` section (see the module docstring).

    Args:
        run: the run id, or :data:`~trustpatrol.common.wire.keys.ANY_RUN` for every run.
        robots: the robot ids of the run.
        extra_robot_users: further robot-like names (tests use them); each gets a robot's rights for its
            own id.
        policy: the run's strategy, which decides what robots subscribe to; None grants what any
            strategy would.
        observers: read-only names (the live dashboard): they may subscribe to every key of the run and
            follow the liveliness tokens, and nothing else (no put, query, queryable or token).
    """
    rules = [_rule("egress_run", ALL_MESSAGES, ["egress"], [keys.run_all(run)])]
    subjects, policies = [], []
    for user in [keys.AUTHORITY_ID, *robots, *extra_robot_users]:
        keys.validate_id(user, "user")
        own = []
        for name, (messages, key_exprs) in _grants(run, user, policy).items():
            own.append(f"{user}_{name}")
            rules.append(_rule(own[-1], messages, ["ingress"], key_exprs))
        subjects.append({"id": f"s_{user}", "cert_common_names": [user]})
        policies.append({"id": f"p_{user}", "subjects": [f"s_{user}"], "rules": ["egress_run", *own]})
    for user in observers:
        keys.validate_id(user, "observer")
        own = [f"{user}_subscribe", f"{user}_liveliness"]
        rules.append(_rule(own[0], ["declare_subscriber"], ["ingress"], [keys.run_all(run)]))
        rules.append(_rule(own[1], ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                           [keys.alive_all(run)]))
        subjects.append({"id": f"s_{user}", "cert_common_names": [user]})
        policies.append({"id": f"p_{user}", "subjects": [f"s_{user}"], "rules": ["egress_run", *own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
