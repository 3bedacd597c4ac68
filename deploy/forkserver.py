"""A warm parent for the launcher's children on one machine: imported once, forked per process.

Each robot and the authority cost about a second of CPU to import (zenoh, numpy, msgspec, the cores) before
they do anything; ten of them on two cores are most of a run's start-up. So the launcher starts this server
once (``python -m trustpatrol.deploy.forkserver --fd N``; ``trustpatrol run`` starts it first thing, so
that it imports while the command does): it imports what the authority and the robots import, builds the
run's world once told its scenario (the graph and its shortest paths between every pair of nodes, the
initial routes: module-level caches the children find filled), and then forks one child per request. Each child is still its own OS process in its own session, and opens its own Zenoh session after
the fork: the server never opens one, and it refuses to fork unless it has a single thread (Zenoh's
runtime threads are created with its first session; a fork copies only the calling thread, so a runtime
copied half-way would hang the child). It checks that by counting ``/proc/self/task``.

The protocol runs over a ``SOCK_SEQPACKET`` Unix socket pair (one message per packet, JSON):

* launcher to server, once: ``{"scenario": "OUT/scenario.json"}`` (or null: no world to build);
* server to launcher, once: ``{"ready": pid}``, or ``{"error": "..."}`` and exit (nothing could be forked);
* launcher to server: ``{"name": ..., "module": ..., "argv": [...], "env": {...}}`` with two descriptors
  attached (``SCM_RIGHTS``): the write end of the child's output pipe (its stdout and stderr) and the read
  end of its parent-death pipe (its stdin, ``common/runtime/parent_pipe.py``);
* server to launcher: ``{"name": ..., "pid": pid}`` (or ``{"name": ..., "error": "..."}``), and for every
  child that ends ``{"exit": pid, "code": code}`` (a negative code: killed by that signal, as
  ``subprocess`` reports it).

The child runs ``python -m MODULE ARGV`` in-process (``runpy``): the same entry points as a spawned child.
The server exits when the launcher's end of the socket closes (the launcher ended, however); its children
then end through their parent-death pipes.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import random
import runpy
import select
import signal
import socket
import sys
import traceback
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["ALL_PAIRS_LIMIT", "MAX_PACKET", "WARM_MODULES", "serve", "thread_count", "warm_imports", "warm_world"]

#: What the children import: the robot and authority processes (and what the authority imports during the run:
#: ``authority/process.py``'s RUN_TIME_IMPORTS).
WARM_MODULES = ("trustpatrol.agents.process", "trustpatrol.authority.process")
#: Largest graph (nodes) whose shortest paths between all pairs the warm parent works out before forking (the
#: 64-room grid's 256 nodes: 0.2 s); the children of a larger one search theirs as they need them.
ALL_PAIRS_LIMIT = 400
#: Largest message of the protocol, bytes.
MAX_PACKET = 1 << 20


def thread_count() -> int:
    """The OS threads of this process (Linux: ``/proc/self/task``)."""
    return len(os.listdir("/proc/self/task"))


def warm_imports() -> None:
    """Import the children's modules."""
    import importlib

    from trustpatrol.authority.process import RUN_TIME_IMPORTS

    for module in (*WARM_MODULES, *RUN_TIME_IMPORTS):
        importlib.import_module(module)


def warm_world(scenario_path: Path | None) -> None:
    """Fill the caches a child's start fills: the run's world, its routes and shortest paths.

    Raises:
        ValueError: the scenario does not load or build (the children would fail the same way).
    """
    if scenario_path is None:
        return
    from trustpatrol.common.model.world import build_world
    from trustpatrol.common.runtime.run_files import load_run_scenario

    graph = build_world(load_run_scenario(scenario_path)).graph  # kept by world.py's caches (museum, file)
    nodes = graph.nodes if len(graph.nodes) <= ALL_PAIRS_LIMIT else []
    for u in nodes:  # every shortest path, once, shared by every child
        for v in nodes:
            graph.distance(u, v)


def _send(sock: socket.socket, message: dict[str, Any]) -> None:
    sock.send(json.dumps(message).encode())


def _run_child(request: dict[str, Any], out_fd: int, pipe_fd: int, keep: set[int]) -> None:
    """In the forked child: take the descriptors, run ``python -m MODULE ARGV``, exit with its code."""
    code = 1
    try:
        os.setsid()
        os.dup2(pipe_fd, 0)
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        for fd in {out_fd, pipe_fd, *keep} - {0, 1, 2}:
            os.close(fd)
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        os.environ.update(request.get("env", {}))
        logging.root.handlers.clear()  # the child configures its own logging, as a fresh interpreter would
        random.seed()  # not the server's state: every child draws its own
        gc.freeze()  # the server's objects: never collected, never copied by a collection's writes
        module = request["module"]
        sys.argv = [module, *request["argv"]]
        loaded = sys.modules.get(module)
        if loaded is not None and not hasattr(loaded, "__path__") and callable(getattr(loaded, "main", None)):
            code = loaded.main()  # an imported module: its main, not a second copy as __main__
        else:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
            code = 0
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        if not isinstance(done.code, (int, type(None))):
            print(done.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 - whatever happened, the child reports it and exits
        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _reap(sock: socket.socket, children: set[int]) -> None:
    """Report every ended child."""
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        children.discard(pid)
        _send(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def serve(sock: socket.socket) -> int:
    """Import, take the run's scenario, build its world, then fork a child per request on ``sock`` until the
    launcher closes it; the exit code."""
    warm_imports()
    data = sock.recv(MAX_PACKET)
    if not data:
        return 0  # the launcher went away before its launch (e.g. a scenario it refused)
    try:
        scenario = json.loads(data).get("scenario")
        warm_world(Path(scenario) if scenario else None)
    except ValueError as err:
        _send(sock, {"error": str(err)})
        return 2
    if thread_count() != 1:
        _send(sock, {"error": f"the warm parent has {thread_count()} threads; forking it is not safe"})
        return 2
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # wakes the select through the wakeup fd
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the launcher stops the children, then closes the socket
    _send(sock, {"ready": os.getpid()})
    children: set[int] = set()
    while True:
        readable, _, _ = select.select([sock, wake_r], [], [])
        if wake_r in readable:
            os.read(wake_r, 4096)
            _reap(sock, children)
        if sock not in readable:
            continue
        data, fds, _, _ = socket.recv_fds(sock, MAX_PACKET, 2)
        if not data:
            return 0  # the launcher is gone
        request = json.loads(data)
        if len(fds) != 2 or thread_count() != 1:
            for fd in fds:
                os.close(fd)
            _send(sock, {"name": request.get("name"), "error": "bad request" if len(fds) != 2 else
                         f"{thread_count()} threads: forking is not safe"})
            continue
        out_fd, pipe_fd = fds
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _run_child(request, out_fd, pipe_fd, {sock.fileno(), wake_r, wake_w})
        os.close(out_fd)
        os.close(pipe_fd)
        children.add(pid)
        _send(sock, {"name": request["name"], "pid": pid})


def main(argv: list[str] | None = None) -> int:
    """``python -m trustpatrol.deploy.forkserver --fd N``; its exit code."""
    parser = argparse.ArgumentParser(prog="python -m trustpatrol.deploy.forkserver", description=__doc__.splitlines()[0])
    parser.add_argument("--fd", type=int, required=True, help="the server's end of the launcher's socket pair")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s forkserver %(name)s: %(message)s")
    sock = socket.socket(fileno=args.fd)
    try:
        return serve(sock)
    finally:
        sock.close()


if __name__ == "__main__":
    sys.exit(main())
