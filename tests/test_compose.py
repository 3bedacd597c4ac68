"""deploy/compose.yaml starts the per-host sub-commands (router, authority, robot) with the files of secure init."""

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


def test_compose_has_certs_router_authority_and_eight_robots_all_of_the_trustpatrol_image() -> None:
    services = _services()
    assert set(services) == {"certs", "router", "authority", *(f"r{i}" for i in range(1, 9))}
    assert {s["image"] for s in services.values()} == {"trustpatrol"}


def test_every_command_is_accepted_by_its_process() -> None:
    services = _services()
    command = services["authority"]["command"]
    assert command[0] == "authority"
    args = build_parser().parse_args(command)
    assert args.router == "tls/router:7447" and args.tls == "/certs/authority"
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


def _mounts(service: dict) -> dict[str, str]:
    """Container path -> host path (relative to deploy/) of a service's volumes."""
    return {v.split(":")[1]: v.split(":")[0] for v in service.get("volumes", [])}


def test_every_process_mounts_only_its_own_certificate_folder_and_connects_over_tls() -> None:
    services = _services()
    for name in ["authority", *(f"r{i}" for i in range(1, 9))]:
        args = build_parser().parse_args(services[name]["command"])
        assert (args.router, args.tls) == ("tls/router:7447", f"/certs/{name}")
        certs = {c: h for c, h in _mounts(services[name]).items() if c.startswith("/certs")}
        assert certs == {f"/certs/{name}": f"../certs/{name}"}
        assert all(v.endswith(":ro") for v in services[name]["volumes"] if "/certs" in v)
    router = services["router"]
    assert router["command"] == ["router", "--config", "/certs/router/router.json5"]  # parsed: the test below
    assert _mounts(router) == {"/certs/router": "../certs/router"}
    assert router["depends_on"] == {"certs": {"condition": "service_completed_successfully"}}


def test_the_certs_service_makes_what_the_others_mount(tmp_path: Path) -> None:
    """Its secure init, run here: the folders the services mount, a router listening on the published port."""
    import json
    import shlex

    import zenoh  # the JSON5 loader only
    from cryptography import x509

    from trustpatrol.cli import main

    services = _services()
    script = services["certs"]["command"][0]
    guard, _, init = script.partition(" || ")
    assert guard == "test -f /certs/ca.pem"  # files already there are kept
    argv = shlex.split(init)
    assert argv[:3] == ["trustpatrol", "secure", "init"] and argv[3] == "/certs"
    assert _mounts(services["certs"]) == {"/certs": "../certs"}
    folder = tmp_path / "certs"
    assert main(["secure", "init", str(folder), *argv[4:]]) == 0
    for name in ["router", "authority", *(f"r{i}" for i in range(1, 9))]:
        assert (folder / name / "cert.pem").is_file(), name
    cert = x509.load_pem_x509_certificate((folder / "router" / "cert.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["router"]  # the host the clients dial: tls/router:7447
    router = build_parser().parse_args([part.replace("/certs", str(folder)) for part in services["router"]["command"]])
    assert router.func.__name__ == "cmd_router" and Path(router.config) == folder / "router" / "router.json5"
    conf = zenoh.Config.from_file(str(folder / "router" / "router.json5"))
    port = services["router"]["ports"][0].split(":")[1]
    assert json.loads(conf.get_json("listen/endpoints")) == [f"tls/0.0.0.0:{port}"]
