"""The protocol core is pure: importing it pulls in neither zenoh nor asyncio (checked in a fresh interpreter)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CORE_MODULES = [
    "trustpatrol.common.model.graph", "trustpatrol.common.model.museum", "trustpatrol.common.model.partition", "trustpatrol.common.model.route", "trustpatrol.common.model.refresh", "trustpatrol.common.model.trust",
    "trustpatrol.common.wire.messages", "trustpatrol.common.model.config", "trustpatrol.common.wire.contract", "trustpatrol.common.wire.reliable", "trustpatrol.common.model.world",
    "trustpatrol.agents.core.kinematics", "trustpatrol.agents.core.robot_core", "trustpatrol.agents.core.local_monitor",
    "trustpatrol.authority.core.authority_core", "trustpatrol.authority.core.central_monitor", "trustpatrol.authority.core.records",
]


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_imports_neither_zenoh_nor_asyncio(module: str) -> None:
    probe = (f"import sys, importlib; importlib.import_module({module!r}); "
             "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'asyncio')); "
             "print(','.join(bad))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "", f"{module} imports {result.stdout.strip()}"


def test_the_probe_would_notice_an_impure_module() -> None:
    probe = ("import sys, importlib; importlib.import_module('trustpatrol.common.runtime.bus'); "
             "print(any(m.split('.')[0] == 'zenoh' for m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "True"
