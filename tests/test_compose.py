"""deploy/compose.yaml starts the same processes the launcher does, with arguments they accept."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from trustpatrol.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "deploy" / "compose.yaml"


def _services() -> dict:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def test_compose_has_router_authority_and_eight_robots() -> None:
    services = _services()
    assert services["router"]["image"].startswith("eclipse/zenoh")
    assert set(services) == {"router", "authority", *(f"r{i}" for i in range(1, 9))}


def test_every_command_is_accepted_by_its_process() -> None:
    services = _services()
    command = services["authority"]["command"]
    assert command[0] == "authority"
    args = build_parser().parse_args(command)
    assert args.router == "tcp/router:7447"
    scenario = Path(args.scenario.replace("/app/", str(REPO) + "/"))
    assert scenario.exists(), scenario
    for i in range(1, 9):
        command = services[f"r{i}"]["command"]
        assert command[0] == "robot"
        parsed = build_parser().parse_args(command)
        assert parsed.id == f"r{i}" and parsed.deployment == args.deployment and parsed.router == args.router
        assert not hasattr(parsed, "scenario")  # a robot gets its scenario from the authority


def _compose_command() -> list[str] | None:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"],
                                                 capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


@pytest.mark.e2e  # runs docker
@pytest.mark.skipif(_compose_command() is None, reason="no docker compose client on this machine")
def test_docker_compose_config_accepts_the_file() -> None:
    result = subprocess.run([*_compose_command(), "-f", str(COMPOSE), "config", "-q"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
