"""The launcher's child processes: start one, read what it prints, wait for its ready line, stop it.

A child runs in its own session (a signal to the launcher's terminal does not reach it, and its stdin is a
pipe whose end, the launcher's death, ends it: ``common/runtime/parent_pipe.py``), its stdout and
stderr merged into one pipe that a reader task drains: every line is kept in a short tail (named in the
error when the child dies), may set the events of :meth:`Child.seen`, and is echoed with the child's name in
front. A child is ready once it prints a line starting with ``ready `` (or ``router ready ``).
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from trustpatrol.common.runtime.parent_pipe import PARENT_PIPE_ENV
from trustpatrol.deploy.errors import LaunchError

log = logging.getLogger(__name__)

__all__ = ["Child", "free_port", "spawn", "stop", "wait_ready"]

#: The signals :func:`stop` sends in turn, each with how long (s) the child has to exit on it.
STOP_STEPS = ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
#: Lines of a child's output kept for the report of its death.
TAIL_LINES = 30


@dataclass
class Child:
    """One child process and what it printed."""

    name: str
    proc: Any  # asyncio.subprocess.Process, or a deploy.forked.ForkedProcess (the same interface)
    echo: bool
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    ready_line: str = ""
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=TAIL_LINES))
    reader: asyncio.Task[None] | None = None
    lines: dict[str, str] = field(default_factory=dict)  # prefix -> the line that set its event (seen)
    _awaited: list[tuple[str, asyncio.Event]] = field(default_factory=list)

    @classmethod
    def reading(cls, name: str, proc: Any, echo: bool) -> Child:
        """Child ``name`` of ``proc``, its output read from now on."""
        child = cls(name, proc, echo)
        child.reader = asyncio.create_task(child.read_output(), name=f"read {name}")
        return child

    @property
    def pid(self) -> int:
        return self.proc.pid

    def seen(self, prefix: str) -> asyncio.Event:
        """An event set once the child prints (or, among its last lines, printed) a line starting with ``prefix``;
        :attr:`lines` then holds that line under ``prefix``."""
        event = asyncio.Event()
        for line in self.tail:
            if line.startswith(prefix):
                self.lines[prefix] = line
                event.set()
        self._awaited.append((prefix, event))
        return event

    async def read_output(self) -> None:
        """Drain the child's output until it closes: keep the tail, set the awaited events, echo."""
        assert self.proc.stdout is not None
        async for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            self.tail.append(line)
            for prefix, event in self._awaited:
                if line.startswith(prefix) and not event.is_set():
                    self.lines[prefix] = line
                    event.set()
            if not self.ready.is_set() and (line.startswith("ready ") or line.startswith("router ready ")):
                self.ready_line = line
                self.ready.set()
            if self.echo:
                print(f"[{self.name}] {line}", flush=True)

    def describe_exit(self) -> str:
        """A report of the child's end: its name, pid, exit code and last lines."""
        tail = "\n".join(f"    {line}" for line in self.tail) or "    (no output)"
        return f"{self.name} (pid {self.pid}) exited with code {self.proc.returncode}; last output:\n{tail}"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picks it), for a child to listen on."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


async def spawn(name: str, argv: list[str], *, echo: bool, env: dict[str, str] | None = None) -> Child:
    """Start ``argv`` as child ``name`` in a session of its own (``env`` on top of ours) and start reading it.

    Its stdin is a pipe from the launcher that nobody writes: the child ends when it closes
    (``common/runtime/parent_pipe.py``), so a launcher killed outright leaves no child behind.
    """
    env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_PIPE_ENV: "1", **(env or {})}
    proc = await asyncio.create_subprocess_exec(
        *argv, stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT, env=env, start_new_session=True)
    return Child.reading(name, proc, echo)


async def wait_ready(children: list[Child], timeout: float) -> None:
    """Wait until every child printed its ready line; name the first that died or did not."""
    deadline = time.monotonic() + timeout
    for child in children:
        ready = asyncio.create_task(child.ready.wait())
        exited = asyncio.create_task(child.proc.wait())
        done, _ = await asyncio.wait({ready, exited}, timeout=max(0.0, deadline - time.monotonic()),
                                     return_when=asyncio.FIRST_COMPLETED)
        ready.cancel()
        exited.cancel()
        if child.ready.is_set():
            continue
        if child.proc.returncode is not None:
            await child.reader
            raise LaunchError(f"{child.describe_exit()}\n(before reporting ready)")
        raise LaunchError(f"{child.name} (pid {child.pid}) did not report ready within {timeout:.0f} s")


async def stop(child: Child) -> int | None:
    """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; returns the exit code."""
    for sig, grace in STOP_STEPS:
        if child.proc.returncode is not None:
            break
        try:
            child.proc.send_signal(sig)
        except ProcessLookupError:
            break
        try:
            await asyncio.wait_for(child.proc.wait(), grace)
        except TimeoutError:
            log.warning("%s did not stop on %s", child.name, sig.name)
    if child.reader is not None:
        try:
            await asyncio.wait_for(child.reader, 2.0)
        except TimeoutError:
            child.reader.cancel()
    return child.proc.returncode
