"""The optional compiled build (``make compiled``): the modules it compiles, and the check that it is current.

A compiled build (``setup.py`` with ``TRUSTPATROL_COMPILE=1``) puts a mypyc extension beside each module of
``COMPILED`` and writes ``MANIFEST``: the hash of each source it compiled. When any of those sources has changed
since, :func:`use_current_sources` (run by ``import trustpatrol``) makes every compiled module load from its
Python source instead and says so once on stderr: an edit always takes effect, and no run uses code older than
its source. Without a manifest (the pure install) it costs one failed ``open``.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType
from typing import Any

#: The pure modules on the in-process run's hot paths (the profile of a museum run per strategy).
COMPILED = (
    "trustpatrol.deploy.inprocess",
    "trustpatrol.deploy.timer_queue",
    "trustpatrol.agents.core.robot_core",
    "trustpatrol.agents.core.robot_view",
    "trustpatrol.agents.core.patrol",
    "trustpatrol.agents.core.poses",
    "trustpatrol.agents.core.kinematics",
    "trustpatrol.agents.core.timeline",
    "trustpatrol.agents.core.watermark",
    "trustpatrol.agents.core.performance",
    "trustpatrol.common.model.refresh",
    "trustpatrol.common.model.watermarks",
    "trustpatrol.common.model.leave_one_out",
    "trustpatrol.common.model.trust",
    "trustpatrol.common.wire.reliable",
    "trustpatrol.common.wire.rto",
    "trustpatrol.authority.core.intake",
    "trustpatrol.authority.core.records",
    "trustpatrol.authority.core.central_monitor",
    "trustpatrol.authority.core.report_order",
    "trustpatrol.agents.core.local_monitor",
    "trustpatrol.agents.core.check_gate",
    "trustpatrol.agents.core.local_step",
    "trustpatrol.agents.core.local_clock",
    "trustpatrol.agents.core.node_history",
    "trustpatrol.agents.core.node_choice",
    "trustpatrol.agents.core.tasks",
    "trustpatrol.agents.core.window_push",
    "trustpatrol.common.model.trust_ledger",
    "trustpatrol.common.model.owners",
    "trustpatrol.common.model.local_schedule",
    "trustpatrol.common.model.graph",
    "trustpatrol.common.model.plans",
    "trustpatrol.common.model.shortest",
    "trustpatrol.common.model.partition",
    "trustpatrol.common.model.chain_solver",
    "trustpatrol.common.model.route",
    "trustpatrol.common.wire.contract",
    "trustpatrol.authority.core.authority_core",
    "trustpatrol.authority.core.reputation",
    "trustpatrol.authority.core.ask_order",
    "trustpatrol.authority.core.asks",
    "trustpatrol.authority.core.windows",
    "trustpatrol.authority.core.leg_evidence",
    "trustpatrol.authority.core.adaptive_step",
    "trustpatrol.authority.core.tasks",
    "trustpatrol.authority.core.failover",
    "trustpatrol.authority.core.replan",
    "trustpatrol.authority.core.tour_start",
    "trustpatrol.authority.core.robot_loss",
)
#: mypyc's shared library of the group: ``trustpatrol/_compiled__mypyc.*.so``, inside the package.
GROUP = "trustpatrol._compiled"
MANIFEST = "_compiled_sources.json"
_HERE = os.path.dirname(os.path.abspath(__file__))


def _manifest(here: str = _HERE) -> dict[str, Any] | None:
    try:
        with open(os.path.join(here, MANIFEST), encoding="utf-8") as file:
            text = file.read()
    except FileNotFoundError:
        return None
    import json

    try:
        manifest = json.loads(text)
        if all(isinstance(e["source"], str) and isinstance(e["sha256"], str) for e in manifest.values()):
            return manifest
    except (ValueError, TypeError, KeyError, AttributeError):
        pass
    raise ImportError(f"{os.path.join(here, MANIFEST)}: not a manifest of compiled sources; `make compiled` "
                      "rebuilds it, `make pure` removes the compiled build")


def _sources(manifest: dict[str, Any], here: str) -> dict[str, str]:
    return {module: os.path.normpath(os.path.join(here, entry["source"])) for module, entry in manifest.items()}


def stale_sources(manifest: dict[str, Any], here: str = _HERE) -> list[str]:
    """The compiled modules whose source is not the one they were compiled from (changed or gone)."""
    import hashlib

    stale = []
    for module, path in _sources(manifest, here).items():
        try:
            with open(path, "rb") as file:
                current = hashlib.sha256(file.read()).hexdigest()
        except FileNotFoundError:
            current = ""
        if current != manifest[module]["sha256"]:
            stale.append(module)
    return stale


def state(here: str = _HERE) -> str:
    """``pure`` (no compiled build), ``compiled``, or ``stale`` (a compiled build whose sources have changed)."""
    manifest = _manifest(here)
    if manifest is None:
        return "pure"
    return "stale" if stale_sources(manifest, here) else "compiled"


class _SourceFinder:
    """A meta path finder that loads the compiled modules from their Python sources."""

    def __init__(self, sources: dict[str, str]) -> None:
        self.sources = sources

    def find_spec(self, name: str, path: Any = None, target: ModuleType | None = None) -> Any:
        source = self.sources.get(name)
        if source is None or not os.path.exists(source):
            return None
        import importlib.machinery
        import importlib.util

        return importlib.util.spec_from_file_location(name, source,
                                                      loader=importlib.machinery.SourceFileLoader(name, source))


def use_current_sources(here: str = _HERE) -> None:
    """With a stale compiled build: every compiled module runs from its source (see the module docstring)."""
    manifest = _manifest(here)
    if manifest is None or any(isinstance(finder, _SourceFinder) for finder in sys.meta_path):
        return
    stale = stale_sources(manifest, here)
    if not stale:
        return
    sys.meta_path.insert(0, _SourceFinder(_sources(manifest, here)))
    print(f"trustpatrol: the compiled build is older than {len(stale)} of its sources ({stale[0]} ...): running "
          "the Python sources; `make compiled` rebuilds it, `make pure` removes it", file=sys.stderr)
