"""``trustpatrol secure init``: a deployment's CA, one certificate per process, the router's config file.

:func:`init` writes into ``DIR`` (mode 0700) one folder per process, to be copied to the host that runs it:

- ``DIR/router/``: ``ca.pem``, ``cert.pem``, ``key.pem`` and ``router.json5``, the router's whole Zenoh
  configuration in the JSON5 format ``zenohd -c`` reads and ``trustpatrol router --config`` loads: router
  mode, the listen endpoint(s), scouting off, TLS links only (``transport/link/protocols``) with mutual TLS
  (``enable_mtls``; its CA, certificate and key inline as base64, so the file works from any folder), and
  the access control of ``deploy/security.py`` keyed on the certificates' common names;
- ``DIR/authority/``, ``DIR/r1/`` .. ``DIR/rN/`` and one per observer (``DIR/dashboard/``): ``ca.pem``,
  ``cert.pem``, ``key.pem``, what ``--tls DIR/NAME`` reads (``common/runtime/tls.py``);
- ``DIR/ca.pem``: the CA certificate alone (public).

Keys and ``router.json5`` (which holds the router's key) are mode 0600, folders 0700. The CA's private key
is never written (see ``deploy/certificates.py``). An existing non-empty ``DIR`` is refused unless
``force``; then the process folders of the earlier init are replaced.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import re
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trustpatrol.common.model.strategy import StrategyPolicy
from trustpatrol.common.runtime.tls import CA_FILE, CERT_FILE, KEY_FILE, TlsFiles
from trustpatrol.common.wire import keys
from trustpatrol.deploy.certificates import CertificateAuthority, Issued
from trustpatrol.deploy.security import access_control

__all__ = ["DEFAULT_LISTEN", "DEFAULT_ROUTER_HOSTS", "ROUTER", "Deployment", "SecureInitError", "existing", "init",
           "parse_robots", "router_config"]

log = logging.getLogger(__name__)

#: The router's folder and certificate name.
ROUTER = "router"
#: The router configuration's file name.
ROUTER_CONFIG = "router.json5"
DEFAULT_ROUTER_HOSTS = ("127.0.0.1", "localhost")
DEFAULT_LISTEN = ("tls/0.0.0.0:7447",)
#: Every file name ``init`` writes into a process folder: a folder holding only these is one of ours.
OWN_FILES = frozenset({CA_FILE, CERT_FILE, KEY_FILE, ROUTER_CONFIG})

_RANGE = re.compile(r"^(?P<prefix>[^\d.,]*)(?P<first>\d+)\.\.(?P=prefix)?(?P<last>\d+)$")


class SecureInitError(ValueError):
    """A bad ``secure init`` request: one line naming the option or folder and the problem."""


@dataclass(frozen=True)
class Deployment:
    """What :func:`init` wrote."""

    folder: Path
    router_config: Path
    #: Process name -> its folder (the router's included).
    processes: dict[str, Path]

    def tls(self, name: str) -> TlsFiles:
        """The TLS files of process ``name`` (what ``--tls`` reads)."""
        return TlsFiles.folder(self.processes[name])


def parse_robots(spec: str) -> list[str]:
    """The robot ids of ``--robots``: a range ``r1..r8``, a list ``r1,r2,r5``, or both ``r1..r4,r7``.

    Raises:
        SecureInitError: an empty list, a range that runs backwards, a bad or repeated id.
    """
    robots: list[str] = []
    for item in (part.strip() for part in spec.split(",")):
        match = _RANGE.match(item)
        if match:
            first, last = int(match["first"]), int(match["last"])
            if last < first:
                raise SecureInitError(f"--robots {spec!r}: the range {item!r} runs backwards")
            robots += [f"{match['prefix']}{i}" for i in range(first, last + 1)]
        elif item:
            robots.append(item)
    if not robots:
        raise SecureInitError(f"--robots {spec!r}: no robot id")
    for rid in robots:
        try:
            keys.validate_id(rid, "robot id")
        except ValueError as err:
            raise SecureInitError(f"--robots {spec!r}: {str(err).removeprefix('common/keys.py: ')}") from None
    repeated = sorted({r for r in robots if robots.count(r) > 1})
    if repeated:
        raise SecureInitError(f"--robots {spec!r}: repeated id(s) {', '.join(repeated)}")
    return robots


def _b64(pem: bytes) -> str:
    return base64.b64encode(pem).decode("ascii")


def router_config(listen: Sequence[str], ca_pem: bytes, router: Issued, acl: dict[str, Any]) -> dict[str, Any]:
    """The router's whole Zenoh configuration (see the module docstring)."""
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
        "transport": {"link": {
            "protocols": ["tls"],
            "tls": {"root_ca_certificate_base64": _b64(ca_pem), "listen_certificate_base64": _b64(router.cert_pem),
                    "listen_private_key_base64": _b64(router.key_pem), "enable_mtls": True,
                    "close_link_on_expiration": True},
        }},
        "access_control": acl,
    }


def _write(path: Path, data: bytes, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    path.chmod(mode)  # O_CREAT's mode does not apply to a file that was there already


def _private_dir(path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)
    path.chmod(0o700)


def _prepare_folder(folder: Path, force: bool) -> None:
    if folder.exists() and not folder.is_dir():
        raise SecureInitError(f"{folder}: exists and is not a folder")
    if folder.is_dir() and any(folder.iterdir()):
        if not force:
            raise SecureInitError(f"{folder}: exists and is not empty (--force replaces an earlier secure init)")
        for child in folder.iterdir():  # the process folders of the earlier init, and only those
            if child.is_dir() and {p.name for p in child.iterdir()} <= OWN_FILES:
                shutil.rmtree(child)
    _private_dir(folder)


def init(folder: Path, robots: Iterable[str], *, router_hosts: Sequence[str] = DEFAULT_ROUTER_HOSTS,
         listen: Sequence[str] = DEFAULT_LISTEN, observers: Iterable[str] = ("dashboard",),
         run: str = keys.ANY_RUN, policy: StrategyPolicy | None = None, days: int = 365,
         force: bool = False) -> Deployment:
    """Write a deployment's security files into ``folder`` (see the module docstring).

    Args:
        folder: the output folder; refused if it exists and is not empty, unless ``force``.
        robots: the robot ids.
        router_hosts: the names and addresses clients reach the router by (its certificate's SAN).
        listen: the router's listen endpoints (``tls/HOST:PORT``).
        observers: read-only processes (the live dashboard).
        run: the run the access control is for; every run by default.
        policy: the strategy whose subscriptions robots are allowed; None: any strategy's.
        days: validity of every certificate.
        force: replace an earlier init's files.

    Raises:
        SecureInitError: a bad argument or a folder that may not be written.
    """
    robots, observers = list(robots), list(observers)
    names = [keys.AUTHORITY_ID, *robots, *observers]
    clash = sorted({n for n in names if names.count(n) > 1 or n == ROUTER})
    if clash:
        raise SecureInitError(f"process name(s) used twice or reserved: {', '.join(clash)}")
    if not router_hosts:
        raise SecureInitError("--router-host: the router needs at least one host name or address")
    bad = [e for e in listen if not e.startswith("tls/")]
    if bad or not listen:
        raise SecureInitError(f"--listen {', '.join(bad) or '(none)'}: the router listens on tls/HOST:PORT only")
    try:
        ca = CertificateAuthority(f"trustpatrol CA {folder.resolve().name}", days=days)
        issued = {ROUTER: ca.issue(ROUTER, hosts=router_hosts, server=True),
                  **{name: ca.issue(name) for name in names}}
    except ValueError as err:
        raise SecureInitError(f"secure init: {err}") from None
    _prepare_folder(folder, force)
    _write(folder / CA_FILE, ca.cert_pem, 0o644)
    processes: dict[str, Path] = {}
    for name, cert in issued.items():
        processes[name] = folder / name
        _private_dir(processes[name])
        _write(processes[name] / CA_FILE, ca.cert_pem, 0o644)
        _write(processes[name] / CERT_FILE, cert.cert_pem, 0o644)
        _write(processes[name] / KEY_FILE, cert.key_pem, 0o600)
    acl = access_control(run, robots, policy=policy, observers=observers)
    config = router_config(listen, ca.cert_pem, issued[ROUTER], acl)
    router_file = processes[ROUTER] / ROUTER_CONFIG
    header = (f"// trustpatrol router configuration (zenohd -c {ROUTER_CONFIG}, or trustpatrol router --config "
              f"{ROUTER_CONFIG}).\n// Holds the router's private key: keep it mode 0600 on the router's host.\n")
    _write(router_file, (header + json.dumps(config, indent=1) + "\n").encode(), 0o600)
    log.debug("secure init: %s: CA, %d certificates, %s", folder, len(issued), router_file)
    return Deployment(folder, router_file, processes)


def existing(folder: Path) -> Deployment:
    """The :class:`Deployment` an earlier :func:`init` wrote into ``folder``: every sub-folder holding a
    certificate is a process (its router's ``router.json5`` need not be there on a client host).

    Raises:
        SecureInitError: ``folder`` holds no process folder.
    """
    processes = {p.name: p for p in sorted(folder.iterdir()) if (p / CERT_FILE).is_file()} if folder.is_dir() else {}
    if not processes:
        raise SecureInitError(f"{folder}: no process folder of 'trustpatrol secure init' in it")
    return Deployment(folder, folder / ROUTER / ROUTER_CONFIG, processes)
