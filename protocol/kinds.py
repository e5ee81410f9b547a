"""Enumerations shared by every process: robot modes, run phases, event kinds."""

from enum import Enum, unique


@unique
class RobotMode(str, Enum):
    """What a robot is doing, as published in its state."""

    STARTING = "starting"    # announced, no plan yet
    READY = "ready"          # plan received and acknowledged, waiting for start
    MOVING = "moving"
    YIELDING = "yielding"    # stepping back to give way (older recordings; robots no longer step back)
    WAITING = "waiting"      # at the end of its granted route, short of its target
    ARRIVED = "arrived"
    IDLE = "idle"            # redundant robot without a target
    LOST = "lost"            # declared dead by the coordinator (never self-published)


@unique
class Phase(str, Enum):
    """Coordinator phase of a run."""

    DISCOVERING = "discovering"
    PLANNING = "planning"
    DISPATCHING = "dispatching"
    EXECUTING = "executing"
    COMPLETE = "complete"
    FAILED = "failed"


@unique
class RightOfWayKind(str, Enum):
    """A right-of-way event: a robot gives way to a lower-numbered (or moving) one, then resumes."""

    YIELD = "yield"
    RESUME = "resume"
    STEP_BACK = "step_back"      # negotiated execution: ``robot`` (the higher number) stepped back one body
    #                              position off ``other``'s way, and waits until it has passed (the paper's rule)


@unique
class ResolutionKind(str, Enum):
    """How the coordinator broke a wait that would not resolve by itself."""

    ROTATE_TARGETS = "rotate_targets"   # TSWAP: a cycle of robots each waiting on the next passes goals along it


@unique
class Refusal(str, Enum):
    """Why a robot refused a command (counted in its state): defence in depth behind the bus's access control."""

    BLOCKED = "blocked"          # a path or granted leg enters a blocked cell, or leaves the map
    TOO_FAST = "too_fast"        # a plan's max_speed is above the robot's speed limit
    NOT_COORDINATOR = "not_coordinator"   # a plan or command not signed by the run's coordinator
    STALE_EPOCH = "stale_epoch"  # a command from a coordinator older than one it has heard (superseded, resumed)
    FORGED = "forged"            # a negotiation message without its sender's valid signature
    REPLAYED = "replayed"        # a negotiation message (sender, sequence number) already taken


@unique
class Execution(str, Enum):
    """Who decides right-of-way during execution."""

    CENTRAL = "central"          # the coordinator grants every leg (coordinator/execution/traffic.py)
    NEGOTIATED = "negotiated"    # robots hand cell tokens to each other (agents/negotiation/); the coordinator
    #                              only plans, starts and watches
