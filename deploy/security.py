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

The rules (default deny, enforced by the router on what it *receives* from each client):

- robot ``rN`` may put only under :func:`common.wire.keys.sender_scope` ``(run, rN)`` and declare only
  the liveliness token ``alive/rN``; it may subscribe to the authority's broadcasts, to directed
  messages to itself and to every robot's visits (local monitor), and query ``authority/trust|assist``;
- the authority may put only under ``from/authority/**``, declare the queryables ``authority/*`` and
  reply on them, declare ``alive/authority`` and follow ``alive/*``; it subscribes to visits,
  observations, every task message and directed messages to itself;
- what the router *sends* to a logged-in client inside the run (``egress``) is allowed: a client only
  gets what it subscribed to, and the declarations the router forwards keep publisher matching working.

An impostor holding r1's login is thus stopped at the router when it puts on r2's keys or the
authority's; inside r1's own prefix the receivers' sender check (``common/msgbus.py``: key sender ==
message sender, else "sender mismatch") stops it from naming another sender.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def access_control(run: str, robots: Iterable[str], extra_robot_users: Iterable[str] = ()) -> dict[str, Any]:
    """The router's ``access_control`` section for one run (see the module docstring).

    ``extra_robot_users`` are further robot-like logins (tests use them); each gets a robot's rights
    for its own id.
    """
    prefix = keys.run_prefix(run)
    auth = keys.AUTHORITY_ID
    rules = [
        _rule("egress_run", ALL_MESSAGES, ["egress"], [keys.run_all(run)]),
        _rule("robot_subscribe", ["declare_subscriber"], ["ingress"],
              [f"{prefix}/from/{auth}/*", keys.all_from(run, "visit")]),
        _rule("robot_query", ["query"], ["ingress"], [keys.trust_query(run), keys.assist_claim(run)]),
        _rule("authority_put", INGRESS_PUT, ["ingress"], [keys.sender_scope(run, auth)]),
        _rule("authority_token", ["liveliness_token"], ["ingress"], [keys.alive(run, auth)]),
        _rule("authority_subscribe", ["declare_subscriber"], ["ingress"],
              [keys.all_from(run, "visit"), keys.all_from(run, "observation"), keys.all_direct(run, "task"),
               keys.to_me(run, auth, "ack"), keys.to_me(run, auth, "assist")]),
        _rule("authority_liveliness", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
              [keys.alive_all(run)]),
        _rule("authority_serve", ["declare_queryable", "reply"], ["ingress"], [f"{prefix}/{auth}/*"]),
    ]
    subjects = [{"id": "s_authority", "usernames": [auth]}]
    policies = [{"id": "p_authority", "subjects": ["s_authority"],
                 "rules": ["egress_run", "authority_put", "authority_token", "authority_subscribe",
                           "authority_liveliness", "authority_serve"]}]
    for rid in [*robots, *extra_robot_users]:
        keys.validate_id(rid, "robot id")
        rules += [
            _rule(f"{rid}_put", INGRESS_PUT, ["ingress"], [keys.sender_scope(run, rid)]),
            _rule(f"{rid}_token", ["liveliness_token"], ["ingress"], [keys.alive(run, rid)]),
            _rule(f"{rid}_to_me", ["declare_subscriber"], ["ingress"], [f"{prefix}/from/*/to/{rid}/*"]),
        ]
        subjects.append({"id": f"s_{rid}", "usernames": [rid]})
        policies.append({"id": f"p_{rid}", "subjects": [f"s_{rid}"],
                         "rules": ["egress_run", "robot_subscribe", "robot_query", f"{rid}_put", f"{rid}_token",
                                   f"{rid}_to_me"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def prepare(folder: Path, run: str, robots: Iterable[str], extra_robot_users: Iterable[str] = ()) -> SecurityFiles:
    """Write the logins, the router's dictionary and its access control for ``run`` into ``folder``."""
    robots = list(robots)
    extra = list(extra_robot_users)
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    logins: dict[str, Path] = {}
    lines = []
    for user in [keys.AUTHORITY_ID, *robots, *extra]:
        password = secrets.token_urlsafe(18)  # [A-Za-z0-9_-]: never a ':' or a newline
        lines.append(f"{user}:{password}")
        logins[user] = folder / f"{user}.login"
        _write_private(logins[user], f"{user}:{password}\n")
    usrpwd = folder / "usrpwd.txt"
    _write_private(usrpwd, "\n".join(lines) + "\n")
    router_config = folder / "router.json5"
    _write_private(router_config, json.dumps({"access_control": access_control(run, robots, extra)}, indent=1))
    return SecurityFiles(folder, usrpwd, router_config, logins)
