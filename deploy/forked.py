"""The launcher's end of the warm parent (``deploy/forkserver.py``): start it, fork children from it.

:class:`ForkServer` starts ``python -m trustpatrol.deploy.forkserver`` on a socket pair and forks children
through it; each child comes back as a :class:`ForkedProcess`, which offers the part of
``asyncio.subprocess.Process`` the launcher uses (``pid``, ``returncode``, ``stdout``, ``wait()``,
``send_signal()``), so a forked child is handled like a spawned one. The child's exit code comes from the
server (its parent), its output through a pipe the launcher reads, and its parent-death pipe's write end
stays here (``common/runtime/parent_pipe.py``): when the launcher dies, the child's stdin closes.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
import subprocess
import sys
from collections import deque
from pathlib import Path
from typing import Any

from trustpatrol.common.runtime.parent_pipe import PARENT_PIPE_ENV
from trustpatrol.deploy.children import Child
from trustpatrol.deploy.errors import LaunchError
from trustpatrol.deploy.forkserver import MAX_PACKET

log = logging.getLogger(__name__)

__all__ = ["SPAWN_ENV", "ForkServer", "ForkedProcess", "prestart"]

#: The warm parent's BLAS libraries (numpy's, scipy's OpenBLAS) start no thread pool: a process with threads
#: cannot be forked safely (and the cores' arrays are far too small for threaded BLAS).
SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Set to "1": the launcher spawns every child (``python -m ...``) instead of forking them from a warm parent.
SPAWN_ENV = "TRUSTPATROL_SPAWN"
#: The warm parent :func:`prestart` started, not yet taken by a launch: its process and our socket end.
_EARLY: tuple[subprocess.Popen[bytes], socket.socket] | None = None
#: Wall seconds the warm parent may take to import and build the world before the launcher gives up on it.
WARM_TIMEOUT_S = 60.0


def _start_process(env: dict[str, str]) -> tuple[subprocess.Popen[bytes], socket.socket]:
    """Start a warm parent (``env`` on top of ours); it and our end of its socket pair."""
    mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    proc = subprocess.Popen(
        [sys.executable, "-m", "trustpatrol.deploy.forkserver", "--fd", str(theirs.fileno())],
        pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **SINGLE_THREADED, **env}, start_new_session=True)
    theirs.close()
    return proc, mine


def prestart() -> None:
    """Start the warm parent of this process's next launch now, so that it imports while the command does.

    The next :meth:`ForkServer.start` without extra environment takes it; one never taken exits when this
    process does (its socket closes). Nothing happens under :data:`SPAWN_ENV`.
    """
    global _EARLY
    if _EARLY is None and os.environ.get(SPAWN_ENV) != "1":
        _EARLY = _start_process({})


class ForkedProcess:
    """A child forked by the warm parent (the interface of ``asyncio.subprocess.Process`` the launcher uses)."""

    def __init__(self, pid: int, stdout: asyncio.StreamReader, death_pipe: int) -> None:
        self.pid = pid
        self.stdout = stdout
        self.returncode: int | None = None
        self._death_pipe = death_pipe
        self._ended = asyncio.Event()

    async def wait(self) -> int:
        """Wait until the child ended; its exit code (negative: the signal that killed it)."""
        await self._ended.wait()
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the child.

        Raises:
            ProcessLookupError: the child already ended.
        """
        if self.returncode is not None:
            raise ProcessLookupError(self.pid)
        os.kill(self.pid, sig)

    def ended(self, code: int) -> None:
        """The server reported the child's end with ``code``."""
        self.returncode = code
        os.close(self._death_pipe)
        self._ended.set()


class ForkServer:
    """A running warm parent (see the module docstring); :meth:`start` it, :meth:`fork` from it, :meth:`aclose` it."""

    def __init__(self, proc: subprocess.Popen[bytes], sock: socket.socket) -> None:
        self.proc = proc
        self._sock = sock
        self._pending: deque[tuple[asyncio.Future[ForkedProcess], int, int]] = deque()
        self._children: dict[int, ForkedProcess] = {}
        self._reader: asyncio.Task[None] | None = None
        self._output: deque[str] = deque(maxlen=20)
        self._echo: asyncio.Task[None] | None = None

    @classmethod
    async def start(cls, scenario: Path | None, env: dict[str, str]) -> ForkServer:
        """The warm parent (the one :func:`prestart` started, when ``env`` adds nothing; else a new one), once
        it has built ``scenario``'s world and can fork.

        Raises:
            LaunchError: it failed, or refused to fork (more than one thread), or did not get ready in time.
        """
        global _EARLY
        if _EARLY is not None and not env:
            (proc, mine), _EARLY = _EARLY, None
        else:
            proc, mine = _start_process(env)
        mine.setblocking(False)
        server = cls(proc, mine)
        server._echo = asyncio.create_task(server._keep_output(), name="forkserver output")
        try:
            mine.send(json.dumps({"scenario": None if scenario is None else str(scenario)}).encode())
            first = await asyncio.wait_for(asyncio.get_running_loop().sock_recv(mine, MAX_PACKET), WARM_TIMEOUT_S)
        except OSError as err:
            first = json.dumps({"error": f"gone ({err})"}).encode()
        except TimeoutError:
            await server.aclose()
            raise LaunchError(f"the warm parent did not get ready within {WARM_TIMEOUT_S:.0f} s") from None
        message = json.loads(first) if first else {"error": "exited: " + " | ".join(server._output)}
        if "ready" not in message:
            await server.aclose()
            raise LaunchError(f"the warm parent cannot fork: {message.get('error')}")
        server._reader = asyncio.create_task(server._read(), name="forkserver replies")
        return server

    async def fork(self, module: str, argv: list[str], env: dict[str, str]) -> ForkedProcess:
        """Fork ``python -m module argv`` (with ``env`` added) from the warm parent; the running child.

        Raises:
            LaunchError: the server refused or is gone.
        """
        loop = asyncio.get_running_loop()
        out_r, out_w = os.pipe()
        death_r, death_w = os.pipe()
        request = {"name": module, "module": module, "argv": argv, "env": {**env, PARENT_PIPE_ENV: "1"}}
        future: asyncio.Future[ForkedProcess] = loop.create_future()
        try:
            socket.send_fds(self._sock, [json.dumps(request).encode()], [out_w, death_r])
        except OSError as err:
            for fd in (out_r, out_w, death_r, death_w):
                os.close(fd)
            raise LaunchError(f"the warm parent is gone: {err}") from None
        os.close(out_w)
        os.close(death_r)
        self._pending.append((future, out_r, death_w))
        return await future

    async def child(self, name: str, module: str, argv: list[str], *, echo: bool, env: dict[str, str]) -> Child:
        """Fork child ``name`` (``python -m module argv``, ``env`` added) and start reading its output.

        Raises:
            LaunchError: the server refused or is gone.
        """
        return Child.reading(name, await self.fork(module, argv, env), echo)

    async def _read(self) -> None:
        """Handle the server's replies in order: forks (a new child) and exits."""
        loop = asyncio.get_running_loop()
        while True:
            data = await loop.sock_recv(self._sock, MAX_PACKET)
            if not data:
                break
            message: dict[str, Any] = json.loads(data)
            if "exit" in message:
                # the server replies to a fork before it can reap that child: the pid is known by now
                self._children.pop(message["exit"]).ended(message["code"])
                continue
            future, out_r, death_w = self._pending.popleft()
            if "error" in message:
                os.close(out_r)
                os.close(death_w)
                future.set_exception(LaunchError(f"the warm parent did not fork: {message['error']}"))
                continue
            reader = asyncio.StreamReader(limit=1 << 20)
            await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), os.fdopen(out_r, "rb", 0))
            child = ForkedProcess(message["pid"], reader, death_w)
            self._children[child.pid] = child
            future.set_result(child)
        gone = LaunchError("the warm parent exited: " + " | ".join(self._output))
        for future, out_r, death_w in self._pending:
            os.close(out_r)
            os.close(death_w)
            future.set_exception(gone)
        self._pending.clear()
        for child in self._children.values():  # orphaned: reaped by init; they stop on their own pipes
            log.warning("the warm parent exited before child %d; its exit code is unknown", child.pid)
            child.ended(-9)
        self._children.clear()

    async def _keep_output(self) -> None:
        assert self.proc.stdout is not None
        reader = asyncio.StreamReader()
        await asyncio.get_running_loop().connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader),
                                                           self.proc.stdout)
        async for raw in reader:
            line = raw.decode(errors="replace").rstrip("\n")
            self._output.append(line)
            log.warning("forkserver: %s", line)

    async def aclose(self) -> None:
        """Close the socket (the server exits) and wait for it; its children are the launcher's to stop first."""
        if self._reader is not None:
            self._reader.cancel()
        self._sock.close()
        try:
            await asyncio.to_thread(self.proc.wait, 5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            await asyncio.to_thread(self.proc.wait)
        if self._echo is not None:
            self._echo.cancel()
