"""Key expressions: every key of the bus is built and parsed here, and only here.

All keys live under ``reform/<run>/``. See ``protocol/README.md`` for who
publishes and who listens on each.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from reformation.protocol.errors import ProtocolError

ROOT = "reform"
_RUN_RE = re.compile(r"^[A-Za-z0-9_\-]+$")

# Leaf names, one place.
ROBOT_STATE = "state"
ROBOT_PLAN = "plan"
ROBOT_GRANT = "grant"
ROBOT_ACK = "ack"
ROBOT_ARRIVAL = "arrival"
ROBOT_RIGHTOFWAY = "rightofway"
ROBOT_ALIVE = "alive"
COORD_STATUS = "status"
COORD_START = "start"
COORD_CLOCK = "clock"
COORD_SETUP = "setup"
COORD_EVENT = "event"
COORD_FLEET = "fleet"
COORD_SHUTDOWN = "shutdown"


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


def robot_key(run: str, robot: int, leaf: str) -> str:
    return f"{run_prefix(run)}/robot/{int(robot)}/{leaf}"


def robot_wild(run: str, leaf: str) -> str:
    """One leaf of every robot, e.g. all states."""
    return f"{run_prefix(run)}/robot/*/{leaf}"


def coordinator_key(run: str, leaf: str) -> str:
    return f"{run_prefix(run)}/coordinator/{leaf}"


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
