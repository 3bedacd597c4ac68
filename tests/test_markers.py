"""The e2e marking rules of tests/conftest.py, run on synthetic test files (pytester, in this process).

A process-spawning test must not slip into ``make unit`` unnoticed: it is either marked by the rules
(file name, fixtures, spawn helpers imported at module level) or it fails on the tripwire.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")

FILES = {
    "test_e2e_named.py": "def test_a():\n    pass\n",
    "test_router_fixture.py": "def test_a(router):\n    pass\n\ndef test_b():\n    pass\n",
    "test_through_a_fixture.py": ("import pytest\n\n@pytest.fixture\ndef run(router_factory):\n    return 1\n\n"
                                  "def test_a(run):\n    pass\n"),
    "test_launcher_import.py": "from trustpatrol.deploy.launcher import launch\n\ndef test_a():\n    pass\n",
    "test_children_import.py": "from trustpatrol.deploy.children import spawn\n\ndef test_a():\n    pass\n",
    "test_bus_import.py": "from trustpatrol.common.runtime.bus import Bus\n\ndef test_a():\n    pass\n",
    "test_zenoh_import.py": "import zenoh\n\ndef test_a():\n    pass\n",
    "test_explicit.py": "import pytest\n\n@pytest.mark.e2e\ndef test_a():\n    pass\n\ndef test_b():\n    pass\n",
    "test_pure.py": ("import math\nfrom trustpatrol.deploy.launcher import DRIVERS\n"
                     "from trustpatrol.common.wire import keys\n\ndef test_a():\n    pass\n"),
}
E2E = {"test_e2e_named.py::test_a", "test_router_fixture.py::test_a", "test_through_a_fixture.py::test_a",
       "test_launcher_import.py::test_a", "test_children_import.py::test_a", "test_bus_import.py::test_a",
       "test_zenoh_import.py::test_a", "test_explicit.py::test_a"}
UNIT = {"test_router_fixture.py::test_b", "test_explicit.py::test_b", "test_pure.py::test_a"}
INI = "[pytest]\nasyncio_default_fixture_loop_scope = function\nmarkers =\n    e2e: end to end\n"


@pytest.fixture(scope="module")
def preloaded() -> None:
    """Import what the synthetic files import before pytester snapshots ``sys.modules``.

    pytester restores the snapshot after each in-process run, and numpy cannot be loaded twice in a process.
    """
    for name in ("trustpatrol.deploy.launcher", "trustpatrol.deploy.children", "trustpatrol.common.runtime.bus",
                 "zenoh"):
        importlib.import_module(name)


@pytest.fixture
def synthetic(preloaded: None, pytester: pytest.Pytester) -> pytest.Pytester:
    """A pytester folder with a copy of tests/conftest.py."""
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makeini(INI)
    return pytester


def _collected(pytester: pytest.Pytester, marks: str) -> set[str]:
    result = pytester.runpytest_inprocess("--collect-only", "-q", "-p", "no:cacheprovider", "-m", marks)
    return {line.strip() for line in result.outlines if "::" in line}


def test_the_rules_mark_by_file_name_fixtures_and_imports(synthetic: pytest.Pytester) -> None:
    for name, text in FILES.items():
        synthetic.makepyfile(**{name.removesuffix(".py"): text})
    assert _collected(synthetic, "e2e") == E2E
    assert _collected(synthetic, "not e2e") == UNIT


@pytest.mark.e2e  # it starts a Python process on purpose, inside the synthetic run
def test_the_tripwire_fails_an_unmarked_test_that_starts_python(synthetic: pytest.Pytester) -> None:
    synthetic.makepyfile(test_spawn=(
        "import subprocess, sys\nimport pytest\n\n"
        "@pytest.fixture(scope='module')\ndef made():\n"
        "    return subprocess.run([sys.executable, '-c', 'print(1)'], capture_output=True).stdout\n\n"
        "def test_unmarked(made):\n    assert made\n\n"
        "@pytest.mark.e2e\ndef test_marked():\n    subprocess.run([sys.executable, '-c', 'pass'], check=True)\n\n"
        "def test_other_tools_are_no_python():\n    subprocess.run(['true'], check=True)\n"))
    result = synthetic.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3, errors=1)
    result.stdout.fnmatch_lines(["*test_unmarked is not marked e2e but started the process*"])


@pytest.mark.parametrize(("argv", "python"), [
    ([sys.executable, "-m", "trustpatrol.deploy.router"], True),
    (["ip", "netns", "exec", "ns1", sys.executable, "-m", "trustpatrol.agents"], True),
    (["/usr/bin/python3.11", "-c", "pass"], True),
    (f"{sys.executable} -c pass", True),  # a shell command line
    (["git", "rev-parse", "HEAD"], False),
    (["docker", "compose", "version"], False),
])
def test_which_command_lines_are_python(argv: object, python: bool) -> None:
    from tests.conftest import Tripwire

    assert Tripwire.is_python(argv) == python


PARALLEL = {
    "test_shared.py": ("import pytest\n\n@pytest.fixture(scope='module', params=['x', 'y'])\ndef run(request):\n"
                       "    return request.param\n\n@pytest.fixture(scope='module')\ndef other():\n    return 1\n\n"
                       "def test_a(run):\n    pass\n\ndef test_b(run, other):\n    pass\n\n"
                       "def test_alone(tmp_path_factory):\n    pass\n"),
    "test_slow_one.py": "import pytest\n\n@pytest.mark.slow\ndef test_a():\n    pass\n",
    "test_e2e_single.py": "def test_a(tmp_path):\n    pass\n",
    "test_e2e_shared.py": ("import pytest\n\n@pytest.fixture(scope='module')\ndef runs():\n    return 1\n\n"
                           "def test_a(runs):\n    pass\n"),
}


def _queued(pytester: pytest.Pytester) -> list[tuple[str, str | None]]:
    """The collected tests in the order a worker reports them to the scheduler, each with its xdist group."""
    recorder = pytester.inline_run("--collect-only", "-p", "no:cacheprovider")
    items = recorder.getcalls("pytest_collection_finish")[0].session.items
    marks = [item.get_closest_marker("xdist_group") for item in items]
    return [(item.nodeid, mark.args[0] if mark else None) for item, mark in zip(items, marks)]


def test_an_xdist_worker_groups_module_fixtures_and_queues_the_long_tests_first(
        synthetic: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    synthetic.makeini(INI + "    slow: slow\n")
    for name, text in PARALLEL.items():
        synthetic.makepyfile(**{name.removesuffix(".py"): text})
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")
    assert _queued(synthetic) == [
        ("test_e2e_shared.py::test_a", "test_e2e_shared.py"),  # e2e sharing a module fixture
        ("test_e2e_single.py::test_a", None),  # other e2e (a session fixture is no reason to group)
        ("test_slow_one.py::test_a", None),  # slow in-process
        ("test_shared.py::test_a[x]", "test_shared.py[run=x]"),  # one group per parameter of a module fixture
        ("test_shared.py::test_b[x]", "test_shared.py[run=x]"),
        ("test_shared.py::test_a[y]", "test_shared.py[run=y]"),
        ("test_shared.py::test_b[y]", "test_shared.py[run=y]"),
        ("test_shared.py::test_alone", None),
    ]
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    queued = _queued(synthetic)  # without -n: pytest's own (file) order and no groups
    assert [group for _, group in queued] == [None] * 8
    assert [nodeid for nodeid, _ in queued][2:4] == ["test_shared.py::test_a[x]", "test_shared.py::test_b[x]"]
