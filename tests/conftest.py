"""Shared fixtures: free loopback ports and a real router process per test.

The router is ``python -m deploy.router`` in a subprocess. Readiness is its ``router ready`` line on
stdout, read with a deadline (never a sleep); stop is SIGINT, then SIGKILL after a timeout.
"""

from __future__ import annotations

import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
READY_TIMEOUT = 15.0
STOP_TIMEOUT = 5.0


def find_free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RouterProcess:
    """A running ``deploy.router`` subprocess."""

    endpoint: str
    proc: subprocess.Popen[str]
    stderr_path: Path
    lines: queue.Queue[str | None] = field(default_factory=queue.Queue)

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""

    def stop(self) -> int:
        """SIGINT, then SIGKILL after STOP_TIMEOUT; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT)
        return self.proc.returncode


def _pump(stream, lines: queue.Queue[str | None]) -> None:
    for line in stream:
        lines.put(line.rstrip("\n"))
    lines.put(None)


def start_router(port: int | None = None, *, attempts: int = 3) -> RouterProcess:
    """Start a router on ``tcp/127.0.0.1:<port>`` and return once it printed its ready line.

    With ``port=None`` a free port is picked, and picked again if the router could not bind it.
    """
    last_error = ""
    for _ in range(attempts if port is None else 1):
        p = find_free_port() if port is None else port
        endpoint = f"tcp/127.0.0.1:{p}"
        fd, err_name = tempfile.mkstemp(prefix="router-", suffix=".stderr")
        with os.fdopen(fd, "w") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "trustpatrol.deploy.router", "--listen", endpoint],
                cwd=REPO,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                bufsize=1,
            )
        router = RouterProcess(endpoint, proc, Path(err_name))
        threading.Thread(target=_pump, args=(proc.stdout, router.lines), daemon=True).start()
        deadline = time.monotonic() + READY_TIMEOUT
        while True:
            try:
                line = router.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                router.stop()
                raise RuntimeError(f"router on {endpoint} not ready after {READY_TIMEOUT} s:\n{router.stderr()}")
            if line is None:  # stdout closed: the router exited before it was ready
                router.proc.wait(STOP_TIMEOUT)
                last_error = f"router on {endpoint} exited {router.proc.returncode}:\n{router.stderr()}"
                break
            if line == f"router ready {endpoint}":
                return router
            router.stop()
            raise RuntimeError(f"unexpected router output {line!r}:\n{router.stderr()}")
    raise RuntimeError(last_error)


@pytest.fixture
def free_port() -> int:
    """A loopback TCP port that was free when the test started."""
    return find_free_port()


@pytest.fixture
def router_factory() -> Iterator[Callable[..., RouterProcess]]:
    """Start routers on demand (``router_factory(port=None)``); all are stopped at teardown."""
    started: list[RouterProcess] = []

    def start(port: int | None = None) -> RouterProcess:
        router = start_router(port)
        started.append(router)
        return router

    yield start
    for router in started:
        router.stop()
        router.stderr_path.unlink(missing_ok=True)


@pytest.fixture
def router(router_factory: Callable[..., RouterProcess]) -> str:
    """The endpoint (``tcp/127.0.0.1:<port>``) of a router started for this test."""
    return router_factory().endpoint
