"""Shared fixtures (free loopback ports, a real router process per test) and the ``e2e`` marker.

The router is ``python -m trustpatrol.deploy.router`` in a subprocess. Readiness is its ``router ready``
line on stdout, read with a deadline (never a sleep); stop is SIGINT, then SIGKILL after a timeout.

``e2e`` marks every test that starts processes of this package or opens Zenoh sessions: ``make unit``
(``pytest -m "not e2e"``) leaves them out, ``make test`` runs them too. Besides an explicit
``pytest.mark.e2e``, :func:`pytest_collection_modifyitems` marks a test

* in a file ``test_e2e_*.py``;
* that uses a fixture of :data:`E2E_FIXTURES` (directly or through another fixture);
* whose module holds, at module level, a spawn helper or a Zenoh entry point (:data:`E2E_MODULES`:
  ``launch``, ``Launch`` of the launcher, ``spawn`` ... of its children, ``Bus``, ``start_router``, the
  ``zenoh`` module).

What these rules cannot see (a subprocess in a helper, an import inside the test) the tripwire catches: a
test without the mark that starts a Python process or opens a Zenoh session fails, saying so, instead of
slowing ``make unit`` down unnoticed (:func:`_no_processes_outside_e2e`). Other tools (git, docker) are not
caught: a test that needs docker marks itself.
"""

from __future__ import annotations

import multiprocessing.process
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from trustpatrol import _native

pytest_plugins = ("pytester",)  # tests/test_markers.py runs the marking rules on synthetic test files

REPO = Path(__file__).resolve().parents[1]
READY_TIMEOUT = 15.0
STOP_TIMEOUT = 5.0

E2E = "e2e"
#: Fixtures that only a test talking to real processes or sockets uses.
E2E_FIXTURES = frozenset({"router", "router_factory", "free_port"})
#: Modules whose objects, imported into a test module, make all its tests e2e (the spawn helpers and Zenoh).
E2E_MODULES = frozenset({"zenoh", "trustpatrol.deploy.launcher", "trustpatrol.deploy.children",
                         "trustpatrol.common.runtime.bus"})
#: Helpers of this conftest that count (imported as ``tests.conftest`` or as ``conftest``).
E2E_HELPERS = frozenset({"start_router"})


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


# ------------------------------------------------------------------------------------- the e2e marker

def _in_e2e_module(module: str) -> bool:
    return module in E2E_MODULES or module.split(".")[0] == "zenoh"


def spawns(value: object) -> bool:
    """Is ``value`` (a global of a test module) a spawn helper or a Zenoh entry point?"""
    if isinstance(value, types.ModuleType):
        return _in_e2e_module(value.__name__)
    module = getattr(value, "__module__", None)
    if not isinstance(module, str):
        return False
    if module.rpartition(".")[2] == "conftest":
        return getattr(value, "__name__", None) in E2E_HELPERS
    return _in_e2e_module(module)


def is_e2e(item: pytest.Item) -> bool:
    """Whether the rules of the module docstring mark ``item`` e2e (an explicit mark counts too)."""
    if item.get_closest_marker(E2E) is not None:
        return True
    if item.path.name.startswith("test_e2e_"):
        return True
    if E2E_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    module = getattr(item, "module", None)
    return module is not None and any(spawns(v) for v in vars(module).values())


#: Why a ``pure_python`` test is skipped when the build is compiled (docs/compiled.md).
COMPILED_SKIP = ("needs Python-level access (a patch, a subclass, a stand-in, a wrong-typed argument) to a module this "
                 "build runs compiled")


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects by mark
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    compiled = _native.state() == "compiled"
    for item in items:
        if item.get_closest_marker(E2E) is None and is_e2e(item):
            item.add_marker(E2E)
        if compiled and item.get_closest_marker("pure_python") is not None:
            item.add_marker(pytest.mark.skip(reason=COMPILED_SKIP))
    if os.environ.get("PYTEST_XDIST_WORKER") and config.pluginmanager.hasplugin("xdist"):  # a worker of ``-n N``
        for item in items:
            group = shared_fixture_group(item)
            if group is not None and item.get_closest_marker("xdist_group") is None:
                item.add_marker(pytest.mark.xdist_group(group))
        items.sort(key=schedule_rank)  # stable: the file order stays within a rank


# ------------------------------------------------------------------------- parallel runs (pytest-xdist)

#: Fixture scopes that outlive one test: their tests must run in one worker, or each worker sets them up again.
SHARED_SCOPES = frozenset({"class", "module", "package"})


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The ``xdist_group`` of a test that uses a class-, module- or package-scoped fixture (None: it needs none).

    ``make test`` runs ``pytest -n N --dist loadgroup``: the tests of one group run one after the other in one
    worker (the workers collect, so they add the marks; a run without ``-n`` is left as it is), so a module
    fixture (e.g. the four real-process runs of tests/test_e2e_strategies.py) is set up once, not once per
    worker that got one of its tests. A parametrized module fixture makes one group per parameter
    (``tests/test_crosscheck.py pair=central`` and ``... pair=local`` may run in two workers at once).
    """
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    shared = sorted(name for name, defs in info.name2fixturedefs.items()
                    if defs and defs[-1].scope in SHARED_SCOPES)
    if not shared:
        return None
    params = getattr(getattr(item, "callspec", None), "params", {})
    keys = [f"{name}={params[name]}" for name in shared if name in params]
    # xdist reads the group after the last "@" of "nodeid@group", unless a "]" follows it: no "@[]" in a group
    return "".join(c for c in " ".join([item.nodeid.split("::")[0], *keys]) if c not in "@[]")


def schedule_rank(item: pytest.Item) -> int:
    """Where a test goes in the queue of the workers: the long ones first, the many short ones fill in at the end.

    0: e2e tests that share a module fixture (several real-process runs each), 1: other e2e tests (one run or
    one process each; they mostly wait on the sim clock), 2: ``slow`` in-process tests (whole runs, goldens,
    figures), 3: the rest. Longest first keeps one late long test from finishing alone on one worker.
    """
    if item.get_closest_marker(E2E) is not None:
        return 0 if item.get_closest_marker("xdist_group") is not None else 1
    return 2 if item.get_closest_marker("slow") is not None else 3


class Tripwire:
    """Notes the Python processes and Zenoh sessions started while a test that is not e2e runs.

    Installed once per session (the start functions stay patched); it records only while :attr:`item`,
    the test whose setup, call or teardown is running (module-scoped fixtures included), lacks the mark.
    """

    def __init__(self) -> None:
        self.item: pytest.Item | None = None
        self.started: list[str] = []
        self._undo: list[tuple[object, str, object]] = []

    @staticmethod
    def is_python(argv: object) -> bool:
        """Does the command line ``argv`` (a string or a sequence) run a Python interpreter?"""
        args = [os.fsdecode(a) for a in ([argv] if isinstance(argv, (str, bytes, os.PathLike)) else argv)]
        return any(a == sys.executable or os.path.basename(a).startswith("python") for a in args)

    def note(self, what: str) -> None:
        if self.item is not None and self.item.get_closest_marker(E2E) is None:
            self.started.append(what)

    def install(self) -> None:
        """Wrap ``Popen``'s start, ``multiprocessing``'s and ``zenoh.open`` (when zenoh is installed)."""
        execute_child = subprocess.Popen._execute_child  # type: ignore[attr-defined]
        start = multiprocessing.process.BaseProcess.start
        tripwire = self

        def _execute_child(popen: subprocess.Popen, args, *rest, **kwargs):  # type: ignore[no-untyped-def]
            if tripwire.is_python(args):
                tripwire.note(f"the process {args!r}")
            return execute_child(popen, args, *rest, **kwargs)

        def _start(process: multiprocessing.process.BaseProcess) -> None:
            tripwire.note(f"the multiprocessing process {process.name}")
            start(process)

        self._patch(subprocess.Popen, "_execute_child", _execute_child)
        self._patch(multiprocessing.process.BaseProcess, "start", _start)
        try:
            import zenoh
        except ImportError:
            return
        zenoh_open = zenoh.open

        def _open(*args, **kwargs):  # type: ignore[no-untyped-def]
            tripwire.note("a Zenoh session")
            return zenoh_open(*args, **kwargs)

        self._patch(zenoh, "open", _open)

    def _patch(self, owner: object, name: str, value: object) -> None:
        self._undo.append((owner, name, getattr(owner, name)))
        setattr(owner, name, value)

    def uninstall(self) -> None:
        """Put the original start functions back."""
        while self._undo:
            owner, name, value = self._undo.pop()
            setattr(owner, name, value)


TRIPWIRE = Tripwire()


def pytest_configure(config: pytest.Config) -> None:
    TRIPWIRE.install()


def pytest_unconfigure(config: pytest.Config) -> None:
    TRIPWIRE.uninstall()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    TRIPWIRE.item, TRIPWIRE.started = item, []
    yield
    TRIPWIRE.item = None


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """A test without the e2e mark that started a Python process or a Zenoh session errors here."""
    if TRIPWIRE.started:
        started, TRIPWIRE.started = TRIPWIRE.started, []
        pytest.fail(f"{item.nodeid} is not marked e2e but started {'; '.join(started)}: mark it "
                    "pytest.mark.e2e (tests/conftest.py)", pytrace=False)
