"""The launcher: router, authority and one OS process per robot, docker-compose style on one machine.

It starts the router (unless an endpoint is given), the authority and the robots, waits for each to print
its ready line, lets the run play out (the processes end themselves after the sim duration), stops
whatever is left (SIGINT, then SIGTERM, then SIGKILL), and merges the per-process files into
``summary.json``; a run that did not keep its time scale (``faithful: false``, see ``deploy/summary.py``)
is logged as one warning line, unless the caller reports it itself (``warn=False``). Every child's output
is echoed with its name in front; a child that dies is reported by name with its exit code and the tail
of its output.

:func:`execute_run` is the one entry point for a run with either driver (the CLI, the experiment sweep
and the API call it): ``zenoh`` launches the processes, ``inprocess`` runs the cores in virtual time.
"""

from __future__ import annotations

import asyncio
import logging
import os
import shutil
import signal
import socket
import sys
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.common.model.world import robot_ids
from trustpatrol.deploy import provenance, summary
from trustpatrol.deploy.errors import LaunchError

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 60.0
#: Child name and Zenoh login of the live dashboard (a read-only observer).
DASHBOARD_ID = "dashboard"
STOP_STEPS = ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
TAIL_LINES = 30

Driver = Literal["zenoh", "inprocess"]
#: The drivers a run can use (the command line's ``--driver`` choices).
DRIVERS: tuple[Driver, ...] = ("zenoh", "inprocess")


@dataclass
class Child:
    """One child process and what it printed."""

    name: str
    proc: asyncio.subprocess.Process
    echo: bool
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    ready_line: str = ""
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=TAIL_LINES))
    reader: asyncio.Task[None] | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    async def read_output(self) -> None:
        assert self.proc.stdout is not None
        async for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            self.tail.append(line)
            if not self.ready.is_set() and (line.startswith("ready ") or line.startswith("router ready ")):
                self.ready_line = line
                self.ready.set()
            if self.echo:
                print(f"[{self.name}] {line}", flush=True)

    def describe_exit(self) -> str:
        tail = "\n".join(f"    {line}" for line in self.tail) or "    (no output)"
        return f"{self.name} (pid {self.pid}) exited with code {self.proc.returncode}; last output:\n{tail}"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


async def spawn(name: str, argv: list[str], *, echo: bool, env: dict[str, str] | None = None) -> Child:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = await asyncio.create_subprocess_exec(
        *argv, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT, env=env, start_new_session=True)
    child = Child(name, proc, echo)
    child.reader = asyncio.create_task(child.read_output(), name=f"read {name}")
    return child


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


@dataclass
class Launch:
    """One multi-process run."""

    scenario: Scenario
    out: Path
    router: str | None = None
    echo: bool = True
    run_id: str = field(default_factory=lambda: f"run-{uuid.uuid4().hex[:10]}")
    children: dict[str, Child] = field(default_factory=dict)
    #: Mutual TLS and router access control by certificate name (deploy/secure_init.py): a throw-away
    #: ``secure init`` in the run folder (``out/secure/``, removed after the run) for the embedded router.
    secure: bool = False
    #: An existing ``secure init`` folder instead (kept): for an external router (``router``, a ``tls/``
    #: endpoint naming one of its ``--router-host``s) started on its ``router/router.json5``, or for the
    #: embedded router on ``tls/127.0.0.1`` (then made with the default ``--router-host``, 127.0.0.1).
    secure_dir: Path | None = None
    #: Extra environment for every child (e.g. common.runtime.bus.LEASE_ENV).
    env: dict[str, str] = field(default_factory=dict)
    #: An argv prefix per child name, e.g. ``{"r3": ["ip", "netns", "exec", "ns1"]}``.
    wrap: dict[str, list[str]] = field(default_factory=dict)
    #: Log one warning line after a run that was not faithful to its time scale.
    warn: bool = True
    #: Port of a live dashboard attached to the run (deploy/dashboard; None: no dashboard).
    dashboard: int | None = None
    _security: Any = field(default=None, init=False, repr=False)  # deploy.secure_init.Deployment of a secure run

    def _python(self, module: str, *args: str) -> list[str]:
        return [sys.executable, "-m", module, *args]

    def _spawn(self, name: str, module: str, *args: str) -> Any:
        """Spawn child ``name`` (its wrap prefix, the extra env, its certificate in a secure run)."""
        if self._security is not None and name in self._security.processes:
            from trustpatrol.deploy.secure_init import ROUTER

            own = ["--config", str(self._security.router_config)] if name == ROUTER else [
                "--tls", str(self._security.processes[name])]
            args = (*args, *own)
        argv = [*self.wrap.get(name, []), *self._python(module, *args)]
        return spawn(name, argv, echo=self.echo, env=dict(self.env))

    async def run(self) -> dict[str, Any]:
        self._security = self._secure_files()  # before anything is written: a bad --secure DIR leaves no trace
        self.out.mkdir(parents=True, exist_ok=True)
        scenario_path = self.out / "scenario.json"
        write_run_scenario(scenario_path, self.scenario)
        started = time.monotonic()
        try:
            endpoint = self.router or await self._start_router()
            common = ["--router", endpoint, "--run-id", self.run_id, "--scenario", str(scenario_path),
                      "--out", str(self.out)]
            if self.dashboard is not None:  # attached before the run starts, so it sees the RunStart
                view = await self._spawn(DASHBOARD_ID, "trustpatrol.deploy.dashboard", str(self.out), "--router",
                                         endpoint, "--run-id", self.run_id, "--port", str(self.dashboard))
                self.children[DASHBOARD_ID] = view
                await wait_ready([view], READY_TIMEOUT_S)
                print(f"dashboard: {view.ready_line.split()[-1]} (live while the run lasts)", flush=True)
            authority = await self._spawn("authority", "trustpatrol.authority", *common)
            self.children["authority"] = authority
            await wait_ready([authority], READY_TIMEOUT_S)
            robots = robot_ids(self.scenario.robots.count)
            for rid in robots:
                self.children[rid] = await self._spawn(rid, "trustpatrol.agents", "--id", rid, *common)
            await wait_ready([self.children[r] for r in robots], READY_TIMEOUT_S)
            await self._watch(authority, robots)
        finally:
            codes = await asyncio.gather(*(stop(c) for c in self.children.values()))
            for child, code in zip(self.children.values(), codes):
                log.debug("%s exit code %s", child.name, code)
            if self._security is not None and self.secure_dir is None:
                shutil.rmtree(self._security.folder, ignore_errors=True)  # the private keys die with the run
        wall = time.monotonic() - started
        meta = {"driver": "zenoh", "run_id": self.run_id, "wall_s": wall, "seed": self.scenario.seed,
                "duration_s": self.scenario.duration_s, "time_scale": self.scenario.time_scale,
                "router": self.router or "embedded", "secure": self._security is not None, "processes": {
                    name: {"pid": c.pid, "exit_code": c.proc.returncode} for name, c in self.children.items()}}
        result = summary.merge_summary(self.out, meta)
        provenance.write(self.out, self.scenario, driver="zenoh")
        warning = summary.faithful_warning(result) if self.warn else None
        if warning:
            log.warning("%s: %s", self.out, warning)
        return result

    def _secure_files(self) -> Any:
        """The run's ``secure init`` files (a throw-away one, or ``secure_dir``'s); None if not secure.

        Raises:
            LaunchError: a router endpoint that is not ``tls/``, ``secure`` with an external router, or a
                ``secure_dir`` that lacks a process of the run.
            SecureInitError: ``secure_dir`` holds no ``secure init`` files.
        """
        from trustpatrol.deploy import secure_init

        if (self.secure or self.secure_dir is not None) and self.router and not self.router.startswith("tls/"):
            raise LaunchError(f"--router {self.router}: a secure run connects over mutual TLS (tls/HOST:PORT)")
        if self.secure_dir is not None:
            found = secure_init.existing(self.secure_dir)
            needed = [secure_init.ROUTER, "authority", *robot_ids(self.scenario.robots.count),
                      *([DASHBOARD_ID] if self.dashboard is not None else [])]
            missing = [n for n in needed if n not in found.processes and (n != secure_init.ROUTER or not self.router)]
            if missing:
                raise LaunchError(f"{self.secure_dir}: no certificate folder for {', '.join(missing)} "
                                  "(trustpatrol secure init --robots ...)")
            return found
        if not self.secure:
            return None
        if self.router:
            raise LaunchError("--secure alone makes throw-away certificates for the embedded router; with an "
                              "external router give the folder of its 'trustpatrol secure init' (--secure DIR)")
        return secure_init.init(self.out / "secure", robot_ids(self.scenario.robots.count), run=self.run_id,
                                router_hosts=["127.0.0.1"], policy=self.scenario.policy, days=1,
                                observers=[DASHBOARD_ID] if self.dashboard is not None else [])

    async def _start_router(self) -> str:
        for _attempt in range(3):
            endpoint = f"{'tls' if self._security is not None else 'tcp'}/127.0.0.1:{free_port()}"
            child = await self._spawn("router", "trustpatrol.deploy.router", "--listen", endpoint)
            try:
                await wait_ready([child], READY_TIMEOUT_S)
            except LaunchError as err:  # the port was taken between our probe and its bind
                log.warning("router did not start on %s: %s", endpoint, err)
                await stop(child)
                continue
            self.children["router"] = child
            return endpoint
        raise LaunchError("router: could not start on a free loopback port after 3 tries")

    async def _watch(self, authority: Child, robots: list[str]) -> None:
        """Wait for the run to end; a process that dies with an error ends it with a LaunchError."""
        budget = self.scenario.duration_s / self.scenario.time_scale + READY_TIMEOUT_S + 30.0
        deadline = time.monotonic() + budget
        waits = {asyncio.create_task(c.proc.wait()): c for name, c in self.children.items()
                 if name not in ("router", DASHBOARD_ID)}
        try:
            while waits:
                done, _ = await asyncio.wait(set(waits), timeout=max(0.0, deadline - time.monotonic()),
                                             return_when=asyncio.FIRST_COMPLETED)
                if not done:
                    raise LaunchError(f"the run did not end within {budget:.0f} wall s; still running: "
                                      f"{', '.join(c.name for c in waits.values())}")
                for task in done:
                    child = waits.pop(task)
                    if child.reader is not None:
                        await child.reader
                    if child.proc.returncode != 0:
                        raise LaunchError(f"{child.describe_exit()}")
                    log.debug("%s finished", child.name)
        finally:
            for task in waits:
                task.cancel()


def launch(scenario: Scenario, out: Path, *, router: str | None = None, echo: bool = True,
           secure: bool | Path = False, warn: bool = True, dashboard: int | None = None) -> dict[str, Any]:
    """Run ``scenario`` as separate processes and return its summary (``secure``: True for throw-away
    certificates, or the folder of a ``secure init``: see :class:`Launch`; ``warn``: log a warning line if
    the run was not faithful to its time scale)."""
    secure_dir = secure if isinstance(secure, Path) else None
    return asyncio.run(Launch(scenario, out, router=router, echo=echo, secure=secure is True, secure_dir=secure_dir,
                              warn=warn, dashboard=dashboard).run())


def execute_run(scenario: Scenario, out: Path, *, driver: Driver = "zenoh", router: str | None = None,
                echo: bool = True, secure: bool | Path = False, warn: bool = True,
                dashboard: int | None = None) -> dict[str, Any]:
    """Run ``scenario`` with ``driver`` into the run folder ``out`` and return its summary.

    Args:
        scenario: the effective scenario (every override applied).
        out: the run folder; both drivers write the same files into it.
        driver: ``zenoh`` (separate processes, :func:`launch`) or ``inprocess`` (one process, virtual time).
        router, echo, secure, warn, dashboard: the multi-process run's options (see :func:`launch`;
            ``dashboard``: the port of a live dashboard attached to the run); ignored in-process
            (an in-process run keeps virtual time: always faithful).

    Raises:
        LaunchError: a multi-process run could not start or did not end well.
        ValueError: ``driver`` is not one of :data:`DRIVERS`.
    """
    from trustpatrol.deploy.clairvoyant import with_searched_plan

    scenario = with_searched_plan(scenario)  # the clairvoyant bound starts from its searched plan, in both drivers
    if driver == "inprocess":
        from trustpatrol.deploy.inprocess import InProcessRun

        return InProcessRun(scenario).run().write(out)
    if driver != "zenoh":
        raise ValueError(f"driver: {driver!r} is not one of {', '.join(DRIVERS)}")
    return launch(scenario, out, router=router, echo=echo, secure=secure, warn=warn, dashboard=dashboard)
