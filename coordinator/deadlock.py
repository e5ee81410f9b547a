"""PURE deadlock detection and resolution choice over the robots' reported waits.

The right-of-way rule alone can deadlock: a head-on meeting in a narrow
passage, a robot parked on another's target, a cycle of robots each waiting on
the next. The coordinator sees every robot's ``waiting_for`` and mode; this
module turns a snapshot of those into deadlocks and picks how to break each.
No bus, no clock: times are simulated seconds passed in.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from protocol.kinds import ResolutionKind, RobotMode

WAIT_MODES = frozenset({RobotMode.WAITING, RobotMode.YIELDING})
PARKED_MODES = frozenset({RobotMode.ARRIVED, RobotMode.IDLE, RobotMode.READY})

DEFAULT_WAIT_BOUND_S = 15.0   # simulated seconds a wait may last before it counts as stuck
CYCLE_SETTLE_S = 3.0          # simulated seconds every member of a wait cycle must have waited
GIVE_UP_AFTER = 2             # attempts (swap, detour) before a robot of a persisting wait gives its target up
PATIENCE = 3.0                # ... times this when the robot waited on still moves or queues itself


@dataclass(frozen=True)
class WaitInfo:
    """What the coordinator knows of one robot's wait."""

    mode: RobotMode
    target: int | None
    waiting_for: int | None
    wait_since_t: float | None      # simulated s when the current wait began, None if not waiting


@dataclass(frozen=True)
class Deadlock:
    """A wait that will not resolve by itself.

    ``kind`` is ``"cycle"`` (``robots`` each wait on the next, the last on the
    first) or ``"stuck"`` (``robots[0]`` has waited longer than the bound, on
    ``robots[1]`` when known).
    """

    kind: str
    robots: tuple[int, ...]


@dataclass(frozen=True)
class Resolution:
    """How to break a deadlock: new targets for some robots, and which of them to replan.

    ``targets`` maps robot -> its new target (None = becomes idle); every robot
    in ``replan`` gets a new plan from its current position; ``avoid`` are
    robots whose cells count as obstacles for that replanning.
    """

    kind: ResolutionKind
    robots: tuple[int, ...]
    targets: dict[int, int | None] = field(default_factory=dict)
    replan: tuple[int, ...] = ()
    avoid: tuple[int, ...] = ()
    detail: str = ""


def wait_for_cycles(waiting_for: Mapping[int, int | None]) -> list[tuple[int, ...]]:
    """Every cycle of the wait-for graph (each robot waits on at most one), rotated to start at its lowest robot."""
    cycles: list[tuple[int, ...]] = []
    done: set[int] = set()
    for start in sorted(waiting_for):
        path: list[int] = []
        pos: dict[int, int] = {}
        node: int | None = start
        while node is not None and node not in done and node not in pos:
            pos[node] = len(path)
            path.append(node)
            node = waiting_for.get(node)
        if node is not None and node in pos:
            cyc = path[pos[node]:]
            if len(cyc) >= 2:
                k = cyc.index(min(cyc))
                cycles.append(tuple(cyc[k:] + cyc[:k]))
        done.update(path)
    return cycles


def detect_deadlocks(
    waits: Mapping[int, WaitInfo], t: float, bound_s: float = DEFAULT_WAIT_BOUND_S
) -> list[Deadlock]:
    """Cycles among waiting robots first, then robots waiting longer than ``bound_s`` simulated seconds.

    Behind a parked (arrived, idle), lost or unknown robot the bound applies
    as it is; behind one that moves or waits in turn, ``PATIENCE`` times it
    (a queue in a crowd drains by itself; its head is resolved first).

    A robot is in a cycle only if every member is currently waiting (a robot
    that reports ``waiting_for`` while moving again is not stuck).
    """
    graph = {
        r: w.waiting_for
        for r, w in waits.items()
        if w.mode in WAIT_MODES and w.waiting_for is not None and w.waiting_for != r
    }
    found: list[Deadlock] = []
    in_cycle: set[int] = set()
    settle = min(CYCLE_SETTLE_S, bound_s)
    for cyc in wait_for_cycles(graph):
        in_cycle.update(cyc)
        # a cycle may be a passing moment of the negotiation; it counts once every member has held it a while
        if all(waits[r].wait_since_t is not None and t - waits[r].wait_since_t >= settle for r in cyc):
            found.append(Deadlock("cycle", cyc))
    for r in sorted(waits):
        w = waits[r]
        if r in in_cycle or w.mode not in WAIT_MODES or w.wait_since_t is None:
            continue
        other = w.waiting_for if w.waiting_for != r else None
        blocker = waits.get(other) if other is not None else None
        # behind a robot that goes on (moving, or itself waiting in a queue) a wait may take longer
        patient = blocker is not None and blocker.mode not in PARKED_MODES
        if t - w.wait_since_t >= bound_s * (PATIENCE if patient else 1.0):
            found.append(Deadlock("stuck", (r,) if other is None else (r, other)))
    return found


def _swap(a: int, b: int, targets: Mapping[int, int | None], why: str) -> Resolution | None:
    ta, tb = targets.get(a), targets.get(b)
    if ta == tb:
        return None
    return Resolution(
        ResolutionKind.SWAP_TARGETS, (a, b), targets={a: tb, b: ta}, replan=(a, b),
        detail=f"{why}: robot {a} takes target {tb}, robot {b} takes target {ta}",
    )


def choose_resolution(
    deadlock: Deadlock,
    waits: Mapping[int, WaitInfo],
    attempts: int = 0,
    lost: frozenset[int] | set[int] = frozenset(),
) -> Resolution:
    """Pick how to break ``deadlock``; ``attempts`` is how often these robots were already resolved.

    Robots are interchangeable, so the first remedy is to swap the targets of a
    waiting robot and the robot it waits on (head-on: both turn back; parked:
    the parked robot takes the target it sits on or near). When a swap was
    already tried, or cannot change anything, the waiting robot is replanned
    from where it is with its blocker as an obstacle. If that did not help
    either (``GIVE_UP_AFTER`` attempts), the lowest-ranked robot of the wait
    gives its target up. A lost robot never takes a target: waiting on one
    means replanning around it.
    """
    targets = {r: w.target for r, w in waits.items()}
    robots = deadlock.robots
    if any(r in lost for r in robots[1:]):
        attempts = max(attempts, 1)
    if attempts >= GIVE_UP_AFTER:
        # neither swapping nor detours helped: one robot gives its target up and, now idle, makes way
        # (idle robots step aside for movers); the target goes to another robot, or back to it later
        pool = [r for r in (robots if deadlock.kind == "cycle" else robots[:1])
                if r not in lost and targets.get(r) is not None]
        if pool:
            h = max(pool)
            return Resolution(
                ResolutionKind.REASSIGN, tuple(robots), targets={h: None}, replan=(h,),
                detail=f"{deadlock.kind} {list(robots)} persists: robot {h} gives up target {targets[h]} "
                       "and makes way; the target is reassigned",
            )
    if deadlock.kind == "cycle":
        # Swap the first waiting pair that has something to swap; the rest resolves by itself or next time.
        if attempts == 0:
            n = len(robots)
            for i in range(n):
                a, b = robots[i], robots[(i + 1) % n]
                res = _swap(a, b, targets, f"wait cycle {list(robots)}")
                if res is not None:
                    return res
        waiter, blocker = robots[-1], robots[0]
        return Resolution(
            ResolutionKind.REPLAN, (waiter, blocker), replan=(waiter,), avoid=(blocker,),
            detail=f"wait cycle {list(robots)}: robot {waiter} replanned around robot {blocker}",
        )
    waiter = robots[0]
    blocker = robots[1] if len(robots) > 1 else None
    if blocker is not None and attempts == 0:
        res = _swap(waiter, blocker, targets, f"robot {waiter} stuck behind robot {blocker}")
        if res is not None:
            return res
    if blocker is None:
        return Resolution(
            ResolutionKind.REPLAN, (waiter,), replan=(waiter,),
            detail=f"robot {waiter} stuck: replanned from its position",
        )
    return Resolution(
        ResolutionKind.REPLAN, (waiter, blocker), replan=(waiter,), avoid=(blocker,),
        detail=f"robot {waiter} stuck behind robot {blocker}: replanned around it",
    )
