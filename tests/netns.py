"""Hosts for tests: network namespaces on one bridge, with private addresses that exist inside them only.

:class:`Network` makes a *hub* namespace holding a bridge, and per host a namespace joined to the bridge by
a veth pair (``eth0`` inside the host, ``vN`` on the bridge) with the address ``<subnet>.N/24``
(10.77.0.0/24 by default). Nothing is added to the machine's own namespace: no address, no route, no
link, so the hosts' traffic never leaves the namespaces, and two networks made at once (parallel test
runs) cannot meet even with the same addresses. Each host's ``/etc/hosts`` (``/etc/netns/<ns>/hosts``,
which ``ip netns exec`` mounts over ``/etc/hosts``) names every host of the network, so tests dial real
host names such as ``base.local``.

    with Network() as net:                    # or the ``hosts`` fixture: skips where namespaces cannot be made
        base = net.add("base", "base.local")  # 10.77.0.1
        r1 = net.add("r1")                    # 10.77.0.2
        subprocess.run(r1.argv("ping", "-c1", "base.local"))
        r1.link(up=False)                     # cut r1 off (a partition), then link(up=True)

Everything is torn down on exit (namespaces take their veth ends along); a process still running in a
namespace keeps only that namespace's name alive, so callers stop their processes first.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import pytest

__all__ = ["Host", "Network", "network", "unavailable"]

ETC_NETNS = Path("/etc/netns")


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None: they can be tried)."""
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to create network namespaces and veth pairs"
    if shutil.which("ip") is None:
        return "no `ip` command (install iproute2; .ci/run does)"
    return None


def ip(*args: str) -> None:
    """Run ``ip ARGS``.

    Raises:
        RuntimeError: it failed (its stderr in the message).
    """
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=15)
    if proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {proc.stderr.strip()}")


@dataclass
class Host:
    """One namespace of a :class:`Network`."""

    name: str
    ns: str
    addr: str
    aliases: tuple[str, ...] = ()

    def argv(self, *command: str) -> list[str]:
        """``command`` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.ns, *command]

    def link(self, up: bool) -> None:
        """Bring this host's ``eth0`` down (cut off from every other host) or up again."""
        ip("-n", self.ns, "link", "set", "eth0", "up" if up else "down")


@dataclass
class Network:
    """Namespaces on one bridge (see the module docstring)."""

    subnet: str = "10.77.0"
    tag: str = field(default_factory=lambda: f"{os.getpid() % 100000}x{random.randrange(1000)}")
    hosts: dict[str, Host] = field(default_factory=dict)
    _hub: str | None = None

    def _make_hub(self) -> str:
        hub = f"tphub{self.tag}"
        ip("netns", "add", hub)
        self._hub = hub
        ip("-n", hub, "link", "set", "lo", "up")
        ip("-n", hub, "link", "add", "br0", "type", "bridge")
        ip("-n", hub, "link", "set", "br0", "up")
        return hub

    def add(self, name: str, *aliases: str) -> Host:
        """A new host ``name`` (also known as ``aliases``) with the next address of the subnet.

        Raises:
            RuntimeError: an ``ip`` command failed.
            ValueError: a name used twice or no address left.
        """
        if name in self.hosts:
            raise ValueError(f"host {name!r} exists already")
        index = len(self.hosts) + 1
        if index > 250:
            raise ValueError(f"no address left in {self.subnet}.0/24")
        hub = self._hub or self._make_hub()
        host = Host(name, f"tp{self.tag}-{name}", f"{self.subnet}.{index}", aliases)
        self.hosts[name] = host
        ip("netns", "add", host.ns)
        ip("-n", hub, "link", "add", f"v{index}", "type", "veth", "peer", "name", "eth0", "netns", host.ns)
        ip("-n", hub, "link", "set", f"v{index}", "master", "br0")
        ip("-n", hub, "link", "set", f"v{index}", "up")
        ip("-n", host.ns, "addr", "add", f"{host.addr}/24", "dev", "eth0")
        ip("-n", host.ns, "link", "set", "eth0", "up")
        ip("-n", host.ns, "link", "set", "lo", "up")
        self._write_hosts_files()
        return host

    def _write_hosts_files(self) -> None:
        lines = ["127.0.0.1 localhost"] + [f"{h.addr} {h.name} {' '.join(h.aliases)}".rstrip()
                                           for h in self.hosts.values()]
        for host in self.hosts.values():
            folder = ETC_NETNS / host.ns
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "hosts").write_text("\n".join(lines) + "\n")

    def delete(self) -> None:
        """Remove every namespace and hosts file of the network (idempotent)."""
        for host in self.hosts.values():
            subprocess.run(["ip", "netns", "del", host.ns], capture_output=True, timeout=15)
            shutil.rmtree(ETC_NETNS / host.ns, ignore_errors=True)
        if self._hub is not None:
            subprocess.run(["ip", "netns", "del", self._hub], capture_output=True, timeout=15)
        self.hosts.clear()
        self._hub = None

    def __enter__(self) -> Network:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.delete()


@pytest.fixture
def network() -> Iterator[Network]:
    """A :class:`Network` torn down after the test; the test skips, saying why, where none can be made."""
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    net = Network()
    try:
        net._make_hub()
    except RuntimeError as err:
        net.delete()
        pytest.skip(f"cannot make a network namespace here: {err}")
    try:
        yield net
    finally:
        net.delete()
