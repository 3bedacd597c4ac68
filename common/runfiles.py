"""The effective scenario of a run, written once by the launcher and read by every process."""

from __future__ import annotations

from pathlib import Path

import msgspec

from common.config import ConfigError, Scenario, load_scenario


def write_run_scenario(path: Path, scenario: Scenario) -> None:
    """Write ``scenario`` (after every override) as JSON, so all processes run the same one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(scenario), indent=2) + b"\n")


def load_run_scenario(path: Path) -> Scenario:
    """Read a run's ``scenario.json`` (or any scenario TOML)."""
    if path.suffix == ".toml":
        return load_scenario(path)
    try:
        return msgspec.json.decode(path.read_bytes(), type=Scenario)
    except FileNotFoundError as err:
        raise ConfigError(f"{path}: no such scenario file") from err
    except (msgspec.ValidationError, msgspec.DecodeError) as err:
        raise ConfigError(f"{path}: {err}") from err
