"""What produced a run folder: code, packages, scenario, command and host (``provenance.json``).

Every run folder gets one, written by the driver that made it; ``RunResult.load`` reads it back and
refuses a folder of another results schema. ``RESULTS_SCHEMA`` grows when a result file changes in a
way an older reader would misread (a renamed column, a changed unit), not when a field is added.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import platform
import socket
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import msgspec

from trustpatrol.common.model.config import Scenario

RESULTS_SCHEMA = 1
FILE_NAME = "provenance.json"
PACKAGES = ("eclipse-zenoh", "msgspec", "numpy", "scipy", "networkx")


class ResultsSchemaError(ValueError):
    """A run folder written with another results schema (or none)."""


@functools.cache  # read once per process: importlib.metadata parses the package's METADATA (7 ms of a run's write)
def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def _git() -> dict[str, Any]:
    """The commit of the source checkout this code runs from (None for an installed wheel)."""
    source = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip() != ""
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit or None, "git_dirty": dirty}


def scenario_hash(scenario: Scenario) -> str:
    """SHA-256 of the scenario's canonical JSON (fields in declaration order)."""
    return hashlib.sha256(msgspec.json.encode(scenario)).hexdigest()


def collect(scenario: Scenario, *, driver: str, argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance record of a run of ``scenario`` made now by ``driver``."""
    return {
        "results_schema": RESULTS_SCHEMA,
        "trustpatrol": {"version": _version("trustpatrol"), **_git()},
        "python": platform.python_version(),
        "packages": {name: _version(name) for name in PACKAGES},
        "driver": driver,
        "scenario_sha256": scenario_hash(scenario),
        "scenario": msgspec.to_builtins(scenario),
        "command": list(sys.argv if argv is None else argv),
        "host": socket.gethostname(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def write(out: Path, scenario: Scenario, *, driver: str, argv: list[str] | None = None) -> dict[str, Any]:
    """Write ``provenance.json`` into the run folder ``out``; returns the record."""
    record = collect(scenario, driver=driver, argv=argv)
    out.mkdir(parents=True, exist_ok=True)
    (out / FILE_NAME).write_text(json.dumps(record, indent=2) + "\n")
    return record


def read(folder: Path) -> dict[str, Any]:
    """The provenance record of a run folder.

    Raises:
        ResultsSchemaError: no ``provenance.json``, an unreadable one, or another results schema.
    """
    path = folder / FILE_NAME
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsSchemaError(f"{path}: missing: the folder was not written by trustpatrol "
                                 f"(results schema {RESULTS_SCHEMA}) or is not finished") from None
    except (OSError, ValueError) as err:
        raise ResultsSchemaError(f"{path}: unreadable: {err}") from None
    schema = record.get("results_schema") if isinstance(record, dict) else None
    if schema != RESULTS_SCHEMA:
        raise ResultsSchemaError(f"{path}: results_schema: {schema!r}, this trustpatrol reads schema {RESULTS_SCHEMA}")
    return record
