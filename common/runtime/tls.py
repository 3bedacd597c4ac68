"""A client's side of mutual TLS: its certificate, key and CA, from the command line into a Zenoh config.

``trustpatrol secure init DIR`` writes one folder per process (``DIR/r3/``: ``ca.pem``, ``cert.pem``,
``key.pem``); a process is handed its folder with ``--tls DIR/r3`` or the three files with ``--cert``,
``--key`` and ``--ca``. Every client command (robot, authority, dashboard) calls :func:`add_tls_arguments`
on its parser and :func:`client_config` to open its session::

    parser = argparse.ArgumentParser(...)
    add_tls_arguments(parser)
    args = parser.parse_args()
    conf = client_config(args.router, tls_from_args(args))   # plain zenoh_config() when no TLS was given
    async with MessageBus.open(config=conf, name=...) as mbus: ...

With TLS the router endpoint must be a ``tls/HOST:PORT`` one, and HOST must be one of the names the router's
certificate lists (``secure init --router-host``): the client checks it.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path

import zenoh

from trustpatrol.common.runtime.zenoh_config import zenoh_config

__all__ = ["CA_FILE", "CERT_FILE", "KEY_FILE", "TlsFiles", "add_tls_arguments", "apply_tls", "client_config",
           "tls_from_args"]

#: The file names of a process's folder written by ``secure init``.
CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"


@dataclass(frozen=True)
class TlsFiles:
    """The three PEM files a process authenticates with: the deployment's CA, its certificate, its key."""

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def folder(cls, path: str | Path) -> TlsFiles:
        """The files of a process folder written by ``secure init`` (``ca.pem``, ``cert.pem``, ``key.pem``).

        Raises:
            ValueError: a file is missing or unreadable (the message names it).
        """
        folder = Path(path)
        return cls(folder / CA_FILE, folder / CERT_FILE, folder / KEY_FILE).checked()

    def checked(self) -> TlsFiles:
        """``self`` once every file is readable.

        Raises:
            ValueError: ``<file>: cannot read the TLS <role> (<reason>)``.
        """
        for role, path in (("CA certificate", self.ca), ("certificate", self.cert), ("private key", self.key)):
            if not path.is_file():
                raise ValueError(f"{path}: cannot read the TLS {role} (no such file)")
            if not os.access(path, os.R_OK):
                raise ValueError(f"{path}: cannot read the TLS {role} (permission denied)")
        return self


def add_tls_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--tls DIR`` and ``--cert FILE --key FILE --ca FILE`` (all three, instead of ``--tls``)."""
    group = parser.add_argument_group("mutual TLS (the files of 'trustpatrol secure init')")
    group.add_argument("--tls", metavar="DIR", help="this process's folder written by 'trustpatrol secure init' "
                       f"(holds {CA_FILE}, {CERT_FILE}, {KEY_FILE}); the router endpoint must then be tls/HOST:PORT")
    group.add_argument("--cert", metavar="FILE", help="this process's certificate (PEM), with --key and --ca")
    group.add_argument("--key", metavar="FILE", help="this process's private key (PEM)")
    group.add_argument("--ca", metavar="FILE", help="the deployment's CA certificate (PEM)")


def tls_from_args(args: argparse.Namespace) -> TlsFiles | None:
    """The TLS files the options of :func:`add_tls_arguments` name; None when none was given.

    Raises:
        ValueError: ``--tls`` together with a file option, an incomplete ``--cert/--key/--ca`` set, or a file
            that cannot be read.
    """
    files = {"--cert": args.cert, "--key": args.key, "--ca": args.ca}
    given = [name for name, value in files.items() if value]
    if args.tls:
        if given:
            raise ValueError(f"--tls: give either a folder or {'/'.join(files)}, not both ({', '.join(given)})")
        return TlsFiles.folder(args.tls)
    if not given:
        return None
    missing = [name for name, value in files.items() if not value]
    if missing:
        raise ValueError(f"{', '.join(given)} need {', '.join(missing)} too (or --tls DIR)")
    return TlsFiles(Path(args.ca), Path(args.cert), Path(args.key)).checked()


def apply_tls(conf: zenoh.Config, tls: TlsFiles) -> zenoh.Config:
    """Set a client's mutual TLS on ``conf`` (``transport/link/tls``) and return it."""
    section = {"root_ca_certificate": str(tls.ca), "connect_certificate": str(tls.cert),
               "connect_private_key": str(tls.key), "enable_mtls": True, "verify_name_on_connect": True}
    conf.insert_json5("transport/link/tls", json.dumps(section))
    return conf


def client_config(router: str, tls: TlsFiles | None = None, *, connect_timeout_ms: int = -1,
                  lease_ms: int | None = None) -> zenoh.Config:
    """The Zenoh config of a client of ``router``
    (:func:`~trustpatrol.common.runtime.zenoh_config.zenoh_config`), over mutual TLS when ``tls`` is given.

    Raises:
        ValueError: ``tls`` with a router endpoint that is not ``tls/...`` (the session would not use the
            certificate at all), or a plain ``tls/`` endpoint without ``tls``.
    """
    is_tls = router.startswith("tls/")
    if tls is not None and not is_tls:
        raise ValueError(f"--router {router}: with TLS files the router endpoint must be tls/HOST:PORT")
    if tls is None and is_tls:
        raise ValueError(f"--router {router}: a tls/ endpoint needs this process's certificate (--tls DIR)")
    conf = zenoh_config([router], connect_timeout_ms=connect_timeout_ms, lease_ms=lease_ms)
    return apply_tls(conf, tls) if tls is not None else conf
