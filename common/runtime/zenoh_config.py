"""The Zenoh session config of a process: its mode, its endpoints, no discovery, its link lease.

Every session of the package (robots, authority, dashboard, router, tests) is opened on a config built here;
a client's mutual TLS is set on top of it by ``common/runtime/tls.py``, a router's TLS and access control come
in its JSON5 config file (``trustpatrol secure init``).
"""

from __future__ import annotations

import json
import os

import zenoh

__all__ = ["LEASE_ENV", "zenoh_config"]

#: Environment variable with the link lease (ms) every session announces.
LEASE_ENV = "TRUSTPATROL_ZENOH_LEASE_MS"


def zenoh_config(
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    mode: str = "client",
    *,
    connect_timeout_ms: int = -1,
    lease_ms: int | None = None,
    config_file: str | None = None,
) -> zenoh.Config:
    """Build a session config with explicit endpoints and no discovery.

    Multicast scouting and gossip are off (nothing leaves the given endpoints, parallel runs never
    find each other), ``scouting/delay`` is 0 (else a router's open takes 500 ms). A client waits
    ``connect_timeout_ms`` for its router (-1: forever) and retries its connection quickly.

    Lease and config file (both optional; mutual TLS: ``common/runtime/tls.py``):

    - ``lease_ms`` is the link lease this session announces (``transport/link/tx/lease``; Zenoh's
      default is 10000 ms, keep-alive every lease/4); without it ``$TRUSTPATROL_ZENOH_LEASE_MS``.
    - ``config_file`` is a JSON5 Zenoh config (e.g. a router's TLS and ``access_control``, written by
      ``trustpatrol secure init``) the settings above are applied on top of.

    Raises:
        ValueError: unknown mode, a client without ``connect`` endpoints, or a bad lease.
    """
    if mode not in ("client", "peer", "router"):
        raise ValueError(f"common/runtime/zenoh_config.py: mode must be client, peer or router, got {mode!r}")
    if mode == "client" and not connect:
        raise ValueError("common/runtime/zenoh_config.py: a client session needs at least one connect endpoint")
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    conf.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen or [])))
    if connect:
        conf.insert_json5("connect/timeout_ms", json.dumps(int(connect_timeout_ms)))
        conf.insert_json5(
            "connect/retry", json.dumps({"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 2})
        )
    if lease_ms is None and os.environ.get(LEASE_ENV):
        try:
            lease_ms = int(os.environ[LEASE_ENV])
        except ValueError:
            raise ValueError(
                f"common/runtime/zenoh_config.py: ${LEASE_ENV} must be an int (ms), got {os.environ[LEASE_ENV]!r}"
            ) from None
    if lease_ms is not None:
        if lease_ms <= 0:
            raise ValueError(f"common/runtime/zenoh_config.py: lease_ms must be positive, got {lease_ms}")
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
    return conf
