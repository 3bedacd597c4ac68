"""The files of ``trustpatrol secure init`` (deploy/secure_init.py), read back with other code than wrote them.

The certificates are checked with ``cryptography``'s RFC 5280 path validation (the CA chain, the validity
window, the extended key usage of each side, the router's names), the router configuration with Zenoh's own
JSON5 loader, the access-control rules against the channel table's grants (common/wire/keys.py), and the
client options of common/runtime/tls.py by what they put in a Zenoh config. No session is opened here.
"""

from __future__ import annotations

import argparse
import base64
import datetime
import ipaddress
import json
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from cryptography.x509.verification import DNSName, IPAddress, PolicyBuilder, Store, VerificationError

from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.runtime.tls import TlsFiles, add_tls_arguments, client_config, tls_from_args
from trustpatrol.common.wire import keys
from trustpatrol.deploy import secure_init
from trustpatrol.deploy.security import access_control

ANY = keys.ANY_RUN


def now() -> datetime.datetime:
    return datetime.datetime.now(datetime.timezone.utc)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> secure_init.Deployment:
    folder = tmp_path_factory.mktemp("init") / "certs"
    return secure_init.init(folder, ["r1", "r2", "r3"], router_hosts=["base.local", "10.77.0.1"],
                            listen=["tls/10.77.0.1:7447"], days=30)


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _cn(cert: x509.Certificate) -> str:
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def _router_json(path: Path) -> dict:
    """The router.json5 as data: JSON once its leading ``//`` comment lines are dropped."""
    return json.loads("\n".join(line for line in path.read_text().splitlines() if not line.startswith("//")))


def test_every_process_has_its_folder_with_private_keys(made: secure_init.Deployment) -> None:
    assert sorted(made.processes) == ["authority", "dashboard", "r1", "r2", "r3", "router"]
    assert stat.S_IMODE(made.folder.stat().st_mode) == 0o700
    for name, folder in made.processes.items():
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            ["ca.pem", "cert.pem", "key.pem", *(["router.json5"] if name == "router" else [])])
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert stat.S_IMODE((folder / "key.pem").stat().st_mode) == 0o600
        assert (folder / "ca.pem").read_bytes() == (made.folder / "ca.pem").read_bytes()
    assert stat.S_IMODE(made.router_config.stat().st_mode) == 0o600
    assert not list(made.folder.rglob("ca.key")) and not list(made.folder.rglob("*ca*key*"))


def test_certificates_name_their_process_and_chain_to_the_deployments_ca(made: secure_init.Deployment) -> None:
    ca = _cert(made.folder / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    store = Store([ca])
    for name in ("authority", "r1", "r2", "r3", "dashboard"):
        cert = _cert(made.processes[name] / "cert.pem")
        assert _cn(cert) == name
        verified = PolicyBuilder().store(store).time(now()).build_client_verifier().verify(cert, [])
        assert verified.chain[-1] == ca  # leaf -> the deployment's CA
        assert list(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == [
            ExtendedKeyUsageOID.CLIENT_AUTH]
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert cert.not_valid_after_utc - cert.not_valid_before_utc == datetime.timedelta(days=30, minutes=5)
        assert cert.not_valid_before_utc <= now() - datetime.timedelta(minutes=4)  # hosts' clocks may differ
        key = serialization.load_pem_private_key((made.processes[name] / "key.pem").read_bytes(), None)
        assert key.public_key().public_numbers() == cert.public_key().public_numbers()
        with pytest.raises(VerificationError):  # a client certificate cannot serve as the router
            PolicyBuilder().store(store).time(now()).build_server_verifier(DNSName("base.local")).verify(cert, [])


def test_the_routers_certificate_names_its_hosts(made: secure_init.Deployment) -> None:
    ca = _cert(made.folder / "ca.pem")
    cert = _cert(made.processes["router"] / "cert.pem")
    assert _cn(cert) == "router"
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["base.local"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.77.0.1")]
    builder = PolicyBuilder().store(Store([ca])).time(now())
    for subject in (DNSName("base.local"), IPAddress(ipaddress.ip_address("10.77.0.1"))):
        builder.build_server_verifier(subject).verify(cert, [])
    with pytest.raises(VerificationError):
        builder.build_server_verifier(DNSName("elsewhere.local")).verify(cert, [])
    with pytest.raises(VerificationError):  # expired at the end of its validity
        PolicyBuilder().store(Store([ca])).time(now() + datetime.timedelta(days=31)).build_server_verifier(
            DNSName("base.local")).verify(cert, [])


def test_another_init_is_another_ca(made: secure_init.Deployment, tmp_path: Path) -> None:
    other = secure_init.init(tmp_path / "other", ["r1"])
    theirs = _cert(other.processes["r1"] / "cert.pem")
    assert _cn(theirs) == "r1"
    with pytest.raises(VerificationError):
        PolicyBuilder().store(Store([_cert(made.folder / "ca.pem")])).time(now()).build_client_verifier().verify(
            theirs, [])


def test_router_config_loads_in_zenoh_and_is_mutual_tls_only(made: secure_init.Deployment) -> None:
    import zenoh  # the JSON5 loader only; no session is opened

    conf = zenoh.Config.from_file(str(made.router_config))
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/10.77.0.1:7447"]
    assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    loaded, written = json.loads(conf.get_json("access_control")), _router_json(made.router_config)["access_control"]
    assert loaded["rules"] == written["rules"] and loaded["policies"] == written["policies"]
    assert [(s["id"], s["cert_common_names"]) for s in loaded["subjects"]] == [
        (s["id"], s["cert_common_names"]) for s in written["subjects"]]  # Zenoh adds its defaults (None)
    tls = _router_json(made.router_config)["transport"]["link"]["tls"]
    router = made.processes["router"]
    assert base64.b64decode(tls["root_ca_certificate_base64"]) == (router / "ca.pem").read_bytes()
    assert base64.b64decode(tls["listen_certificate_base64"]) == (router / "cert.pem").read_bytes()
    assert base64.b64decode(tls["listen_private_key_base64"]) == (router / "key.pem").read_bytes()


def test_router_rules_are_the_channel_tables_grants_keyed_on_certificate_names(
        made: secure_init.Deployment) -> None:
    acl = _router_json(made.router_config)["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["s_r2"] == {"id": "s_r2", "cert_common_names": ["r2"]}  # by certificate, not by login
    assert sorted(s["cert_common_names"][0] for s in subjects.values()) == [
        "authority", "dashboard", "r1", "r2", "r3"]
    rules = {r["id"]: r for r in acl["rules"]}
    any_run = f"{keys.PREFIX}/*"
    assert rules["egress_run"]["key_exprs"] == [f"{any_run}/**"]
    for rid in ("r1", "r2", "r3"):
        put = rules[f"{rid}_put"]
        assert put["flows"] == ["ingress"] and put["messages"] == ["put", "delete"]
        assert put["key_exprs"] == keys.publications(ANY, rid)
        assert all(k.startswith(f"{any_run}/from/{rid}/") for k in put["key_exprs"])  # only as itself
        assert f"{any_run}/from/{rid}/visit" in put["key_exprs"]
        assert f"{any_run}/from/{rid}/to/authority/resend" in put["key_exprs"]
        assert rules[f"{rid}_token"]["key_exprs"] == [f"{any_run}/alive/{rid}"]
        assert rules[f"{rid}_query"]["key_exprs"] == [f"{any_run}/authority/trust", f"{any_run}/authority/assist"]
        assert f"{rid}_serve" not in rules and f"{rid}_liveliness" not in rules
    assert rules["authority_serve"]["key_exprs"] == [f"{any_run}/authority/trust", f"{any_run}/authority/assist"]
    assert set(rules["authority_serve"]["messages"]) == {"declare_queryable", "reply"}
    assert rules["authority_liveliness"]["key_exprs"] == [f"{any_run}/alive/*"]
    assert f"{any_run}/from/authority/control" in rules["authority_put"]["key_exprs"]
    assert not any("control" in k for rid in ("r1", "r2", "r3") for k in rules[f"{rid}_put"]["key_exprs"])
    # the observer only listens
    assert sorted(r for r in rules if r.startswith("dashboard_")) == ["dashboard_liveliness", "dashboard_subscribe"]
    assert rules["dashboard_subscribe"]["messages"] == ["declare_subscriber"]
    policies = {p["id"]: p for p in acl["policies"]}
    assert policies["p_r2"] == {"id": "p_r2", "subjects": ["s_r2"],
                                "rules": ["egress_run", "r2_put", "r2_subscribe", "r2_query", "r2_token"]}


def test_a_run_of_one_strategy_grants_only_what_it_hears() -> None:
    central = {r["id"]: r for r in access_control("run-1", ["r1"], policy=policy_for("central"))["rules"]}
    assert central["r1_subscribe"]["key_exprs"] == keys.subscriptions("run-1", "r1", policy_for("central"))
    assert keys.all_from("run-1", "visit") not in central["r1_subscribe"]["key_exprs"]
    any_strategy = {r["id"]: r for r in access_control("run-1", ["r1"])["rules"]}
    assert keys.all_from("run-1", "visit") in any_strategy["r1_subscribe"]["key_exprs"]  # local monitors hear it


def test_an_existing_folder_is_refused_unless_forced(made: secure_init.Deployment, tmp_path: Path) -> None:
    folder = tmp_path / "certs"
    first = secure_init.init(folder, ["r1", "r2", "r3"])
    old = (first.processes["r1"] / "cert.pem").read_bytes()
    with pytest.raises(secure_init.SecureInitError, match="exists and is not empty.*--force"):
        secure_init.init(folder, ["r1"])
    assert (first.processes["r1"] / "cert.pem").read_bytes() == old
    (folder / "notes.txt").write_text("mine")
    again = secure_init.init(folder, ["r1"], force=True)
    assert (again.processes["r1"] / "cert.pem").read_bytes() != old
    assert not (folder / "r3").exists()  # the earlier init's robot folders go
    assert (folder / "notes.txt").read_text() == "mine"  # what is not ours stays
    assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == ["authority", "dashboard", "r1", "router"]
    assert sorted(secure_init.existing(folder).processes) == ["authority", "dashboard", "r1", "router"]


@pytest.mark.parametrize(("spec", "robots"), [
    ("r1..r4", ["r1", "r2", "r3", "r4"]), ("r1,r2,r5", ["r1", "r2", "r5"]), ("r1..3", ["r1", "r2", "r3"]),
    ("r1..r2,r7", ["r1", "r2", "r7"]), ("r9..r11", ["r9", "r10", "r11"]), (" r1 , r2 ", ["r1", "r2"])])
def test_robot_lists(spec: str, robots: list[str]) -> None:
    assert secure_init.parse_robots(spec) == robots


@pytest.mark.parametrize(("spec", "problem"), [
    ("", "no robot id"), ("r4..r1", "runs backwards"), ("r1,r1", "repeated"), ("r1..r3,r2", "repeated"),
    ("r*", "forbidden character"), ("@r1", "must not start")])
def test_bad_robot_lists(spec: str, problem: str) -> None:
    with pytest.raises(secure_init.SecureInitError, match=problem):
        secure_init.parse_robots(spec)


def test_bad_requests_are_one_line_errors(tmp_path: Path) -> None:
    for kwargs, problem in (({"robots": ["authority"]}, "used twice or reserved"),
                            ({"robots": ["router"]}, "reserved"),
                            ({"robots": ["r1"], "listen": ["tcp/0.0.0.0:7447"]}, "tls/HOST:PORT only"),
                            ({"robots": ["r1"], "router_hosts": []}, "at least one"),
                            ({"robots": ["r1"], "router_hosts": ["bad host"]}, "neither an IP address"),
                            ({"robots": ["r1"], "days": 0}, "days must be positive")):
        with pytest.raises(secure_init.SecureInitError, match=problem) as err:
            secure_init.init(tmp_path / "x", **kwargs)
        assert "\n" not in str(err.value)
    assert not (tmp_path / "x").exists()  # nothing written for a bad request


def test_the_cli_writes_the_files_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    from trustpatrol.cli import main

    folder = tmp_path / "certs"
    assert main(["secure", "init", str(folder), "--robots", "r1..r2", "--router-host", "base.local"]) == 0
    out = capsys.readouterr().out
    assert f"{folder}/r2/" in out and "base.local" in out
    san = _cert(folder / "router" / "cert.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert san.value.get_values_for_type(x509.DNSName) == ["base.local"]
    assert main(["secure", "init", str(folder), "--robots", "r1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and is not empty" in err
    assert main(["secure", "init", str(folder), "--robots", "r3..r1", "--force"]) == 2
    assert "runs backwards" in capsys.readouterr().err
    assert main(["secure", "init", str(folder), "--robots", "r1", "--force"]) == 0
    assert not (folder / "r2").exists()
    default = _cert(folder / "router" / "cert.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert default.value.get_values_for_type(x509.DNSName) == ["localhost"]
    assert default.value.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]


def _tls_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_tls_arguments(parser)
    return parser.parse_args(list(argv))


def test_tls_options_name_the_three_files(made: secure_init.Deployment) -> None:
    r1 = made.processes["r1"]
    assert tls_from_args(_tls_args()) is None
    assert tls_from_args(_tls_args("--tls", str(r1))) == TlsFiles(r1 / "ca.pem", r1 / "cert.pem", r1 / "key.pem")
    split = _tls_args("--cert", str(r1 / "cert.pem"), "--key", str(r1 / "key.pem"), "--ca", str(r1 / "ca.pem"))
    assert tls_from_args(split) == tls_from_args(_tls_args("--tls", str(r1)))
    for argv, problem in (((("--tls", str(r1), "--cert", str(r1 / "cert.pem"))), "not both"),
                          (("--cert", str(r1 / "cert.pem")), "need --key, --ca too"),
                          (("--tls", str(r1.parent / "r9")), "r9/ca.pem: cannot read the TLS CA certificate")):
        with pytest.raises(ValueError, match=problem):
            tls_from_args(_tls_args(*argv))


def test_client_config_sets_mutual_tls_on_a_tls_endpoint(made: secure_init.Deployment) -> None:
    files = made.tls("r2")
    conf = client_config("tls/base.local:7447", files)
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert (tls["root_ca_certificate"], tls["connect_certificate"], tls["connect_private_key"]) == (
        str(files.ca), str(files.cert), str(files.key))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/base.local:7447"]
    assert json.loads(conf.get_json("mode")) == "client"
    plain = client_config("tcp/127.0.0.1:7447")
    assert json.loads(plain.get_json("transport/link/tls"))["connect_certificate"] is None
    with pytest.raises(ValueError, match="must be tls/HOST:PORT"):
        client_config("tcp/base.local:7447", files)
    with pytest.raises(ValueError, match="needs this process's certificate"):
        client_config("tls/base.local:7447")


def test_the_router_listens_where_its_file_says_unless_told_otherwise(made: secure_init.Deployment,
                                                                      tmp_path: Path) -> None:
    from trustpatrol.deploy.router import RouterConfigError, router_config

    conf, listen = router_config(None, str(made.router_config))
    assert listen == ["tls/10.77.0.1:7447"] and json.loads(conf.get_json("listen/endpoints")) == listen
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"  # the file is the base
    conf, listen = router_config(["tls/127.0.0.1:17447"], str(made.router_config))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/127.0.0.1:17447"]
    with pytest.raises(RouterConfigError, match="no listen endpoint"):
        router_config(None, None)
    bare = tmp_path / "bare.json5"
    bare.write_text('{"mode": "router"}')  # Zenoh's default would listen on every interface: not taken
    with pytest.raises(RouterConfigError, match=f"{bare}: no listen endpoint"):
        router_config(None, str(bare))
    broken = tmp_path / "broken.json5"
    broken.write_text('{"mode": "router", "listen": ')
    with pytest.raises(RouterConfigError, match=f"{broken}: not a Zenoh configuration"):
        router_config(None, str(broken))


def test_a_secure_run_on_an_incomplete_folder_fails_before_writing(tmp_path: Path, capsys) -> None:
    from trustpatrol.cli import main

    certs = tmp_path / "certs"
    secure_init.init(certs, ["r1", "r2"])  # the museum has eight robots
    out = tmp_path / "run"
    assert main(["run", "--secure", str(certs), "--router", "tls/127.0.0.1:9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no certificate folder for r3, r4, r5, r6, r7, r8" in err and err.count("\n") == 1
    assert main(["run", "--secure", str(certs), "--router", "tcp/127.0.0.1:9", "--out", str(out)]) == 2
    assert "a secure run connects over mutual TLS" in capsys.readouterr().err
    assert not out.exists()
