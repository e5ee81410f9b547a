"""Key expressions: every key of the bus is built and parsed here, and only here.

All keys live under ``reform/<run>/``. See ``protocol/README.md`` for who
publishes and who listens on each. Leaves are named only as ``RobotLeaf`` and
``CoordinatorLeaf`` members; the builders refuse any other leaf.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from reformation.protocol.errors import ProtocolError

ROOT = "reform"
_RUN_RE = re.compile(r"^[A-Za-z0-9_\-]+$")



class RobotLeaf(StrEnum):
    """The leaves under ``reform/<run>/robot/<id>/``: what a robot says, and what it is told."""

    STATE = "state"
    PLAN = "plan"
    GRANT = "grant"
    ACK = "ack"
    ARRIVAL = "arrival"
    RIGHTOFWAY = "rightofway"
    ALIVE = "alive"          # the robot's liveliness token
    MX = "mx"                # its negotiation inbox (negotiated execution): other robots put, only it hears


class CoordinatorLeaf(StrEnum):
    """The leaves under ``reform/<run>/coordinator/``."""

    STATUS = "status"
    START = "start"
    CLOCK = "clock"
    SETUP = "setup"
    EVENT = "event"
    SHUTDOWN = "shutdown"


_ROBOT_LEAVES = frozenset(RobotLeaf)
_COORDINATOR_LEAVES = frozenset(CoordinatorLeaf)

def check_run(run: str) -> str:
    """Return ``run`` if it is a valid run id (letters, digits, ``_`` and ``-``)."""
    if not _RUN_RE.match(run):
        raise ProtocolError(f"run id {run!r}: must be letters, digits, '_' or '-'")
    return run


def run_prefix(run: str) -> str:
    return f"{ROOT}/{check_run(run)}"


def run_all(run: str) -> str:
    """Everything of one run, for the recorder and the dashboard."""
    return f"{run_prefix(run)}/**"


def all_runs() -> str:
    return f"{ROOT}/**"


def _leaf(leaf: str, known: frozenset, role: str) -> str:
    if leaf not in known:
        raise ProtocolError(f"key leaf {leaf!r}: not a {role} leaf (one of {', '.join(sorted(known))})")
    return str(leaf)


def robot_key(run: str, robot: int, leaf: RobotLeaf) -> str:
    if int(robot) < 0:
        raise ProtocolError(f"robot id {robot}: must be >= 0")
    return f"{run_prefix(run)}/robot/{int(robot)}/{_leaf(leaf, _ROBOT_LEAVES, 'robot')}"


def robot_wild(run: str, leaf: RobotLeaf) -> str:
    """One leaf of every robot, e.g. all states."""
    return f"{run_prefix(run)}/robot/*/{_leaf(leaf, _ROBOT_LEAVES, 'robot')}"


def coordinator_key(run: str, leaf: CoordinatorLeaf) -> str:
    return f"{run_prefix(run)}/coordinator/{_leaf(leaf, _COORDINATOR_LEAVES, 'coordinator')}"


@dataclass(frozen=True)
class ParsedKey:
    run: str
    role: str           # "robot" or "coordinator"
    robot: int | None   # robot number for robot keys
    leaf: str


def parse_key(key: str) -> ParsedKey:
    """Split a key expression into run, role, robot number and leaf; ProtocolError if foreign."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise ProtocolError(f"key {key!r}: not a reform key")
    run = parts[1]
    if parts[2] == "robot" and len(parts) == 5:
        try:
            robot = int(parts[3])
        except ValueError:
            raise ProtocolError(f"key {key!r}: robot id {parts[3]!r} is not a number") from None
        return ParsedKey(run, "robot", robot, parts[4])
    if parts[2] == "coordinator" and len(parts) == 4:
        return ParsedKey(run, "coordinator", None, parts[3])
    raise ProtocolError(f"key {key!r}: unknown layout")
