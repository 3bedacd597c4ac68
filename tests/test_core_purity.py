"""The protocol core is pure: importing it pulls in neither zenoh nor asyncio (checked in a fresh interpreter)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CORE_MODULES = [
    "common.graph", "common.museum", "common.partition", "common.route", "common.refresh", "common.trust",
    "common.messages", "common.config", "common.protocol", "common.reliable", "common.world",
    "agents.core.kinematics", "agents.core.robot_core", "agents.core.local_monitor",
    "authority.core.authority_core", "authority.core.central_monitor", "authority.core.records",
]


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_imports_neither_zenoh_nor_asyncio(module: str) -> None:
    probe = (f"import sys, importlib; importlib.import_module({module!r}); "
             "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'asyncio')); "
             "print(','.join(bad))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "", f"{module} imports {result.stdout.strip()}"


def test_the_probe_would_notice_an_impure_module() -> None:
    probe = ("import sys, importlib; importlib.import_module('common.bus'); "
             "print(any(m.split('.')[0] == 'zenoh' for m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "True"
