"""Start-up of the processes: a robot imports only what its role needs; the launcher's children end with it.

A robot process (``trustpatrol robot``, ``python -m trustpatrol.agents``) that gets its scenario from the
authority and builds its world and core must not import networkx or scipy (a third of a second and more
of CPU per robot); checked in a fresh interpreter, since this one has imported everything already.
"""

from __future__ import annotations

import json
import os
import queue
import re
import select
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

#: What a robot does before it plays, short of the bus: the command line, the process module, the
#: scenario as a Welcome carries it (JSON), the world and the core, for every strategy.
ROBOT_START = textwrap.dedent("""
    import json, sys
    import msgspec
    from trustpatrol.cli import build_parser
    build_parser().parse_args(["robot", "--id", "r3", "--router", "tcp/127.0.0.1:9"])
    import trustpatrol.agents.process
    from trustpatrol.agents.core.robot_core import RobotCore
    from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
    from trustpatrol.common.model.strategy import STRATEGY_NAMES
    from trustpatrol.common.model.world import build_world
    from trustpatrol.common.wire.reliable import RetryPolicy
    base = load_scenario(default_scenario_path())
    built = []
    for strategy in STRATEGY_NAMES:
        sent = msgspec.json.encode(override(base, {"strategy": strategy}, source="test"))
        scenario = msgspec.json.decode(sent, type=Scenario)
        world = build_world(scenario)
        core = RobotCore("r3", world.graph, world.partition, scenario, world=world,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale).lasting(scenario.duration_s))
        built.append(len(world.partition.blocks[core.node_id]))
    print(json.dumps({"built": built, "modules": sorted(m for m in sys.modules)}))
""")


def test_a_robot_imports_neither_networkx_nor_scipy():
    proc = subprocess.run([sys.executable, "-c", ROBOT_START], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.splitlines()[-1])
    assert len(report["built"]) >= 7 and all(n > 0 for n in report["built"])  # every strategy got its nodes
    heavy = [m for m in report["modules"] if m.split(".")[0] in ("networkx", "scipy")]
    assert heavy == [], f"a robot imported {heavy[:5]} ..."
    assert "trustpatrol.authority.core.authority_core" not in report["modules"]



def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _descendants(root: int) -> set[int]:
    """Every live process below ``root`` (children, grandchildren, ...), from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return {pid for pid in found if _alive(pid)}


def _lines(proc: subprocess.Popen[str]) -> queue.Queue[str | None]:
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return lines


def _wait_for_line(lines: queue.Queue[str | None], pattern: str, timeout: float) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    seen: list[str] = []
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        if match := re.search(pattern, line):
            return match
    raise AssertionError(f"no line matching {pattern!r} within {timeout:g} s; last lines:\n" + "\n".join(seen[-15:]))


def _wait_for_exits(pids: set[int], timeout: float) -> set[int]:
    """Wait until every process of ``pids`` has ended (a pidfd turns readable then) or ``timeout`` passed; the
    ones still running."""
    fds: dict[int, int] = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            pass  # already gone
    deadline = time.monotonic() + timeout
    try:
        while fds and (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select(list(fds), [], [], left)
            for fd in ready:
                os.close(fd)
                del fds[fd]
        return {pid for pid in fds.values() if _alive(pid)}
    finally:
        for fd in fds:
            os.close(fd)


@pytest.mark.parametrize("launch", ["fork", "spawn"])
def test_kill_9_of_the_launcher_leaves_no_process_behind(tmp_path, launch):
    """Every child ends through its parent-death pipe when the launcher is killed outright mid-run."""
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **({"TRUSTPATROL_SPAWN": "1"} if launch == "spawn" else {})}
    launcher = subprocess.Popen(
        [sys.executable, "-m", "trustpatrol.cli", "run", "--out", str(out), "--robots", "4", "--duration", "3600",
         "--time-scale", "20", "--strategy", "central"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    children: set[int] = set()
    try:
        lines = _lines(launcher)
        _wait_for_line(lines, r"\[authority\] authority: run announced", 120)
        children = _descendants(launcher.pid)
        # router, authority, 4 robots (and the warm parent when forking)
        assert len(children) >= (7 if launch == "fork" else 6), children
        launcher.kill()
        launcher.wait(10)
        left = _wait_for_exits(children, 30.0)
        assert not left, f"still running after the launcher's kill -9: {sorted(left)}"
    finally:
        launcher.kill()
        for pid in children:  # what a failed check left behind
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_summary_times_start_up_and_teardown(tmp_path):
    """A run through the command line reports its start-up and teardown, phase by phase, in summary.json."""
    out = tmp_path / "run"
    started = time.time()
    proc = subprocess.run([sys.executable, "-m", "trustpatrol.cli", "run", "--out", str(out), "--robots", "3",
                           "--duration", "60", "--time-scale", "30", "--strategy", "central", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    ended = time.time()
    assert proc.returncode == 0, proc.stderr[-2000:]
    life = json.loads((out / "summary.json").read_text())["lifecycle"]
    assert life["forked"] is True and life["processes"] == 5  # router, authority, r1..r3
    assert started - 1.0 < life["command_start"] <= started + 1.0  # the process's start, not the launch's
    marks = [life[k] for k in ("router_ready_s", "warm_parent_ready_s", "authority_ready_s", "robots_ready_s")]
    assert 0 < marks[0] and 0 < marks[1] <= marks[3] and marks[2] <= marks[3] < life["startup_s"]
    assert life["run_start"] == pytest.approx(life["command_start"] + life["startup_s"])
    run_end = life["run_start"] + 60 / 30
    assert 0 <= life["teardown_s"] and run_end + life["teardown_s"] <= ended


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS starts no pool on one CPU")
async def test_the_warm_parent_refuses_to_fork_with_threads():
    """With its BLAS thread pool on (numpy's OpenBLAS), the warm parent has threads and must not fork."""
    from trustpatrol.deploy.errors import LaunchError
    from trustpatrol.deploy.forked import ForkServer

    with pytest.raises(LaunchError, match="threads; forking it is not safe"):
        await ForkServer.start(None, {"OPENBLAS_NUM_THREADS": "2"})
    server = await ForkServer.start(None, {})  # single-threaded: it forks
    try:
        child = await server.fork("trustpatrol.agents", ["--help"], {})
        assert await child.wait() == 0
        assert b"joins the run of its deployment's authority" in await child.stdout.read()
    finally:
        await server.aclose()
