"""The shipped ``configs/zenoh/`` files: Zenoh 1.10 takes each, and TLS, mutual TLS and user/password work end to end.

Certificates are made here (``cryptography``) for every test. Every router is a
real ``reform router`` process started with the shipped file; clients are real
Zenoh sessions. The files name certificates relative to the current directory,
so each test runs from a folder holding ``certs/``.
"""

from __future__ import annotations

import contextlib
import datetime
import ipaddress
import json
import shutil
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest
import zenoh

from reformation.protocol.bus import Bus, BusConfig, config_value
from reformation.protocol.endpoints import Endpoint, free_port
from reformation.protocol.errors import BusError
from reformation.protocol.keys import RobotLeaf, robot_key
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState
from reformation.runtime import security
from reformation.runtime.processes import wait_port
from tests.waiting import publish_until

ROOT = Path(__file__).resolve().parents[3]
CONFIGS = ROOT / "configs" / "zenoh"
SMALL = str(ROOT / "scenarios" / "small-crossing.toml")
RUN = "tls1"

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


# -- certificates ---------------------------------------------------------------
def _write(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    path.chmod(0o600)


def make_ca(folder: Path, name: str = "reform test CA"):
    """A self-signed CA: ``ca.pem`` and ``ca.key`` in ``folder``; returns (key, certificate)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    folder.mkdir(parents=True, exist_ok=True)
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    _write(folder / "ca.key", key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                serialization.NoEncryption()))
    _write(folder / "ca.pem", cert.public_bytes(serialization.Encoding.PEM))
    return key, cert


def make_leaf(folder: Path, name: str, common_name: str, ca, hosts: tuple[str, ...] = ()) -> None:
    """``name.pem`` and ``name.key`` signed by ``ca``, for server and client use, naming ``hosts``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ca_key, ca_cert = ca
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    builder = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
               .issuer_name(ca_cert.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                              critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    names = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    if names:
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    _write(folder / f"{name}.key", key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                     serialization.NoEncryption()))
    _write(folder / f"{name}.pem", cert.public_bytes(serialization.Encoding.PEM))


@pytest.fixture
def pki(tmp_path, monkeypatch):
    """``tmp_path/certs/``: a CA, a router certificate for localhost and 127.0.0.1, a client certificate;
    ``tmp_path/rogue/``: the same made by another CA. The test runs from ``tmp_path``."""
    ca = make_ca(tmp_path / "certs")
    make_leaf(tmp_path / "certs", "router", "router", ca, hosts=("localhost", "127.0.0.1"))
    make_leaf(tmp_path / "certs", "client", "robot-0", ca)
    rogue = make_ca(tmp_path / "rogue", "rogue CA")
    make_leaf(tmp_path / "rogue", "client", "robot-0", rogue)
    monkeypatch.chdir(tmp_path)
    return tmp_path


# -- helpers ------------------------------------------------------------------------
class _Router:
    """``reform router --zenoh-config FILE --listen EP`` from the test's folder; stopped by close()."""

    def __init__(self, config: Path, listen: str, cwd: Path):
        self.port = Endpoint.parse(listen).require_port()
        self.proc = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--zenoh-config", str(config),
                                      "--listen", listen], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert wait_port("127.0.0.1", self.port, 30.0, self.proc), self.output()

    def output(self) -> str:
        if self.proc.poll() is None:
            return ""
        return self.proc.stdout.read().decode(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.proc.stdout.close()


def _client(config: Path | str, connect: str, sender: str, timeout_ms: int = 2000) -> Bus:
    """A client with ``config``, connecting to ``connect``; BusError if it cannot join within ``timeout_ms``."""
    doc = json.loads(json.dumps(_as_dict(config)))
    doc.setdefault("connect", {})["timeout_ms"] = timeout_ms
    path = Path(f"{sender}-{uuid.uuid4().hex[:6]}.json5")
    path.write_text(json.dumps(doc))
    return Bus(BusConfig(mode="client", connect=(connect,), config_file=str(path)), RUN, sender)


def _as_dict(config: Path | str) -> dict:
    """A config file as Zenoh reads it (JSON5 comments and all), as plain JSON data."""
    return json.loads(str(zenoh.Config.from_file(str(config))))


def _talks(sender: Bus, receiver: Bus, robot: int = 0) -> bool:
    """True once a state ``sender`` publishes for ``robot`` reaches ``receiver`` (bounded handshake)."""
    got = threading.Event()
    receiver.subscribe(robot_key(RUN, robot, RobotLeaf.STATE), lambda k, m: got.set())
    msg = RobotState(run=RUN, robot=robot, t=0.0, x=1.0, y=1.0, mode=RobotMode.STARTING)
    publish_until(lambda: sender.publish(robot_key(RUN, robot, RobotLeaf.STATE), msg), got.is_set,
                  f"robot {robot}'s state over the shipped config", timeout_s=15.0)
    return True


def _never_arrives(sender: Bus, receiver: Bus, robot: int, wait_s: float = 1.5) -> bool:
    got = threading.Event()
    receiver.subscribe(robot_key(RUN, robot, RobotLeaf.STATE), lambda k, m: got.set())
    msg = RobotState(run=RUN, robot=robot, t=0.0, x=1.0, y=1.0, mode=RobotMode.STARTING)
    for _ in range(int(wait_s / 0.05)):
        sender.publish(robot_key(RUN, robot, RobotLeaf.STATE), msg)
        if got.wait(0.05):
            return False
    return True


# -- tests --------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.json5")))
def test_every_shipped_config_loads_in_zenoh(name):
    conf = zenoh.Config.from_file(str(CONFIGS / name))
    assert config_value(conf, "scouting/multicast/enabled") is False


def test_the_shipped_access_rules_are_the_ones_reform_generates():
    """router-usrpwd-acl.json5 is what ``security.access_control`` writes for robots 0 and 1 of any run."""
    shipped = _as_dict(CONFIGS / "router-usrpwd-acl.json5")["access_control"]
    made = security.access_control(security.ANY_RUN, [0, 1])

    def project(acl):
        return ({r["id"]: (sorted(r["messages"]), r["flows"], r["permission"], r["key_exprs"]) for r in acl["rules"]},
                {s["id"]: s["usernames"] for s in acl["subjects"]},
                {p["id"]: (sorted(p["rules"]), p["subjects"]) for p in acl["policies"]},
                acl["default_permission"], acl["enabled"])

    assert project(shipped) == project(made)


@contextlib.contextmanager
def _tls_router_and_two_clients(router: str, client: str, port: int, pki: Path, hosts=("localhost", "localhost")):
    """The shipped ``router`` config on ``port`` and two clients of it (``client`` config, one per host name)
    that talk to each other; all closed on leaving."""
    hub = _Router(CONFIGS / router, f"tls/127.0.0.1:{port}", pki)
    buses: list[Bus] = []
    try:
        for name, host in zip("ab", hosts):
            buses.append(_client(CONFIGS / client, f"tls/{host}:{port}", name))
        assert _talks(*buses)
        yield
    finally:
        for bus in buses:
            bus.close()
        hub.close()


def test_tls_router_and_client_talk_and_refuse_plain_tcp_and_a_foreign_ca(pki):
    port = free_port()
    with _tls_router_and_two_clients("router-tls.json5", "client-tls.json5", port, pki):
        with pytest.raises(BusError):       # plain TCP to the TLS listener
            Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_ms=1500), RUN, "plain")
        foreign = _as_dict(CONFIGS / "client-tls.json5")
        foreign["transport"]["link"]["tls"]["root_ca_certificate"] = "rogue/ca.pem"
        Path("foreign.json5").write_text(json.dumps(foreign))
        with pytest.raises(BusError):       # a router this CA did not sign is not trusted
            _client("foreign.json5", f"tls/localhost:{port}", "foreign")


def test_mutual_tls_admits_only_clients_with_a_certificate_of_the_ca(pki):
    port = free_port()
    with _tls_router_and_two_clients("router-mtls.json5", "client-mtls.json5", port, pki,
                                     hosts=("localhost", "127.0.0.1")):
        with pytest.raises(BusError):       # TLS but no client certificate
            _client(CONFIGS / "client-tls.json5", f"tls/localhost:{port}", "anonymous")
        rogue = _as_dict(CONFIGS / "client-mtls.json5")
        rogue["transport"]["link"]["tls"].update(connect_certificate="rogue/client.pem",
                                                 connect_private_key="rogue/client.key")
        Path("rogue.json5").write_text(json.dumps(rogue))
        with pytest.raises(BusError):       # a client certificate of another CA
            _client("rogue.json5", f"tls/localhost:{port}", "rogue")


def test_user_password_and_access_rules_of_the_shipped_router(tmp_path, monkeypatch):
    """Robot 0 logs in and publishes its own state; robot 1's is dropped by the router; a wrong password is refused."""
    monkeypatch.chdir(tmp_path)
    Path("passwords.txt").write_text("robot-0:change-me-robot-0\nobserver:watching\n")
    port = free_port()
    router = _Router(CONFIGS / "router-usrpwd-acl.json5", f"tcp/127.0.0.1:{port}", tmp_path)
    buses: list[Bus] = []
    try:
        ep = f"tcp/127.0.0.1:{port}"
        robot0 = _client(CONFIGS / "client-usrpwd.json5", ep, "robot0")
        buses.append(robot0)
        observer = _as_dict(CONFIGS / "client-usrpwd.json5")
        observer["transport"]["auth"]["usrpwd"].update(user="observer", password="watching")
        Path("observer.json5").write_text(json.dumps(observer))
        watcher = _client("observer.json5", ep, "watcher")
        buses.append(watcher)
        assert _talks(robot0, watcher, robot=0)
        assert _never_arrives(robot0, watcher, robot=1)
        observer["transport"]["auth"]["usrpwd"]["password"] = "guess"
        Path("guess.json5").write_text(json.dumps(observer))
        with pytest.raises(BusError):
            _client("guess.json5", ep, "guess")
        with pytest.raises(BusError):
            Bus(BusConfig(mode="client", connect=(ep,), connect_timeout_ms=1500), RUN, "anonymous")
    finally:
        for bus in buses:
            bus.close()
        router.close()


def test_reform_run_over_mutual_tls_with_its_own_credentials_completes(pki):
    """``reform run --zenoh-config run-mtls.json5 --listen tls/...``: every process over mTLS, passwords on top."""
    shutil.copy(CONFIGS / "run-mtls.json5", pki / "run-mtls.json5")
    port = free_port()
    run_id = f"mtls-{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen([sys.executable, "-m", "reformation", "run", SMALL, "--run", run_id, "--speed", "10",
                             "--out", str(pki / "out"), "--json", "--timeout", "80",
                             "--zenoh-config", "run-mtls.json5", "--listen", f"tls/127.0.0.1:{port}"],
                            cwd=pki, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        out, err = proc.communicate(timeout=120)
        text = err.decode(errors="replace")
        assert proc.returncode == 0, text[-3000:]
        summary = json.loads([ln for ln in out.decode().splitlines() if ln.startswith("{")][-1])
        assert summary["complete"] and summary["collisions"] == 0
        assert "bus secured" in text
        assert "without TLS" not in text
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
