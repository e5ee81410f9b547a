"""One typed, versioned message class per kind of bus traffic.

Every message is a msgspec Struct encoded as a JSON object carrying a ``kind``
tag, the schema version ``v``, the ``run`` id, the sender's sequence number
``seq`` (per sender and kind, from 0, for loss accounting) and ``stamp_ns``
(sender wall clock, nanoseconds since the Unix epoch; the MCAP publish_time).
Positions are metres in the map frame, times ``t`` are simulated seconds since
the run's common start.
"""

from __future__ import annotations

import msgspec

from reformation.protocol.kinds import Execution, Phase, ResolutionKind, RightOfWayKind, RobotMode

SCHEMA_VERSION = 1

Point = tuple[float, float]


class Message(msgspec.Struct, kw_only=True, tag_field="kind", forbid_unknown_fields=False, gc=False):
    v: int = SCHEMA_VERSION
    run: str
    seq: int = 0
    stamp_ns: int = 0


# The robots' top speed (metres per simulated second) unless told otherwise: what the coordinator sends in
# each plan, and the limit above which a robot refuses one.
MAX_SPEED_MPS = 1.0

# A robot whose state says nothing new publishes it again after this many wall seconds when parked (arrived,
# idle, spare, not started; its liveliness token says it is alive meanwhile), and after 1 s when waiting.
PARKED_STATE_PERIOD_S = 5.0
WAITING_STATE_PERIOD_S = 1.0
# A moving robot reports every turn and stop at once, and its progress (a waypoint passed straight on, a leg's
# middle) at most this many states per wall second per unit of its state rate; the coordinator sizes its
# grants' reach by the same budget.
PROGRESS_PER_STATE_HZ = 2.5


class RobotState(Message, tag="robot_state"):
    """A robot's pose and intent, published at every change of velocity (its knots: setting off, each turn,
    each stop, with their exact simulated time), at a leg's middle for progress, and as a heartbeat.

    ``next`` holds the path points the robot will pass through next (its
    committed motion), so states can be interpolated and conflicts predicted.
    """

    robot: int
    t: float
    x: float
    y: float
    mode: RobotMode
    target: int | None = None
    plan_id: int = -1
    next: list[Point] = []
    speed: float = 0.0                 # metres per simulated second, current
    distance_done: float = 0.0         # metres travelled along the path
    distance_left: float = 0.0         # metres left to the target
    yields: int = 0                    # times this robot gave way
    waiting_for: int | None = None     # the robot it gives way to now (as its coordinator's grant said)
    reached: int = 0                   # index of the last waypoint of its granted route it has passed
    granted: int = 0                   # waypoints of its route it holds a grant for (indices 0 .. granted - 1)
    version: int = -1                  # newest MoveGrant applied
    late_ms: float = 0.0               # how late (wall ms) the robot's tick that sent this ran: a starved process
    refused: int = 0                   # plans and grants it refused so far (agents/vetting.py)
    refused_why: str = ""              # the kind of the last refusal (protocol.kinds.Refusal)
    epoch: int = 0                     # the highest coordinator epoch it has heard (it obeys only that one)
    goal_version: int = 0              # negotiated execution: its goal's version (each swap or rotation adds one)
    step_backs: int = 0                # negotiated execution: times it stepped back one body position so far
    unfillable: list[int] = []         # negotiated execution, from the census taker: targets no living robot can
    #                                    reach any more (cells closed with lost robots cut them off, or none left)


class RobotPlan(Message, tag="robot_plan"):
    """The coordinator's instruction to one robot: its target and path (None target = stay idle)."""

    robot: int
    plan_id: int
    target: int | None
    path: list[Point]
    max_speed: float = MAX_SPEED_MPS   # metres per simulated second
    robot_radius: float = 0.5          # metres
    epoch: int = 0                     # the sending coordinator's epoch: robots obey only the highest they heard
    execution: Execution = Execution.CENTRAL   # who decides right-of-way: the coordinator's grants, or the robots


class MoveGrant(Message, tag="move_grant"):
    """Waypoints ``first ..`` of a robot's route that it may now travel, and its current goal.

    The route is the same list on both sides (index 0: where the robot stood at
    the start); a robot extends it with the points past what it has and moves
    only along it. ``version`` rises with every grant or goal change; older
    ones are ignored. ``waiting_for`` names the robot it must give way to now.
    See ``coordinator/execution/traffic.py``.
    """

    robot: int
    version: int
    first: int
    points: list[Point]
    target: int | None
    target_xy: Point | None = None
    waiting_for: int | None = None
    epoch: int = 0                     # the sending coordinator's epoch: robots obey only the highest they heard


class PlanAck(Message, tag="plan_ack"):
    robot: int
    plan_id: int


class StartCommand(Message, tag="start"):
    """Common start: simulated t = 0 happens at wall time ``start_wall_ns``; sim runs ``speed`` x real time."""

    plan_id: int
    start_wall_ns: int
    speed: float
    epoch: int = 0                     # the sending coordinator's epoch: robots obey only the highest they heard
    execution: Execution = Execution.CENTRAL   # the run's mode, again (a robot that missed its plan's)


class ClockChange(Message, tag="clock"):
    """The simulated clock from wall time ``anchor_wall_ns`` on: ``t_anchor + (wall - anchor) x speed x factor``.

    ``factor`` is the real-time factor: the coordinator lowers it when the
    machine cannot keep up and raises it back to 1 when it can. Announced a
    moment ahead of its anchor, so every process switches at the same instant
    (``protocol/clock.py``).
    """

    anchor_wall_ns: int
    t_anchor: float
    speed: float
    factor: float
    epoch: int = 0                     # the sending coordinator's epoch: robots obey only the highest they heard


class Arrival(Message, tag="arrival"):
    robot: int
    target: int
    t: float
    x: float
    y: float
    distance: float                    # metres actually travelled


class RightOfWay(Message, tag="right_of_way"):
    """``robot`` gave way to (or, for RESUME, goes on after) ``other``."""

    event: RightOfWayKind
    robot: int
    other: int
    t: float
    x: float
    y: float


Cell = tuple[int, int]


class Negotiation(Message, kw_only=True):
    """A robot-to-robot message of negotiated execution, put on the receiver's ``robot/<to>/mx`` inbox and
    signed with the sender's own key (``robot``: the sender). ``cell``s are lock cells (``agents/negotiation``)."""

    robot: int
    to: int
    epoch: int = 0                     # the plan epoch it belongs to: messages of another epoch are dropped


class CellRequest(Negotiation, kw_only=True, tag="cell_request"):
    """``origin`` asks for the token of ``cell`` (forwarded along the token's trail: ``hops``). It says
    where it stands and whither it is bound, so the holder can decide a goal swap or a step back."""

    cell: Cell
    origin: int
    ask: int                           # the origin's request counter: a reply names it, stale ones are dropped
    hops: int = 0
    withdraw: bool = False             # not a request: the origin left the cell's reach; strike its lending ``ask``
    #                                    off the standers
    vertex: Cell = (0, 0)              # the lock cell the origin stands on
    toward: Cell | None = None         # the cell its next leg heads for (the cell itself, or one it passes by)
    goal: int | None = None
    goal_version: int = 0
    leg: tuple[float, float, float, float] | None = None   # the origin's next leg (x1, y1, x2, y2 metres)
    nudge: bool = False                # not a request: the receiver, standing in ``cell``, is in the way of
    #                                    the origin's leg into ``toward``
    narrow_to: tuple[float, float, int] | None = None   # with ``withdraw``: the origin stands on (x, y) metres
    #                                    only, no longer on its way back; the new lending's number. For a
    #                                    lending it made moving on: it is now on (x, y) and the rest of its leg,
    stopped: bool = False              # ... unless ``stopped``: it gave the rest up and stands on (x, y)


class CellGrant(Negotiation, kw_only=True, tag="cell_grant"):
    """The token of ``cell`` at ``version`` (every hand-over adds one), re-sent until acknowledged.
    ``standers``: robots (robot, x1, y1, x2, y2 metres, lending) whose disc reaches into the cell without its
    token, each standing on or retreating along the segment from (x1, y1) to (x2, y2) (its cell's centre);
    the new holder keeps every leg through the cell ``2 r`` from those segments. ``lending`` numbers the
    robot's lendings, so a withdrawal strikes off only the one it names."""

    cell: Cell
    version: int
    standers: list[tuple[int, float, float, float, float, int]] = []
    leaving: list[tuple[int, int]] = []   # (robot, lending) of standers moving on along their segment: out of
    #                                      the cell once their current leg is done, whatever anybody does


class CellAck(Negotiation, kw_only=True, tag="cell_ack"):
    cell: Cell
    version: int


class CellMoved(Negotiation, kw_only=True, tag="cell_moved"):
    """To a token's home: its token is now with ``holder`` at ``version`` (so requests, which go to the home
    first, reach the holder in two hops instead of following a long trail)."""

    cell: Cell
    version: int
    holder: int


class CellDefer(Negotiation, kw_only=True, tag="cell_defer"):
    """The holder of ``cell`` needs it now (``reason``): ``to`` waits for ``robot`` (a wait edge). It says
    where the holder stands and whither it is bound, for swaps and cycle detection."""

    cell: Cell
    ask: int
    reason: str
    vertex: Cell = (0, 0)
    goal: int | None = None
    goal_version: int = 0
    waiting_for: int | None = None     # whom the holder itself waits for (None: nobody)
    n: int = 0                         # the holder's defer counter: an older defer overtaken by a newer is dropped


class SwapOffer(Negotiation, kw_only=True, tag="swap_offer"):
    """A robot standing on the asker's next cell offers its goal (``goal`` at ``goal_version``) for the
    asker's (``their_goal`` at ``their_version``): a two-party commit; it holds its goal until answered."""

    goal: int | None
    goal_version: int
    their_goal: int | None
    their_version: int
    cell: Cell
    offer: int = 0                     # the offerer's offer counter: each offer is answered once, copies alike


class SwapReply(Negotiation, kw_only=True, tag="swap_reply"):
    """The asker's answer to a ``SwapOffer``: ``accept`` (the goals are traded from now) or not."""

    accept: bool
    goal_version: int                  # the offerer's goal version the reply answers
    offer: int = 0                     # the offer it answers


class Probe(Negotiation, kw_only=True, tag="probe"):
    """Edge chasing (Chandy-Misra-Haas): ``path`` robots so far each wait for the next; back at
    ``path[0]`` it is a cycle."""

    path: list[int]
    goals: list[int | None]
    versions: list[int]


class Rotate(Negotiation, kw_only=True, tag="rotate"):
    """A wait cycle's goals move one step along it (``cycle[k]`` takes ``goals[k - 1]``), by two-phase
    commit: ``phase`` prepare, vote (``yes``), commit or abort; ``cycle[0]`` coordinates."""

    phase: str
    cycle: list[int]
    goals: list[int | None]
    versions: list[int]
    round: int
    yes: bool = True


class GoalCensus(Negotiation, kw_only=True, tag="goal_census"):
    """After a robot is lost: the sender's goal (None: a spare), for the lowest-numbered living robot, who
    gives the targets nobody claims to spares. ``round``: how many robots the sender knows lost. Re-sent
    until acknowledged. ``pending``: a goal the sender may be about to take (its swap offer or rotation vote
    is out), counted as claimed too: a trade caught halfway must not make a target look lost."""

    goal: int | None
    round: int
    pending: int | None = None
    tell: int = 0                      # the sender's tell counter (acknowledged by number)
    version: int = 0                   # the sender's goal version: of two claims of one robot, the higher stands
    gave: list[tuple[int, int, int | None]] = []   # (robot, its goal version, goal): who took my earlier goals in a
    #                                    swap or rotation (so a goal in passing never looks unclaimed)
    cannot: list[int] = []             # targets the sender can no longer reach (it gave them up or refused them)
    closed: list[Cell] = []            # cells it knows closed with lost robots (the taker passes them on to all)


class CensusAck(Negotiation, kw_only=True, tag="census_ack"):
    """The census taker heard the sender's ``GoalCensus`` of ``round``; ``done``: it has heard every living
    robot (robots trade no goals between telling theirs and this, so the census is one consistent picture)."""

    round: int
    done: bool = False
    tell: int = 0                      # the tell heard (0 with ``done`` alone)
    closed: list[Cell] = []            # with ``done``: every cell the taker knows closed (close them too)


class TakeGoal(Negotiation, kw_only=True, tag="take_goal"):
    """The census taker gives target ``goal`` (claimed by no living robot) to the spare it is sent to;
    re-sent until answered. A spare accepts only while it has no goal."""

    goal: int
    round: int
    n: int = 0                         # the taker's offer number: a re-sent offer is answered as before, a new one anew


class TakeReply(Negotiation, kw_only=True, tag="take_reply"):
    """A spare's answer to ``TakeGoal``: ``accept`` (the goal is its own from now) or not."""

    goal: int
    round: int
    accept: bool
    n: int = 0                         # the offer answered
    cannot: bool = False               # refused because the spare cannot reach it (it stays a spare)
    goal_now: int | None = None        # the sender's goal now (a refusal: it may have traded its None away)
    version: int = 0                   # and its version


class HomeTouch(Negotiation, kw_only=True, tag="home_touch"):
    """To the witness of ``cells`` (each cell's nearest start but its home's): the sender, their home, is about
    to enter them or hand their tokens on for the first time. Re-sent until acknowledged; only then does it.
    Should the home be lost, its witness takes over the tokens of its cells never touched: the home's body
    is in none of them, and no other token of them exists."""

    cells: list[Cell]
    n: int                             # the sender's touch counter, named by the acknowledgement (and ordering
    #                                    the tellings of one cell: the highest stands)
    untouch: bool = False              # the reverse: it holds them still, never handed on, is in none of them,
    #                                    and will tell again before it touches them


class HomeTouchAck(Negotiation, kw_only=True, tag="home_touch_ack"):
    n: int


NegotiationItem = (CellRequest | CellGrant | CellAck | CellDefer | CellMoved | SwapOffer | SwapReply | Probe | Rotate
                   | GoalCensus | CensusAck | TakeGoal | TakeReply | HomeTouch | HomeTouchAck)


class NegotiationBundle(Negotiation, kw_only=True, tag="negotiation_bundle"):
    """What one step of a robot's negotiation puts for one other robot, as one bus message (one signature,
    one sequence number): ``items`` all have the bundle's ``robot`` and ``to``."""

    items: list[NegotiationItem]


class PlannedPath(msgspec.Struct, kw_only=True, gc=False):
    robot: int
    target: int
    grid_length: float
    length: float
    path: list[Point]


class RunSetup(Message, tag="run_setup"):
    """Everything a late joiner needs: the scenario and the current plan."""

    scenario_name: str
    size: Point
    resolution: float
    robot_radius: float
    obstacles: list[tuple[float, float, float, float]]
    robots: list[Point]
    targets: list[Point]
    method: str
    planning_seconds: float
    plan_id: int
    assignment: list[PlannedPath]
    total_length: float
    speed: float = 1.0
    # optional run-length encoded blocked grid (row-major), for maps without rectangles
    blocked_rle: list[int] = []
    objective: str = "sum"             # what the optimal assignment minimised: sum, makespan or squares
    clearance_m: float = 0.0           # metres kept free between discs, and between a disc and an obstacle
    execution: Execution = Execution.CENTRAL   # central: the coordinator grants legs; negotiated: robots do


class CoordinatorStatus(Message, tag="coordinator_status"):
    phase: Phase
    t: float
    robots_known: int
    robots_total: int
    assigned: int
    arrived: int
    lost: list[int] = []
    unfilled: list[int] = []
    detail: str = ""
    # bus payloads the coordinator dropped (malformed, unknown kind/version, other run)
    dropped: int = 0
    real_time_factor: float = 1.0      # the simulated clock's pace now, as a share of --speed (protocol/clock.py)
    mismatches: int = 0                # robots' reports of plans or grants it never sent (PlanMismatch events)
    time_bound_s: float | None = None  # the run's simulated-time bound (from the plan): FAILED past it


class Reassignment(Message, tag="reassignment"):
    """A target changed hands: its robot was lost or a deadlock was broken."""

    target: int
    old_robot: int | None
    new_robot: int | None
    reason: str
    t: float


class DeadlockResolution(Message, tag="deadlock_resolution"):
    resolution: ResolutionKind
    robots: list[int]
    t: float
    detail: str = ""


class PlanMismatch(Message, tag="plan_mismatch"):
    """A robot reported a plan, grant or goal its coordinator never sent it: a forged command got through.

    ``what`` is ``plan_id``, ``version`` (of its grants) or ``target``; the coordinator re-sends its own
    above the forged one, so the robot follows the coordinator again.
    """

    robot: int
    what: str
    sent: int | None
    reported: int | None
    t: float


class Shutdown(Message, tag="shutdown"):
    reason: str
    epoch: int = 0                     # the sending coordinator's epoch: robots obey only the highest they heard


ALL_MESSAGES: tuple[type[Message], ...] = (
    RobotState,
    RobotPlan,
    MoveGrant,
    PlanAck,
    StartCommand,
    ClockChange,
    Arrival,
    RightOfWay,
    RunSetup,
    CoordinatorStatus,
    Reassignment,
    DeadlockResolution,
    PlanMismatch,
    Shutdown,
    CellRequest,
    CellGrant,
    CellAck,
    CellDefer,
    CellMoved,
    SwapOffer,
    SwapReply,
    Probe,
    Rotate,
    GoalCensus,
    CensusAck,
    TakeGoal,
    TakeReply,
    HomeTouch,
    HomeTouchAck,
    NegotiationBundle,
)

AnyMessage = (
    RobotState | RobotPlan | MoveGrant | PlanAck | StartCommand | ClockChange | Arrival | RightOfWay | RunSetup
    | CoordinatorStatus | Reassignment | DeadlockResolution | PlanMismatch | Shutdown
    | CellRequest | CellGrant | CellAck | CellDefer | CellMoved | SwapOffer | SwapReply | Probe | Rotate
    | GoalCensus | CensusAck | TakeGoal | TakeReply | HomeTouch | HomeTouchAck | NegotiationBundle
)
