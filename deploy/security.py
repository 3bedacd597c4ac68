"""Secure runs: one Zenoh login per process and router access control that lets each speak only for itself.

``trustpatrol run --secure`` (``Launch(secure=True)``) calls :func:`prepare`, which writes into a private
folder (mode 0700, removed after the run):

- ``usrpwd.txt``: the router's dictionary, one ``user:password`` line per process; the user is the
  process id (``r1``..``rN``, ``authority``), the password 24 random URL-safe characters
  (``secrets``), so a process without its file cannot log in at all;
- ``<id>.login``: that process's own ``user:password`` (mode 0600). The launcher names it in the
  child's ``$TRUSTPATROL_ZENOH_CREDENTIALS`` and :func:`common.runtime.bus.zenoh_config` logs in with it, so
  no password appears on a command line;
- ``router.json5``: the router's ``access_control`` (:func:`access_control`), loaded with
  ``python -m deploy.router --config router.json5 --usrpwd usrpwd.txt``.

The rules (default deny, enforced by the router on what it *receives* from each client) are derived from
the channel table (``common/wire/channels.py``) through ``common/wire/keys.py``, per process:

- put (and delete) only :func:`~trustpatrol.common.wire.keys.publications`: its own keys
  (``from/<id>/...``) of the channels its role publishes;
- subscribe only to :func:`~trustpatrol.common.wire.keys.subscriptions`: what the run's strategy makes it
  hear (without a policy, what any strategy would);
- query only the authority's queryables its role may ask (:func:`~trustpatrol.common.wire.keys.asks`);
  the authority alone declares and replies on them (:func:`~trustpatrol.common.wire.keys.served`);
- a robot may ask only its own join key (``keys.join(deployment, <id>)``), the authority alone serves them
  (``keys.join_all``); the deployment is the run id unless named;
- declare only its own liveliness token ``alive/<id>``; follow ``alive/*`` only if its role follows
  liveliness (the authority);
- what the router *sends* to a logged-in client inside the run (``egress``) is allowed: a client only
  gets what it subscribed to, and the declarations the router forwards keep publisher matching working.

An impostor holding r1's login is thus stopped at the router when it puts on r2's keys or the
authority's; inside r1's own prefix the receivers' sender check (``common/runtime/message_bus.py``: key
sender == message sender, else "sender mismatch") stops it from naming another sender.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trustpatrol.common.model.strategy import POLICIES, StrategyPolicy
from trustpatrol.common.wire import keys

__all__ = ["SecurityFiles", "access_control", "prepare"]

INGRESS_PUT = ["put", "delete"]
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


@dataclass(frozen=True)
class SecurityFiles:
    """Where :func:`prepare` wrote the run's security files."""

    folder: Path
    usrpwd: Path
    router_config: Path
    logins: dict[str, Path]

    def router_args(self) -> list[str]:
        """Arguments for ``python -m deploy.router``."""
        return ["--config", str(self.router_config), "--usrpwd", str(self.usrpwd)]


def _rule(rid: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs}


def _grants(run: str, user: str, policy: StrategyPolicy | None,
            deployment: str) -> dict[str, tuple[list[str], list[str]]]:
    """Rule suffix -> (messages, key expressions) of one process, each rule only if it grants something."""
    hearing = [policy] if policy is not None else list(POLICIES.values())
    subscribe = list(dict.fromkeys(k for p in hearing for k in keys.subscriptions(run, user, p)))
    grants = {
        "put": (INGRESS_PUT, keys.publications(run, user)),
        "subscribe": (["declare_subscriber"], subscribe),
        "query": (["query"], keys.asks(run, user) + ([keys.join(deployment, user)] if keys.asks(run, user) else [])),
        "serve": (["declare_queryable", "reply"],
                  keys.served(run, user) + ([keys.join_all(deployment)] if keys.served(run, user) else [])),
        "token": (["liveliness_token"], keys.tokens(run, user)),
        "liveliness": (["declare_liveliness_subscriber", "liveliness_query"], keys.followed(run, user)),
    }
    return {name: grant for name, grant in grants.items() if grant[1]}


def access_control(run: str, robots: Iterable[str], extra_robot_users: Iterable[str] = (),
                   policy: StrategyPolicy | None = None, observers: Iterable[str] = (),
                   deployment: str | None = None) -> dict[str, Any]:
    """The router's ``access_control`` section for one run (see the module docstring).

    Args:
        run: the run id.
        robots: the robot ids of the run.
        extra_robot_users: further robot-like logins (tests use them); each gets a robot's rights for its
            own id.
        policy: the run's strategy, which decides what robots subscribe to; None grants what any
            strategy would.
        observers: read-only logins (the live dashboard): they may subscribe to every key of the run and
            follow the liveliness tokens, and nothing else (no put, query, queryable or token).
        deployment: the deployment whose join keys the robots ask (default: the run id, as the launcher names it).
    """
    deployment = deployment or run
    rules = [_rule("egress_run", ALL_MESSAGES, ["egress"], [keys.run_all(run), keys.join_all(deployment)])]
    subjects, policies = [], []
    for user in [keys.AUTHORITY_ID, *robots, *extra_robot_users]:
        keys.validate_id(user, "user")
        own = []
        for name, (messages, key_exprs) in _grants(run, user, policy, deployment).items():
            own.append(f"{user}_{name}")
            rules.append(_rule(own[-1], messages, ["ingress"], key_exprs))
        subjects.append({"id": f"s_{user}", "usernames": [user]})
        policies.append({"id": f"p_{user}", "subjects": [f"s_{user}"], "rules": ["egress_run", *own]})
    for user in observers:
        keys.validate_id(user, "observer")
        own = [f"{user}_subscribe", f"{user}_liveliness"]
        rules.append(_rule(own[0], ["declare_subscriber"], ["ingress"], [keys.run_all(run)]))
        rules.append(_rule(own[1], ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                           [keys.alive_all(run)]))
        subjects.append({"id": f"s_{user}", "usernames": [user]})
        policies.append({"id": f"p_{user}", "subjects": [f"s_{user}"], "rules": ["egress_run", *own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def prepare(folder: Path, run: str, robots: Iterable[str], extra_robot_users: Iterable[str] = (),
            policy: StrategyPolicy | None = None, observers: Iterable[str] = ()) -> SecurityFiles:
    """Write the logins, the router's dictionary and its access control for ``run`` into ``folder``.

    ``policy`` is the run's strategy, ``observers`` the read-only logins (see :func:`access_control`).
    """
    robots = list(robots)
    observers = list(observers)
    extra = list(extra_robot_users)
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    logins: dict[str, Path] = {}
    lines = []
    for user in [keys.AUTHORITY_ID, *robots, *extra, *observers]:
        password = secrets.token_urlsafe(18)  # [A-Za-z0-9_-]: never a ':' or a newline
        lines.append(f"{user}:{password}")
        logins[user] = folder / f"{user}.login"
        _write_private(logins[user], f"{user}:{password}\n")
    usrpwd = folder / "usrpwd.txt"
    _write_private(usrpwd, "\n".join(lines) + "\n")
    router_config = folder / "router.json5"
    _write_private(router_config, json.dumps({"access_control": access_control(run, robots, extra, policy, observers)},
                                               indent=1))
    return SecurityFiles(folder, usrpwd, router_config, logins)
