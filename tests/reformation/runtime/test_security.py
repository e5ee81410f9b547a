"""The pure parts of bus security (rules, dictionaries, files) and the command-line checks around them.

The rules are enforced by Zenoh itself in ``test_security_run.py`` and
``test_security_configs.py``; here: their shape, the private files, and that
bad bus options exit 2 with one line and no traceback.
"""

from __future__ import annotations

import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from reformation.protocol.bus import BusConfig, config_document
from reformation.protocol.endpoints import free_port
from reformation.runtime import security
from reformation.runtime.processes import wait_port

ROOT = Path(__file__).resolve().parents[3]
SMALL = str(ROOT / "scenarios" / "small-crossing.toml")


def _rules_of(acl: dict, subject: str) -> list[dict]:
    policy = next(p for p in acl["policies"] if p["subjects"] == [subject])
    by_id = {r["id"]: r for r in acl["rules"]}
    return [by_id[r] for r in policy["rules"]]


def _allowed(acl: dict, subject: str, message: str, flow: str = "ingress") -> set[str]:
    return {k for r in _rules_of(acl, subject) if message in r["messages"] and flow in r["flows"]
            for k in r["key_exprs"]}


def test_each_robot_may_put_only_its_own_leaves_and_the_inboxes_and_never_a_plan():
    acl = security.access_control("r1", range(3))
    assert acl["default_permission"] == "deny" and acl["enabled"]
    assert _allowed(acl, "robot-1", "put") == {*(f"reform/r1/robot/1/{leaf}"
                                                 for leaf in ("state", "ack", "arrival", "rightofway", "alive")),
                                               "reform/r1/robot/*/mx"}
    assert _allowed(acl, "robot-1", "liveliness_token") >= {"reform/r1/robot/1/alive"}
    assert _allowed(acl, "robot-1", "declare_subscriber") == {"reform/r1/robot/1/plan", "reform/r1/robot/1/grant",
                                                              "reform/r1/robot/1/mx", "reform/r1/coordinator/**"}
    assert not any("mx" in k for k in _allowed(acl, "coordinator", "put"))      # only robots talk to robots
    assert "reform/r1/robot/*/alive" in _allowed(acl, "robot-1", "declare_liveliness_subscriber")   # deaths
    assert "reform/r1/robot/*/alive" in _allowed(acl, "robot-1", "liveliness_query")
    assert not _allowed(acl, "robot-1", "declare_queryable") and not _allowed(acl, "robot-1", "reply")


def test_the_coordinator_puts_its_keys_and_the_robots_commands_and_observers_only_listen():
    acl = security.access_control("r1", range(2))
    assert _allowed(acl, "coordinator", "put") == {"reform/r1/coordinator/**", "reform/r1/robot/*/plan",
                                                    "reform/r1/robot/*/grant"}
    assert _allowed(acl, "coordinator", "declare_queryable") == {"reform/r1/coordinator/**"}
    for message in ("put", "delete", "reply", "declare_queryable", "liveliness_token"):
        assert not _allowed(acl, "observers", message), message
    assert _allowed(acl, "observers", "declare_subscriber") == {"reform/**"}
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert subjects["observers"] == ["recorder", "observer", "launcher"]
    # nothing anywhere names the admin space
    assert "@" not in json.dumps(acl)


def test_rules_for_any_run_and_for_certificate_names():
    acl = security.access_control(security.ANY_RUN, [4], subject_field="cert_common_names")
    assert "reform/*/robot/4/state" in _allowed(acl, "robot-4", "put")
    assert {"id": "robot-4", "cert_common_names": ["robot-4"]} in acl["subjects"]
    with pytest.raises(Exception, match="run id"):
        security.access_control("no spaces", [0])


def test_dictionary_and_passwords():
    pw = security.new_passwords(["a", "b"])
    assert pw.keys() == {"a", "b"} and pw["a"] != pw["b"] and len(pw["a"]) >= 24
    assert security.dictionary({"a": "x", "b": "y"}) == "a:x\nb:y\n"
    with pytest.raises(ValueError, match="user 'a:b'"):
        security.dictionary({"a:b": "x"})


def test_merged_lays_nested_sections_over_without_touching_either():
    base = {"transport": {"link": {"tx": {"lease": 4000}}}, "mode": "client"}
    over = {"transport": {"auth": {"usrpwd": {"user": "u"}}}, "mode": "peer"}
    out = security.merged(base, over)
    assert out == {"transport": {"link": {"tx": {"lease": 4000}}, "auth": {"usrpwd": {"user": "u"}}}, "mode": "peer"}
    assert base == {"transport": {"link": {"tx": {"lease": 4000}}}, "mode": "client"}


def test_written_credentials_are_private_and_load_in_zenoh(tmp_path):
    router = config_document(BusConfig(mode="router", listen=("tcp/127.0.0.1:7999",)))
    client = config_document(BusConfig(mode="client", connect=("tcp/127.0.0.1:7999",)))
    sec = security.write_run_security(tmp_path / "z", "r1", range(2), router_base=router, client_base=client)
    assert stat.S_IMODE(sec.directory.stat().st_mode) == 0o700
    files = list(sec.directory.iterdir())
    # router + passwords, 4 roles, 2 robots' configs, their 2 signing keys and the table of public keys
    assert len(files) == 2 + 4 + 2 + 2 + 1 and all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)
    conf = zenoh.Config.from_file(str(sec.router))
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"
    assert json.loads(conf.get_json("adminspace/enabled")) is False
    dict_file = Path(json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")))
    users = dict(line.split(":", 1) for line in dict_file.read_text().splitlines())
    robot = zenoh.Config.from_file(sec.robot_template().replace("{id}", "1"))
    assert json.loads(robot.get_json("transport/auth/usrpwd/user")) == "robot-1"
    assert json.loads(robot.get_json("transport/auth/usrpwd/password")) == users["robot-1"]
    assert json.loads(robot.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(robot.get_json("transport/link/tx/lease")) == BusConfig().lease_ms   # the bus defaults came along


def test_each_robot_gets_its_own_signing_key_and_the_table_of_all_public_keys(tmp_path):
    from reformation.protocol.signing import load_peer_keys, load_signer

    base = config_document(BusConfig(mode="client", connect=("tcp/127.0.0.1:7999",)))
    sec = security.write_run_security(tmp_path / "z", "r1", [0, 1, 4], router_base=base, client_base=base)
    publics = load_peer_keys(sec.peer_keys)
    assert publics.keys() == {0, 1, 4} and len(set(publics.values())) == 3
    for n in (0, 1, 4):
        assert load_signer(sec.robot_signing_key(n)).public_hex == publics[n]
        assert sec.robot_signing_template().replace("{id}", str(n)) == str(sec.robot_signing_key(n))
    again = security.write_run_security(tmp_path / "z", "r1", [0, 1, 4], router_base=base, client_base=base)
    assert load_peer_keys(again.peer_keys) == publics           # written again: the robots' keys are kept
    bare = security.write_run_security(tmp_path / "b", "r1", [0], router_base=base, client_base=base,
                                       robot_keys=False)
    assert bare.peer_keys is None and not list(bare.directory.glob("*signing*"))


def _reform(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reformation", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("args, words", [
    (["run", SMALL, "--listen", "tcp/127.0.0.1:0"], "--listen"),
    (["run", SMALL, "--listen", "tcp/127.0.0.1"], "--listen"),
    (["run", SMALL, "--listen", "tcp/127.0.0.1:7447", "--connect", "tcp/127.0.0.1:7447"], "--listen"),
    (["run", SMALL, "--listen", "tcp/127.0.0.1:7447", "--port", "7448"], "--port"),
    (["run", SMALL, "--zenoh-config", "/nonexistent/z.json5"], "--zenoh-config"),
    (["run", SMALL, "--mode", "peer"], "--mode"),
    (["router", "--zenoh-config", "/nonexistent/z.json5"], "--zenoh-config"),
    (["fleet", "--ids", "0-1", "--run", "r", "--scenario", SMALL, "--connect", "tcp/127.0.0.1:7447",
      "--zenoh-config", "/nonexistent/robot-{id}.json5"], "/nonexistent/robot-0.json5"),
    (["fleet", "--ids", "0", "--run", "r", "--scenario", SMALL, "--connect", "tcp/127.0.0.1:7447",
      "--listen", "tcp/127.0.0.1:0"], "--listen"),
    (["credentials", "/nonexistent/creds", "--robots", "0-2"], "--connect"),
])
@pytest.mark.processes
def test_bad_bus_options_exit_2_naming_them(args, words):
    done = _reform(*args)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], done.stderr


@pytest.mark.processes
def test_router_listening_beyond_loopback_without_tls_warns_in_one_line():
    port = free_port("0.0.0.0")
    proc = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--listen", f"tcp/0.0.0.0:{port}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=15)
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and f"tcp/0.0.0.0:{port}" in warnings[0] and "without TLS" in warnings[0], err
    assert proc.returncode == 0


def test_loopback_and_tls_listeners_do_not_warn():
    from reformation.protocol.bus import exposed_plaintext, plaintext_warning

    assert plaintext_warning("x", ["tcp/127.0.0.1:7447", "tcp/[::1]:1", "tls/0.0.0.0:7447", "quic/[::]:7447",
                                   "unixsock-stream//tmp/z.sock", "tcp/localhost:2"]) is None
    assert exposed_plaintext(["tcp/0.0.0.0:1", "tcp/[::]:1", "tcp/hub.example:1", "udp/10.0.0.1:1#iface=eth0",
                              "tcp/127.0.0.1:1"]) == ["tcp/0.0.0.0:1", "tcp/[::]:1", "tcp/hub.example:1",
                                                      "udp/10.0.0.1:1#iface=eth0"]


@pytest.mark.processes
def test_reform_credentials_writes_a_multi_host_set(tmp_path):
    where = tmp_path / "creds"
    done = _reform("credentials", str(where), "--robots", "0-2,5", "--connect", "tcp/hub.example:7447",
                   "--listen", "tcp/127.0.0.1:7447")
    assert done.returncode == 0, done.stderr
    assert {f.name for f in where.iterdir()} == {"router.json5", "passwords.txt", "coordinator.json5",
                                                 "recorder.json5", "observer.json5", "launcher.json5",
                                                 "robot-0.json5", "robot-1.json5", "robot-2.json5", "robot-5.json5",
                                                 "coordinator-signing.pem", "coordinator-key.txt", "robot-keys.json",
                                                 *(f"robot-{n}-signing.pem" for n in (0, 1, 2, 5))}
    from reformation.protocol.signing import load_signer

    public = (where / "coordinator-key.txt").read_text().strip()
    assert (load_signer(where / "coordinator-signing.pem").public_hex == public
            and f"--coordinator-key {public}" in done.stdout)
    acl = json.loads(zenoh.Config.from_file(str(where / "router.json5")).get_json("access_control"))
    assert "reform/*/robot/5/state" in _allowed(acl, "robot-5", "put")
    again = _reform("credentials", str(where), "--robots", "0", "--connect", "tcp/hub.example:7447")
    assert again.returncode == 2 and "never overwritten" in again.stderr


def test_a_failed_child_is_one_line_with_its_exception_and_log_path_never_a_traceback(tmp_path):
    from reformation.runtime.processes import failure_line, last_words

    log = tmp_path / "robot-3.log"
    log.write_text("2026-12-15 robot-3 INFO starting\nTraceback (most recent call last):\n"
                   '  File "/x/agents/rightofway.py", line 9, in tick\n    dt = 1 / hz\n'
                   "ZeroDivisionError: division by zero\n")
    line = failure_line("robot-3", 1, log)
    assert line == f"robot-3 exited with status 1: ZeroDivisionError: division by zero (full log: {log})"
    assert failure_line("robot-3", -9, log, " (not restarted)").startswith(
        "robot-3 exited with signal SIGKILL (not restarted): ZeroDivisionError")
    log.write_text("reform: error: scenario x.toml: [map] size: must be positive\n\n")
    assert last_words(log) == "reform: error: scenario x.toml: [map] size: must be positive"
    assert failure_line("coordinator", 2, None) == "coordinator exited with status 2 (no log kept)"
    log.write_text("x" * 500)
    assert len(last_words(log)) == 200
