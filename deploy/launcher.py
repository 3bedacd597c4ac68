"""The launcher: router, authority and one OS process per robot, docker-compose style on one machine.

It is a thin user of the per-host commands (``trustpatrol authority``, ``trustpatrol robot``: the same
options as ``python -m trustpatrol.authority`` / ``trustpatrol.agents``, which it runs), with the run id as
the deployment's name, so runs sharing a router never join each other's authority. It starts the router
(unless an endpoint is given) and, beside it, a warm parent that has imported what the processes import
(``deploy/forkserver.py``); then it forks the authority and every robot from that parent at once (a robot
waits for the authority's join queryable; a wrapped child, or every child under ``TRUSTPATROL_SPAWN=1`` or
where forking is not safe, is spawned as ``python -m ...`` instead), waits for each to print its ready
line, lets the run play out (the processes end themselves after the sim duration), stops whatever is left
(SIGINT, then SIGTERM, then SIGKILL), and merges the per-process files into ``summary.json`` (with its
start-up and teardown times: ``deploy/lifecycle.py``); a run that did not keep its time scale
(``faithful: false``, see ``deploy/summary.py``) is logged as one warning line, unless the caller reports
it itself (``warn=False``). Every child's output
is echoed with its name in front; a child that dies is reported by name with its exit code and the tail
of its output (the child processes themselves: ``deploy/children.py``).

:func:`execute_run` is the one entry point for a run with either driver (the CLI, the experiment sweep
and the API call it): ``zenoh`` launches the processes, ``inprocess`` runs the cores in virtual time.
"""

from __future__ import annotations

import asyncio
import logging
import os
import shutil
import signal
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.faults import Fault, parse_faults
from trustpatrol.common.runtime.run_files import write_json, write_run_scenario
from trustpatrol.common.model.world import robot_ids
from trustpatrol.deploy import provenance, summary
from trustpatrol.deploy.children import Child, free_port, spawn, stop, wait_ready
from trustpatrol.deploy.errors import LaunchError
from trustpatrol.deploy.fault_injection import partitions_of, play
from trustpatrol.deploy.forked import SPAWN_ENV
from trustpatrol.deploy.lifecycle import Timeline, run_start_of

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 60.0
#: The children forked from the warm parent (the router and a dashboard are spawned: the warm parent has not
#: imported what they import).
FORKED = ("trustpatrol.authority", "trustpatrol.agents")
#: Child name and Zenoh login of the live dashboard (a read-only observer).
DASHBOARD_ID = "dashboard"

Driver = Literal["zenoh", "inprocess"]
#: The drivers a run can use (the command line's ``--driver`` choices).
DRIVERS: tuple[Driver, ...] = ("zenoh", "inprocess")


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
    #: Extra environment for every child (e.g. common.runtime.zenoh_config.LEASE_ENV).
    env: dict[str, str] = field(default_factory=dict)
    #: An argv prefix per child name, e.g. ``{"r3": ["ip", "netns", "exec", "ns1"]}``.
    wrap: dict[str, list[str]] = field(default_factory=dict)
    #: Log one warning line after a run that was not faithful to its time scale.
    warn: bool = True
    #: Port of a live dashboard attached to the run (deploy/dashboard; None: no dashboard).
    dashboard: int | None = None
    #: Faults to inject (common/model/faults.py, parsed for this run's team and duration; deploy/fault_injection.py).
    faults: list[Fault] = field(default_factory=list)
    #: Fork the authority and the robots from one warm parent (deploy/forkserver.py) instead of spawning each
    #: (``python -m ...``); a wrapped child is always spawned, and so is everyone if SPAWN_ENV is "1".
    fork: bool = True
    #: Wall time (epoch s) the command started, for the start-up figure (None: when :meth:`run` starts).
    command_start: float | None = None
    #: What the faults did (summary.json ``faults``) and which processes died (``deaths``).
    fault_log: list[dict[str, Any]] = field(default_factory=list, init=False)
    deaths: list[dict[str, Any]] = field(default_factory=list, init=False)
    _security: Any = field(default=None, init=False, repr=False)  # deploy.secure_init.Deployment of a secure run
    _endpoint: str = field(default="", init=False, repr=False)
    _planned: set[int] = field(default_factory=set, init=False, repr=False)  # pids a fault kills
    _changed: asyncio.Event = field(default_factory=asyncio.Event, init=False, repr=False)
    _forks: Any = field(default=None, init=False, repr=False)  # deploy.forked.ForkServer while the run lasts

    def authority_args(self, endpoint: str, *extra: str) -> list[str]:
        """The ``trustpatrol authority`` options of this run (``extra``: e.g. ``--resume``)."""
        return ["--router", endpoint, "--scenario", str(self.out / "scenario.json"), "--out", str(self.out),
                "--run-id", self.run_id, "--deployment", self.run_id,
                *partitions_of(self.faults, "authority"), *extra]

    def robot_args(self, rid: str, endpoint: str) -> list[str]:
        """The ``trustpatrol robot`` options of robot ``rid`` in this run."""
        return ["--id", rid, "--router", endpoint, "--deployment", self.run_id, "--out", str(self.out),
                "--join-timeout", f"{READY_TIMEOUT_S:g}", *partitions_of(self.faults, rid)]

    async def kill(self, name: str) -> int | None:
        """SIGKILL child ``name`` (a fault: its death does not end the run); its exit code."""
        child = self.children[name]
        self._planned.add(child.pid)
        try:
            child.proc.send_signal(signal.SIGKILL)
        except ProcessLookupError:
            pass
        return await child.proc.wait()

    async def respawn(self, name: str) -> bool:
        """Start child ``name`` again with its command (the authority with ``--resume``) and wait for it.

        Returns False (and stops the robot again) if the run ended first: a robot that comes back after its
        authority finished would wait for it in vain.
        """
        if name == "authority":
            child = await self._spawn(name, "trustpatrol.authority", *self.authority_args(self._endpoint, "--resume"))
            self.children[name] = child
            self._changed.set()
            await wait_ready([child], READY_TIMEOUT_S)
            return True
        authority = self.children["authority"]
        child = await self._spawn(name, "trustpatrol.agents", *self.robot_args(name, self._endpoint))
        self.children[name] = child
        self._changed.set()
        ready = asyncio.create_task(wait_ready([child], READY_TIMEOUT_S))
        over = asyncio.create_task(authority.proc.wait())
        await asyncio.wait({ready, over}, return_when=asyncio.FIRST_COMPLETED)
        over.cancel()
        if ready.done():
            ready.result()  # a robot that died or hung before its ready line ends the run
            return True
        ready.cancel()
        self._planned.add(child.pid)
        await stop(child)
        return False

    def _python(self, module: str, *args: str) -> list[str]:
        return [sys.executable, "-m", module, *args]

    def _spawn(self, name: str, module: str, *args: str) -> Any:
        """Spawn child ``name`` (its wrap prefix, the extra env, its certificate in a secure run)."""
        if self._security is not None and name in self._security.processes:
            from trustpatrol.deploy.secure_init import ROUTER

            own = ["--config", str(self._security.router_config)] if name == ROUTER else [
                "--tls", str(self._security.processes[name])]
            args = (*args, *own)
        if self._forks is not None and name not in self.wrap and module in FORKED:
            return self._forks.child(name, module, list(args), echo=self.echo, env=dict(self.env))
        argv = [*self.wrap.get(name, []), *self._python(module, *args)]
        return spawn(name, argv, echo=self.echo, env=dict(self.env))

    async def run(self) -> dict[str, Any]:
        timeline = Timeline(self.command_start) if self.command_start is not None else Timeline()
        timeline.mark("launch")
        self._security = self._secure_files()  # before anything is written: a bad --secure DIR leaves no trace
        self.out.mkdir(parents=True, exist_ok=True)
        scenario_path = self.out / "scenario.json"
        write_run_scenario(scenario_path, self.scenario)
        started = time.monotonic()
        try:
            # the router and the warm parent start side by side; then the authority and every robot at once
            # (a robot waits for the authority's join queryable)
            warm = asyncio.create_task(self._warm_parent(scenario_path))
            try:
                endpoint = self._endpoint = self.router or await self._start_router()
                timeline.mark("router_ready")
            finally:
                self._forks = await warm
            if self._forks is not None:
                timeline.mark("warm_parent_ready")
            if self.dashboard is not None:  # attached before the run starts, so it sees the RunStart
                view = await self._spawn(DASHBOARD_ID, "trustpatrol.deploy.dashboard", str(self.out), "--router",
                                         endpoint, "--run-id", self.run_id, "--port", str(self.dashboard))
                self.children[DASHBOARD_ID] = view
                await wait_ready([view], READY_TIMEOUT_S)
                print(f"dashboard: {view.ready_line.split()[-1]} (live while the run lasts)", flush=True)
            # the per-host commands (trustpatrol authority / robot), one deployment per run: the run id
            authority = await self._spawn("authority", "trustpatrol.authority", *self.authority_args(endpoint))
            self.children["authority"] = authority
            robots = robot_ids(self.scenario.robots.count)
            for rid in robots:
                self.children[rid] = await self._spawn(rid, "trustpatrol.agents", *self.robot_args(rid, endpoint))
            await wait_ready([authority], READY_TIMEOUT_S)
            timeline.mark("authority_ready")
            await wait_ready([self.children[r] for r in robots], READY_TIMEOUT_S)
            timeline.mark("robots_ready")
            await self._watch(authority, robots)
        finally:
            codes = await asyncio.gather(*(stop(c) for c in self.children.values()))
            timeline.mark("stopped")
            for child, code in zip(self.children.values(), codes):
                log.debug("%s exit code %s", child.name, code)
            if self._forks is not None:
                await self._forks.aclose()
            if self._security is not None and self.secure_dir is None:
                shutil.rmtree(self._security.folder, ignore_errors=True)  # the private keys die with the run
        wall = time.monotonic() - started
        meta = {"driver": "zenoh", "run_id": self.run_id, "wall_s": wall, "seed": self.scenario.seed,
                "duration_s": self.scenario.duration_s, "time_scale": self.scenario.time_scale,
                "router": self.router or "embedded", "secure": self._security is not None, "processes": {
                    name: {"pid": c.pid, "exit_code": c.proc.returncode} for name, c in self.children.items()},
                "faults": self.fault_log, "deaths": self.deaths}
        result = summary.merge_summary(self.out, meta)
        provenance.write(self.out, self.scenario, driver="zenoh")
        result["lifecycle"] = timeline.section(
            run_start_of(self.out), self.scenario.duration_s / self.scenario.time_scale, time.time(),
            forked=self._forks is not None, processes=len(self.children))
        write_json(self.out / "summary.json", result)
        warning = summary.faithful_warning(result) if self.warn else None
        if warning:
            log.warning("%s: %s", self.out, warning)
        return result

    async def _warm_parent(self, scenario: Path) -> Any:
        """The warm parent of this run's children (deploy/forkserver.py); None: spawn them instead."""
        if not self.fork or os.environ.get(SPAWN_ENV) == "1":
            return None
        from trustpatrol.deploy.forked import ForkServer

        try:
            return await ForkServer.start(scenario, dict(self.env))
        except LaunchError as err:
            log.warning("forking from a warm parent is not possible (%s); spawning every process", err)
            return None

    def _secure_files(self) -> Any:
        """The run's ``secure init`` files (a throw-away one, or ``secure_dir``'s); None if not secure.

        Raises:
            LaunchError: a router endpoint that is not ``tls/``, ``secure`` with an external router, or a
                ``secure_dir`` that lacks a process of the run.
            SecureInitError: ``secure_dir`` holds no ``secure init`` files.
        """
        if not self.secure and self.secure_dir is None:
            return None  # before importing secure_init: its cryptography imports cost ~0.1 s of start-up CPU
        from trustpatrol.deploy import secure_init

        if self.router and not self.router.startswith("tls/"):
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
        """Wait for the run to end while the faults are played.

        A robot that dies is a fault under study: its death is recorded (``deaths``) and the run goes on. The
        authority or the router dying ends the run with a LaunchError, unless a fault killed it (a restart
        starts it again).
        """
        restarts = sum(1 for f in self.faults if f.action == "restart")
        budget = self.scenario.duration_s / self.scenario.time_scale + READY_TIMEOUT_S * (1 + restarts) + 30.0
        deadline = time.monotonic() + budget
        injector = asyncio.create_task(play(self, self.faults), name="faults")
        watched: dict[asyncio.Task[int], Child] = {}
        known: set[int] = set()
        try:
            while True:
                for name, child in self.children.items():  # the first processes, and any started again
                    if name != DASHBOARD_ID and child.pid not in known:
                        known.add(child.pid)
                        watched[asyncio.create_task(child.proc.wait())] = child
                if not any(c.name != "router" for c in watched.values()):
                    break
                self._changed.clear()
                changed = asyncio.create_task(self._changed.wait())
                waits: set[asyncio.Task[Any]] = {*watched, changed, *([injector] if not injector.done() else [])}
                done, _ = await asyncio.wait(waits, timeout=max(0.0, deadline - time.monotonic()),
                                             return_when=asyncio.FIRST_COMPLETED)
                changed.cancel()
                if injector in done:
                    injector.result()  # a fault that could not be played ends the run
                if not done:
                    raise LaunchError(f"the run did not end within {budget:.0f} wall s; still running: "
                                      f"{', '.join(c.name for c in watched.values())}")
                for task in done & set(watched):
                    self._ended(watched.pop(task))
        finally:
            injector.cancel()
            for task in watched:
                task.cancel()

    def _ended(self, child: Child) -> None:
        """One child ended: a fault's victim, a robot's death (recorded), or the run's end (authority, router)."""
        code = child.proc.returncode
        planned = child.pid in self._planned
        if child.name == "router":
            raise LaunchError(f"the router died: {child.describe_exit()}")
        if planned or (child.name != "authority" and code != 0):
            self.deaths.append({"process": child.name, "pid": child.pid, "exit_code": code, "planned": planned})
            if not planned:
                log.warning("%s; the run goes on without it", child.describe_exit())
            return
        if code != 0:
            raise LaunchError(child.describe_exit())
        log.debug("%s finished", child.name)

def launch(scenario: Scenario, out: Path, *, router: str | None = None, echo: bool = True,
           secure: bool | Path = False, warn: bool = True, dashboard: int | None = None,
           faults: list[Fault] | None = None, command_start: float | None = None) -> dict[str, Any]:
    """Run ``scenario`` as separate processes and return its summary (``secure``: True for throw-away
    certificates, or the folder of a ``secure init``: see :class:`Launch`; ``warn``: log a warning line if
    the run was not faithful to its time scale; ``faults``: to inject; ``command_start``: see :class:`Launch`)."""
    secure_dir = secure if isinstance(secure, Path) else None
    return asyncio.run(Launch(scenario, out, router=router, echo=echo, secure=secure is True, secure_dir=secure_dir,
                              warn=warn, dashboard=dashboard, faults=list(faults or []),
                              command_start=command_start).run())


def execute_run(scenario: Scenario, out: Path, *, driver: Driver = "zenoh", router: str | None = None,
                echo: bool = True, secure: bool | Path = False, warn: bool = True,
                dashboard: int | None = None, faults: list[str] | None = None,
                command_start: float | None = None) -> dict[str, Any]:
    """Run ``scenario`` with ``driver`` into the run folder ``out`` and return its summary.

    Args:
        scenario: the effective scenario (every override applied).
        out: the run folder; both drivers write the same files into it.
        driver: ``zenoh`` (separate processes, :func:`launch`) or ``inprocess`` (one process, virtual time).
        router, echo, secure, warn, dashboard: the multi-process run's options (see :func:`launch`;
            ``dashboard``: the port of a live dashboard attached to the run); ignored in-process
            (an in-process run keeps virtual time: always faithful).
        faults: ``--fault`` specs (``common/model/faults.py``), checked against the team, the duration and
            what ``driver`` can inject.
        command_start: wall time (epoch s) the command started, for the summary's start-up figure
            (``deploy/lifecycle.py``; None: when the launch starts).

    Raises:
        LaunchError: a multi-process run could not start or did not end well.
        ValueError: ``driver`` is not one of :data:`DRIVERS`; a bad fault spec (``FaultError``).
    """
    if driver not in DRIVERS:
        raise ValueError(f"driver: {driver!r} is not one of {', '.join(DRIVERS)}")
    planned = parse_faults(faults or [], robot_ids(scenario.robots.count), scenario.duration_s, driver=driver)
    if scenario.policy.searched_plan:  # imported only then: the search needs the authority's core (and scipy)
        from trustpatrol.deploy.clairvoyant import with_searched_plan

        scenario = with_searched_plan(scenario)  # the clairvoyant bound starts from its searched plan, in both drivers
    if driver == "inprocess":
        from trustpatrol.deploy.inprocess import InProcessRun

        return InProcessRun(scenario, faults=planned).run().write(out)
    return launch(scenario, out, router=router, echo=echo, secure=secure, warn=warn, dashboard=dashboard,
                  faults=planned, command_start=command_start)
