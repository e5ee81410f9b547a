"""Who may join a run's bus and what each identity may publish there.

Without this any process that reaches a run's router can forge a robot's plan
or a Shutdown. Zenoh enforces everything here in the router: user/password
authentication (one generated password per identity), access control (default
deny: each role may put only its own keys, observers only listen) and a closed
admin space. The documents are plain data built by pure functions;
:func:`write_run_security` is the one edge that writes them, privately, to disk,
together with each robot's own signing key and the table of their public keys
(negotiated execution: robots sign what they put into each other's inboxes).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from reformation.protocol import keys

COORDINATOR = "coordinator"
RECORDER = "recorder"
OBSERVER = "observer"      # the dashboard, or any tool that only watches
LAUNCHER = "launcher"      # `reform run` itself: hears the coordinator's status and shutdown
OBSERVERS = (RECORDER, OBSERVER, LAUNCHER)
ROBOT_KEYS_FILE = "robot-keys.json"    # robot number -> public key (hex): what every robot checks its inbox with
ANY_RUN = "*"              # in a config shipped for multi-host runs: rules that hold for every run id

# Zenoh ACL message kinds (zenoh 1.10).
READ = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")
EVERYTHING = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
              "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")

ROBOT_SAYS = (keys.RobotLeaf.STATE, keys.RobotLeaf.ACK, keys.RobotLeaf.ARRIVAL, keys.RobotLeaf.RIGHTOFWAY)
ROBOT_HEARS = (keys.RobotLeaf.PLAN, keys.RobotLeaf.GRANT, keys.RobotLeaf.MX)
COORDINATOR_TELLS = (keys.RobotLeaf.PLAN, keys.RobotLeaf.GRANT)   # what it puts under every robot's number
ROBOT_TELLS = (keys.RobotLeaf.MX,)   # what a robot may put under every robot's number: the negotiation inboxes
LIVELINESS_READ = ("declare_liveliness_subscriber", "liveliness_query")
COORDINATOR_HEARS = (keys.RobotLeaf.STATE, keys.RobotLeaf.ACK, keys.RobotLeaf.ARRIVAL, keys.RobotLeaf.ALIVE)


def robot_user(robot: int) -> str:
    """The identity (Zenoh user name, certificate common name) of robot ``robot``."""
    return f"robot-{int(robot)}"


def robot_signing_file(robot: int | str) -> str:
    """The file name of robot ``robot``'s private signing key (``{id}`` gives the template)."""
    return f"robot-{robot}-signing.pem"


def identities(robots: Iterable[int]) -> list[str]:
    """Every identity of a run: coordinator, observers, then one per robot."""
    return [COORDINATOR, *OBSERVERS, *(robot_user(n) for n in robots)]


def _prefix(run: str) -> str:
    return f"{keys.ROOT}/{ANY_RUN}" if run == ANY_RUN else keys.run_prefix(run)


def _rule(rule_id: str, messages: Iterable[str], key_exprs: Iterable[str], flow: str = "ingress") -> dict:
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow",
            "key_exprs": list(key_exprs)}


def access_control(run: str, robots: Iterable[int], *, subject_field: str = "usernames") -> dict:
    """The router's ``access_control`` section for ``run`` (or :data:`ANY_RUN`) and robots ``robots``.

    Default deny. Ingress (what a process sends to the router) is what matters:
    robot N may put its state, ack, arrival and right-of-way and declare its
    liveliness token, put into any robot's negotiation inbox ``robot/*/mx`` (one
    rule, not one per pair: a robot putting into its own inbox gains nothing),
    listen to its plan, its grant, its own inbox and the coordinator, and watch
    every robot's liveliness token (negotiated execution: a robot learns of a
    neighbour's death without a central party; it hears no other robot's data);
    the coordinator may put under ``coordinator/**`` and on every robot's plan
    and grant, answer queries on ``coordinator/**`` and listen to the robots;
    recorder, dashboard and launcher may only listen. Egress (what the router
    forwards) is open under ``reform/**``: a process gets what it may ask for.
    Anything else, the admin space ``@/**`` included, is denied.
    ``subject_field`` is ``usernames`` (user/password) or ``cert_common_names`` (mutual TLS).
    """
    p = _prefix(run)
    robots = sorted({int(n) for n in robots})
    rules = [
        _rule("egress", EVERYTHING, [f"{keys.ROOT}/**"], flow="egress"),
        _rule("coordinator-says", ["put"],
              [f"{p}/coordinator/**", *(f"{p}/robot/*/{leaf}" for leaf in COORDINATOR_TELLS)]),
        _rule("coordinator-answers", ["declare_queryable", "reply"], [f"{p}/coordinator/**"]),
        _rule("coordinator-hears", READ,
              [f"{p}/coordinator/**", *(f"{p}/robot/*/{leaf}" for leaf in COORDINATOR_HEARS)]),
        _rule("observers-hear", READ, [f"{keys.ROOT}/**"]),
        _rule("robots-hear-the-coordinator", READ, [f"{p}/coordinator/**"]),
        _rule("robots-tell-robots", ["put"], [f"{p}/robot/*/{leaf}" for leaf in ROBOT_TELLS]),
        _rule("robots-sense-robots", LIVELINESS_READ, [f"{p}/robot/*/{keys.RobotLeaf.ALIVE}"]),
    ]
    subjects = [{"id": COORDINATOR, subject_field: [COORDINATOR]},
                {"id": "observers", subject_field: list(OBSERVERS)}]
    policies = [{"id": COORDINATOR, "subjects": [COORDINATOR],
                 "rules": ["egress", "coordinator-says", "coordinator-answers", "coordinator-hears"]},
                {"id": "observers", "subjects": ["observers"], "rules": ["egress", "observers-hear"]}]
    for n in robots:
        user = robot_user(n)
        rules.append(_rule(f"{user}-says", ["put", "liveliness_token"],
                           [f"{p}/robot/{n}/{leaf}" for leaf in (*ROBOT_SAYS, keys.RobotLeaf.ALIVE)]))
        rules.append(_rule(f"{user}-hears", READ, [f"{p}/robot/{n}/{leaf}" for leaf in ROBOT_HEARS]))
        subjects.append({"id": user, subject_field: [user]})
        policies.append({"id": user, "subjects": [user],
                         "rules": ["egress", "robots-hear-the-coordinator", "robots-tell-robots",
                                   "robots-sense-robots", f"{user}-says", f"{user}-hears"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def closed_adminspace() -> dict:
    """The ``adminspace`` section: off (the ACL denies ``@/**`` as well)."""
    return {"enabled": False, "permissions": {"read": False, "write": False}}


def router_overlay(dictionary_file: str | os.PathLike, acl: dict) -> dict:
    """What a secured router adds to its config: the password dictionary, the ACL, no admin space."""
    return {"transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary_file)}}},
            "adminspace": closed_adminspace(), "access_control": acl}


def client_overlay(user: str, password: str) -> dict:
    """What a process adds to its config to log in as ``user``."""
    return {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}


def new_passwords(users: Iterable[str]) -> dict[str, str]:
    """A fresh random password per user (URL-safe: no ``:`` to break the dictionary file)."""
    return {u: secrets.token_urlsafe(24) for u in users}


def dictionary(passwords: Mapping[str, str]) -> str:
    """Zenoh's ``dictionary_file`` text: ``user:password`` per line."""
    for user, pw in passwords.items():
        if ":" in user or ":" in pw or "\n" in user + pw:
            raise ValueError(f"user {user!r}: ':' and newlines cannot appear in a Zenoh password dictionary")
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())


def merged(base: Mapping, overlay: Mapping) -> dict:
    """``base`` with ``overlay`` laid over it, nested dicts merged key by key (neither is changed)."""
    out = dict(base)
    for k, v in overlay.items():
        out[k] = merged(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


@dataclass(frozen=True)
class RunSecurity:
    """The files of one run's credential set, all in one private directory."""

    directory: Path
    router: Path                      # the router's config (password dictionary and ACL in the same folder)
    clients: dict[str, Path]          # identity -> that process's config
    peer_keys: Path | None = None     # robot number -> public key (JSON, protocol.signing.load_peer_keys)

    def config(self, identity: str) -> Path:
        return self.clients[identity]

    def robot_signing_key(self, robot: int) -> Path:
        """Robot ``robot``'s private signing key (PEM; ``protocol.signing.load_signer``)."""
        return self.directory / robot_signing_file(int(robot))

    def robot_signing_template(self) -> str:
        """The robots' signing-key path with ``{id}`` for the robot number (as :meth:`robot_template`)."""
        return str(self.directory / robot_signing_file("{id}"))

    def robot_template(self) -> str:
        """The robots' config path with ``{id}`` for the robot number (``reform fleet`` fills it in)."""
        return str(self.directory / "robot-{id}.json5")


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path``, readable by the owner only (0600), never following a symlink."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def write_robot_keys(directory: Path, robots: Iterable[int]) -> Path:
    """Each robot's own Ed25519 key (``robot-<n>-signing.pem``, 0600) and the table of their public halves
    (``robot-keys.json``), in ``directory``; returns the table's path. A key already there is kept, so a
    second call (a run that moved its port) leaves robots that hold one with a valid table."""
    from reformation.protocol.signing import load_signer, new_signing_key, peer_keys_json

    publics = {}
    for n in sorted({int(r) for r in robots}):
        path = Path(directory) / robot_signing_file(n)
        publics[n] = (load_signer(path) if path.exists() else new_signing_key(path)).public_hex
    table = Path(directory) / ROBOT_KEYS_FILE
    _write_private(table, peer_keys_json(publics))
    return table


def write_run_security(directory: Path, run: str, robots: Iterable[int], *, router_base: Mapping,
                       client_base: Mapping, robot_keys: bool = True) -> RunSecurity:
    """Generate and write a run's credentials: a 0700 directory holding 0600 files.

    ``router_base`` and ``client_base`` are the Zenoh config documents (nested
    dicts: mode, endpoints, lease ...) that the secured ones are laid over. With
    ``robot_keys`` also every robot's signing key and the public-key table
    (:func:`write_robot_keys`).
    """
    import json

    robots = list(robots)
    directory = Path(directory)
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    passwords = new_passwords(identities(robots))
    dict_file = directory / "passwords.txt"
    _write_private(dict_file, dictionary(passwords))
    router = directory / "router.json5"
    _write_private(router, json.dumps(merged(router_base, router_overlay(dict_file.resolve(),
                                                                        access_control(run, robots)))))
    clients = {}
    for user, pw in passwords.items():
        path = directory / f"{user}.json5"
        _write_private(path, json.dumps(merged(client_base, client_overlay(user, pw))))
        clients[user] = path
    peer_keys = write_robot_keys(directory, robots) if robot_keys else None
    return RunSecurity(directory, router, clients, peer_keys)
