"""The coordinator's pure core in virtual time: discovery, dispatch, resends with backoff, loss, resume,
forged commands, and a whole run with the robots' own Pilot and order handling. No bus, no processes."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from reformation.agents.orders import take_grant, take_plan
from reformation.agents.pilot import Pilot
from reformation.coordinator.core import (
    RESEND_MAX_S,
    RESEND_S,
    RESUME_GRACE_S,
    WATCHDOG_MIN_S,
    CoordinatorCore,
    Now,
    Options,
)
from reformation.coordinator.planning.types import Method, PathAssignment, Plan
from reformation.coordinator.scenarios.model import Scenario
from reformation.protocol.kinds import Execution, Phase, RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M
from reformation.protocol.messages import (
    ClockChange,
    CoordinatorStatus,
    MoveGrant,
    PlanAck,
    PlanMismatch,
    Reassignment,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

RUN = "t"
EPOCH_NS = 1_700_000_000 * 10**9      # the virtual wall clock's epoch reading at wall 0


def at(w: float) -> Now:
    return Now(w, EPOCH_NS + round(w * 1e9))


class Rig:
    """A core over an open map with 1 m cells, a straight-line planner for ``assign`` (row -> target: the
    k-th robot present), and everything it said, stamped with the virtual wall time."""

    def __init__(self, robots, targets, assign: dict[int, int], size=(8.0, 4.0), **opts):
        self.sc = Scenario(name="t", source="test", size=size, resolution=1.0, robot_radius=0.4,
                           obstacles=np.zeros((0, 4)), robots=robots, targets=targets)
        self.assign = assign
        self.core = CoordinatorCore(RUN, self.sc, Options(**opts), planner=self.plan)
        self.w = 0.0
        self.said: list[tuple[float, str, object]] = []
        self.logs: list[tuple[int, str]] = []

    def plan(self, robots: np.ndarray) -> Plan:
        out = []
        for row, t in sorted(self.assign.items()):
            path = np.array([robots[row], self.sc.targets[t]])
            d = float(np.hypot(*(path[1] - path[0])))
            out.append(PathAssignment(robot=row, target=t, grid_length=d, length=d, path=path, curved=False))
        return Plan(method=Method.OPTIMAL, assignment=tuple(out), planning_seconds=0.0, params={})

    def _keep(self, out):
        self.said += [(self.w, k, m) for k, m in out.messages]
        self.logs += out.logs
        return out

    def turn(self, w: float | None = None):
        if w is not None:
            self.w = w
        return self._keep(self.core.turn(at(self.w)))

    def run_until(self, w_end: float, step: float = 0.01) -> None:
        """Turns every ``step`` wall s (the core asks for no finer) up to ``w_end``."""
        while self.w < w_end - 1e-9 and not self.core.finished:
            self.turn(round(self.w + step, 6))

    def alive(self, robot: int, yes: bool = True):
        return self._keep(self.core.alive(robot, yes, at(self.w)))

    def hear(self, msg):
        return self._keep(self.core.receive(msg, at(self.w)))

    def state(self, robot: int, **fields):
        x, y = fields.pop("xy", self.sc.robots[robot])
        fields.setdefault("mode", RobotMode.STARTING)
        fields.setdefault("t", 0.0)
        return self.hear(RobotState(run=RUN, robot=robot, x=float(x), y=float(y), stamp_ns=at(self.w).epoch_ns,
                                    **fields))

    def join(self, robots) -> None:
        for r in robots:
            self.alive(r)
            self.state(r)

    def of(self, kind, robot: int | None = None, since: float = -1.0) -> list:
        return [m for w, _, m in self.said if isinstance(m, kind) and w >= since
                and (robot is None or getattr(m, "robot", None) == robot)]

    def when(self, kind, robot: int | None = None) -> list[float]:
        return [w for w, _, m in self.said if isinstance(m, kind) and (robot is None or m.robot == robot)]

    def dispatch(self, robots) -> None:
        """Discovery and planning: every robot of ``robots`` present, its plan sent."""
        self.join(robots)
        self.turn()                        # all present: the PLANNING status first ...
        assert self.core.phase == Phase.PLANNING and not self.of(RobotPlan)
        self.turn()                        # ... then the plan
        assert self.core.phase == Phase.DISPATCHING

    def execute(self, robots) -> None:
        """Dispatch, every plan acknowledged, the start, and the first tick of execution."""
        self.dispatch(robots)
        for p in self.of(RobotPlan):
            self.hear(PlanAck(run=RUN, robot=p.robot, plan_id=p.plan_id))
        self.turn(self.w + 0.02)
        assert self.core.phase == Phase.EXECUTING and len(self.of(StartCommand)) == 1


# -- discovery -------------------------------------------------------------------------------------------------


def test_discovery_fails_at_the_time_out_when_the_robots_present_cannot_fill_the_targets():
    rig = Rig([[0.5, 0.5], [2.5, 0.5]], [[6.5, 2.5], [7.5, 3.5]], {0: 0, 1: 1}, wait_timeout_s=5.0)
    rig.join([0])
    rig.turn(0.0)                                                       # the wait starts with the first turn
    rig.run_until(4.99)
    assert not rig.core.finished and rig.of(CoordinatorStatus)[-1].detail == "waiting for 1 robots"
    rig.run_until(5.01)
    assert rig.core.finished and rig.core.exit_code == 1 and rig.core.phase == Phase.FAILED
    (bye,) = rig.of(Shutdown)
    assert bye.reason == "failed: robots missing after 5 s: [1] (1 of 2 present, 2 targets)"
    assert not rig.of(RobotPlan)


def test_discovery_goes_on_without_the_missing_when_the_rest_can_fill_the_targets():
    rig = Rig([[0.5, 0.5], [2.5, 0.5], [4.5, 0.5]], [[6.5, 2.5]], {0: 0}, wait_timeout_s=5.0)
    rig.join([0, 1])
    rig.turn(0.0)
    rig.run_until(4.99)
    assert rig.core.phase == Phase.DISCOVERING
    rig.run_until(5.01)
    assert rig.core.lost() == [2] and rig.core.missing == [2]
    assert (logging.WARNING, "robots [2] missing after 5 s; going on with the others") in rig.logs
    rig.run_until(5.05)
    assert sorted(p.robot for p in rig.of(RobotPlan)) == [0, 1]          # none for the missing one
    assert {p.robot: p.target for p in rig.of(RobotPlan)} == {0: 0, 1: None}
    assert rig.core.traffic.g.closed[0, 4]                                # it is an obstacle where it was


# -- resend with backoff -------------------------------------------------------------------------------------


def gaps(times: list[float], within: float) -> list[float]:
    """Wall s between consecutive sends, rounded to what the driver's turns (every ``within`` s) allow."""
    return [round(round((b - a) / within) * within, 6) for a, b in zip(times, times[1:])]


def test_an_unacknowledged_plan_is_resent_backing_off_to_the_cap_then_the_wait_fails():
    rig = Rig([[0.5, 0.5]], [[6.5, 2.5]], {0: 0}, wait_timeout_s=16.0)
    rig.dispatch([0])
    rig.run_until(rig.w + 17.0)
    backoff = [min(RESEND_S * 2 ** k, RESEND_MAX_S) for k in range(6)]
    assert gaps(rig.when(RobotPlan), 0.01) == backoff == [0.5, 1, 2, 4, 4, 4]      # sent at 0 .. 15.5 s
    assert {p.plan_id for p in rig.of(RobotPlan)} == {0}                  # copies of the same plan
    assert rig.core.exit_code == 1
    assert rig.of(Shutdown)[0].reason == "failed: no plan acknowledgement from robots [0]"


def test_an_acknowledgement_stops_the_resends_and_the_start_follows():
    rig = Rig([[0.5, 0.5], [2.5, 0.5]], [[6.5, 2.5]], {0: 0})
    rig.dispatch([0, 1])
    t0 = rig.w
    rig.hear(PlanAck(run=RUN, robot=0, plan_id=0))
    rig.run_until(t0 + 1.6)
    assert gaps(rig.when(RobotPlan, 1), 0.01) == [0.5, 1.0] and len(rig.when(RobotPlan, 0)) == 1
    assert rig.core.phase == Phase.DISPATCHING and not rig.of(StartCommand)
    rig.state(1, plan_id=0, mode=RobotMode.READY)      # a state showing the plan counts as its acknowledgement
    rig.turn(rig.w + 0.02)
    (start,) = rig.of(StartCommand)
    assert start.start_wall_ns == at(rig.w).epoch_ns + 500_000_000 and rig.core.phase == Phase.EXECUTING


def test_an_unconfirmed_grant_is_resent_backing_off_to_the_cap_until_the_robot_confirms_it():
    rig = Rig([[0.5, 1.5]], [[3.5, 1.5]], {0: 0}, max_sim_s=1000.0)
    rig.execute([0])
    (first,) = rig.of(MoveGrant)
    assert first.version >= 1 and first.points[-1] == (3.5, 1.5)       # the whole way: 3 m is within reach
    rig.state(0, mode=RobotMode.READY, plan_id=0)                     # it keeps saying it holds nothing
    rig.run_until(rig.w + 12.5)
    grants = rig.of(MoveGrant)
    times = rig.when(MoveGrant)
    assert [b - a for a, b in zip(times, times[1:])] == pytest.approx([0.5, 1, 2, 4, 4], abs=0.051)   # on ticks
    assert all(g.version == first.version and g.points == first.points for g in grants)
    b = rig.core.traffic.bots[0]
    rig.state(0, mode=RobotMode.MOVING, plan_id=0, t=1.0, target=0, version=b.version, granted=b.granted)
    n = len(grants)
    rig.run_until(rig.w + 10.0)
    assert len(rig.of(MoveGrant)) == n and not rig.of(PlanMismatch)    # confirmed: no more copies


# -- loss and resume -----------------------------------------------------------------------------------------


def test_a_robot_whose_token_goes_and_who_falls_silent_is_lost_and_its_target_goes_to_another():
    rig = Rig([[0.5, 1.5], [5.5, 1.5]], [[6.5, 2.5]], {1: 0})            # robot 1 takes the target, robot 0 spare
    rig.dispatch([0, 1])
    rig.hear(PlanAck(run=RUN, robot=0, plan_id=0))                      # robot 1 dies before it acknowledges
    rig.alive(1, False)
    gone = rig.w
    while rig.w < gone + 0.95:                                          # robot 0 still talks, robot 1 does not
        rig.state(0, mode=RobotMode.READY, plan_id=0)
        rig.turn(round(rig.w + 0.05, 6))
    assert rig.core.lost() == [] and rig.core.phase == Phase.DISPATCHING
    rig.w = gone + 1.0                # silence is measured against the freshest state of any other robot
    rig.state(0, mode=RobotMode.READY, plan_id=0)
    rig.turn()
    assert rig.core.lost() == [1] and not rig.core.traffic.bots[1].alive
    assert (logging.WARNING, "robot 1 lost at (5.5, 1.5)") in rig.logs
    moves = [(e.target, e.old_robot, e.new_robot) for e in rig.of(Reassignment)]
    assert moves == [(0, 1, None), (0, 1, 0)]                          # robot 1 gave target 0 up, robot 0 took it
    rig.turn(rig.w + 0.02)
    assert rig.core.phase == Phase.EXECUTING and rig.of(StartCommand)   # nobody left to wait for
    assert rig.of(MoveGrant, 0)[-1].target == 0 and not rig.of(MoveGrant, 1)
    rig.run_until(rig.w + 0.5)
    assert rig.of(CoordinatorStatus)[-1].lost == [1]
    rig.alive(1, True)                                                  # back: it stays written off
    assert "robot 1 is back" in rig.logs[-1][1] and rig.core.lost() == [1]


def _hung_rig(**opts) -> Rig:
    """Robot 1 (nearer) takes the target, robot 0 is a spare; both execute, robot 1 has a grant ahead."""
    rig = Rig([[0.5, 1.5], [3.5, 1.5]], [[6.5, 1.5]], {1: 0}, speed=10.0, ahead_m=1.0, **opts)
    rig.execute([0, 1])
    rig.turn(rig.w + 0.06)
    assert rig.core.traffic.bots[1].granted > 1
    return rig


def test_a_robot_alive_but_not_moving_on_its_grant_is_stalled_and_its_target_goes_to_another():
    """The progress watchdog: robot 1 keeps its token and keeps reporting, but never moves on what it was
    granted (hung motion); after watchdog_s simulated s (at least WATCHDOG_MIN_S wall s) it is written off."""
    rig = _hung_rig()
    start = rig.w
    while not rig.core.lost() and rig.w < start + WATCHDOG_MIN_S + 3.0:
        rig.state(0, mode=RobotMode.IDLE, plan_id=0, t=1.0)
        rig.state(1, mode=RobotMode.MOVING, plan_id=0, target=0, t=1.0, version=rig.core.traffic.bots[1].version,
                  granted=rig.core.traffic.bots[1].granted)
        rig.turn(round(rig.w + 0.05, 6))
    assert rig.core.lost() == [1] and rig.w - start >= WATCHDOG_MIN_S
    assert any("robot 1 stalled: no progress on its granted route" in line for _, line in rig.logs)
    assert rig.core.traffic.bots[0].goal == 0


def test_a_robot_that_moves_on_is_not_stalled():
    rig = _hung_rig()
    for k in range(200):                                  # 10 s, creeping forward
        rig.state(0, mode=RobotMode.IDLE, plan_id=0, t=1.0)
        rig.state(1, xy=(3.5 + 0.001 * k, 1.5), mode=RobotMode.MOVING, plan_id=0, target=0, t=1.0,
                  version=rig.core.traffic.bots[1].version, granted=rig.core.traffic.bots[1].granted)
        rig.turn(round(rig.w + 0.05, 6))
    assert rig.core.lost() == []


def test_a_grant_refused_copy_after_copy_writes_the_robot_off_so_the_queue_goes_on():
    """One refusal may be of a forged grant; refusing our grant again after two copies is for good."""
    rig = _hung_rig()
    refused = 0
    while not rig.core.lost() and rig.w < 10.0:
        refused += len(rig.of(MoveGrant, 1, since=rig.w))          # each copy that reached it, refused
        rig.state(1, mode=RobotMode.WAITING, plan_id=0, target=0, t=1.0, version=-1, refused=refused + 1,
                  refused_why="blocked")
        if rig.core.lost():
            break
        rig.turn(round(rig.w + 0.05, 6))
    assert rig.core.lost() == [1] and rig.core.traffic.bots[0].goal == 0
    assert 1.4 <= rig.w < 3.0                                        # after two copies, long before the watchdog
    assert any("robot 1 stalled: it refused grant" in line for _, line in rig.logs)


def test_a_robot_without_token_that_still_talks_is_not_lost():
    rig = Rig([[0.5, 1.5], [5.5, 1.5]], [[6.5, 2.5]], {1: 0})
    rig.execute([0, 1])
    rig.alive(1, False)
    for _ in range(60):                                                 # 3 s of states without a token
        rig.state(1, mode=RobotMode.WAITING, plan_id=0, t=1.0)
        rig.state(0, mode=RobotMode.IDLE, plan_id=0, t=1.0)
        rig.turn(rig.w + 0.05)
    assert rig.core.lost() == []


def _resumed_rig(speed: float = 10.0) -> Rig:
    """A core started on robots already running plans (one moving, one arrived, one never planned)."""
    rig = Rig([[0.5, 1.5], [2.5, 1.5], [4.5, 3.5]], [[6.5, 1.5], [6.5, 3.5]], {}, speed=speed)
    rig.alive(0), rig.alive(1), rig.alive(2)
    rig.state(0, xy=(1.0, 1.5), mode=RobotMode.MOVING, t=12.0, plan_id=3, target=0, reached=1, granted=4,
              version=5, next=[(1.5, 1.5), (2.5, 2.5)])
    rig.state(1, xy=(6.5, 3.5), mode=RobotMode.ARRIVED, t=12.0, plan_id=2, target=1, reached=3, granted=4,
              version=2)
    rig.state(2, mode=RobotMode.READY, plan_id=-1)                    # never got a plan
    return rig


def test_a_restarted_coordinator_claims_a_new_epoch_before_it_reads_the_routes():
    """A resumed core first tells every robot holding a route its epoch (above any they heard), and reads
    routes only from states that show them obeying it: a frozen predecessor can add nothing unseen."""
    rig = _resumed_rig()
    rig.turn()
    assert rig.core.phase == Phase.DISPATCHING and rig.core.epoch == 1 and rig.core.traffic is None
    claims = rig.of(RobotPlan)
    assert sorted((p.robot, p.plan_id, p.epoch) for p in claims) == [(0, 3, 1), (1, 2, 1)]
    assert rig.of(ClockChange)[0].epoch == 1
    rig.turn(0.6)
    assert len(rig.of(RobotPlan)) == 4                                  # not obeyed yet: the claim goes again
    # robot 0 took one more leg from the old coordinator before it heard the new epoch: its state shows it
    rig.state(0, xy=(1.2, 1.5), mode=RobotMode.MOVING, t=14.0, plan_id=3, target=0, reached=1, granted=5,
              version=6, next=[(1.5, 1.5), (2.5, 2.5), (3.5, 2.5)], epoch=1)
    rig.state(1, xy=(6.5, 3.5), mode=RobotMode.ARRIVED, t=14.0, plan_id=2, target=1, reached=3, granted=4,
              version=2, epoch=1)
    rig.turn(0.62)
    assert rig.core.traffic is not None
    assert rig.core.traffic.bots[0].route[-1] == (3.5, 2.5) and rig.core.traffic.bots[0].version >= 6
    assert all(m.epoch == 1 for m in rig.of(RobotPlan) + rig.of(MoveGrant))


def test_a_claim_not_taken_in_time_writes_the_silent_robot_off():
    rig = _resumed_rig()
    rig.turn()
    while rig.core.traffic is None and rig.w < RESUME_GRACE_S + 0.5:
        rig.state(1, xy=(6.5, 3.5), mode=RobotMode.ARRIVED, t=12.0, plan_id=2, target=1, reached=3, granted=4,
                  version=2, epoch=1)
        rig.turn(rig.w + 0.05)
    assert rig.core.lost() == [0] and rig.core.traffic is not None and rig.w >= RESUME_GRACE_S


def test_a_coordinator_whose_robots_obey_a_newer_epoch_stops_without_a_word():
    rig = Rig([[0.5, 1.5]], [[3.5, 1.5]], {0: 0})
    rig.execute([0])
    mark = len(rig.said)
    rig.state(0, mode=RobotMode.MOVING, plan_id=0, t=1.0, epoch=1)
    rig.turn(rig.w + 0.5)
    assert rig.core.finished and rig.core.exit_code == 1 and "superseded" in rig.core.detail
    assert rig.said[mark:] == []


def test_a_resume_repairs_two_robots_on_one_goal():
    """The old coordinator died half way through telling a swap: two robots report target 0, nobody target 1.
    The resumed core reassigns so each target has one robot, and tells them."""
    rig = Rig([[0.5, 1.5], [0.5, 3.5]], [[6.5, 1.5], [6.5, 3.5]], {})
    for r, y in ((0, 1.5), (1, 3.5)):
        rig.alive(r)
        rig.state(r, xy=(2.5, y), mode=RobotMode.WAITING, t=5.0, plan_id=1, target=0, reached=2, granted=3,
                  version=4, epoch=1)
    rig.turn()
    for r, y in ((0, 1.5), (1, 3.5)):
        rig.state(r, xy=(2.5, y), mode=RobotMode.WAITING, t=5.0, plan_id=1, target=0, reached=2, granted=3,
                  version=4, epoch=2)
    rig.turn(0.05)
    goals = {r: b.goal for r, b in rig.core.traffic.bots.items()}
    assert sorted(goals.values()) == [0, 1] and goals == {0: 0, 1: 1}
    assert {(g.robot, g.target) for g in rig.of(MoveGrant)} == {(0, 0), (1, 1)}
    assert any("resumed goals were not one robot per target" in line for _, line in rig.logs)
    assert [(e.target, e.new_robot) for e in rig.of(Reassignment)] == [(1, 1)]


def test_a_restarted_coordinator_resumes_from_the_robots_states():
    speed = 10.0
    rig = _resumed_rig(speed)
    stamp = at(0.0).epoch_ns
    rig.turn()
    rig.state(0, xy=(1.0, 1.5), mode=RobotMode.MOVING, t=12.0, plan_id=3, target=0, reached=1, granted=4,
              version=5, next=[(1.5, 1.5), (2.5, 2.5)], epoch=1)
    rig.state(1, xy=(6.5, 3.5), mode=RobotMode.ARRIVED, t=12.0, plan_id=2, target=1, reached=3, granted=4,
              version=2, epoch=1)
    rig.turn()
    assert rig.core.phase == Phase.DISPATCHING
    assert (logging.INFO, "resumed run t: resumed at plan 5") in rig.logs
    idle = [p for p in rig.of(RobotPlan) if p.robot == 2]             # only the robot without a plan gets one
    assert [(p.robot, p.target, p.plan_id) for p in idle] == [(2, None, 5)]    # above the plans robots hold
    rig.hear(PlanAck(run=RUN, robot=2, plan_id=5))
    rig.turn(0.02)
    assert rig.core.phase == Phase.EXECUTING
    assert not rig.of(StartCommand) and rig.of(ClockChange)[0].factor == 1.0     # the run's clock goes on
    # the clock goes on from the robots' t (their stamp dates it): 0.5 wall s later, 5 simulated s more
    assert rig.core.sim_t(Now(0.5, stamp + 500_000_000)) == pytest.approx(12.0 + 0.5 * speed)
    b0 = rig.core.traffic.bots[0]
    assert b0.route[1:4] == [(1.0, 1.5), (1.5, 1.5), (2.5, 2.5)] and b0.goal == 0 and b0.version >= 5
    assert rig.of(RunSetup)[-1].plan_id == 4 and {a.robot for a in rig.of(RunSetup)[-1].assignment} == {0, 1}


# -- commands not from this coordinator ----------------------------------------------------------------------


def test_a_robot_reporting_a_plan_or_grant_never_sent_is_flagged_once_and_sent_ours_above_it():
    rig = Rig([[0.5, 1.5]], [[3.5, 1.5]], {0: 0})
    rig.execute([0])
    for _ in range(2):
        rig.state(0, mode=RobotMode.MOVING, plan_id=7, t=1.0)
    (flag,) = rig.of(PlanMismatch)
    assert (flag.what, flag.sent, flag.reported) == ("plan_id", 0, 7)
    assert rig.of(RobotPlan)[-1].plan_id == 8
    v = rig.core.traffic.bots[0].version
    rig.state(0, mode=RobotMode.MOVING, plan_id=8, t=1.0, version=v + 5)
    assert [(m.what, m.reported) for m in rig.of(PlanMismatch)] == [("plan_id", 7), ("version", v + 5)]
    assert rig.of(MoveGrant)[-1].version == v + 6
    rig.turn(rig.w + 0.5)
    assert rig.of(CoordinatorStatus)[-1].mismatches == 2


# -- a whole run -----------------------------------------------------------------------------------------------


def test_a_small_run_completes_driven_by_the_core_with_the_robots_own_pilot():
    """Three robots, two of which must pass each other in a two-lane map, no delays: the core plans,
    dispatches, starts, grants and ends the run complete; robots follow with Pilot and agents.orders."""
    speed = 4.0
    starts = [[0.5, 0.5], [7.5, 0.5], [3.5, 3.5]]
    targets = [[7.5, 1.5], [0.5, 1.5]]
    rig = Rig(starts, targets, {0: 0, 1: 1}, speed=speed)
    pilots = [Pilot(r, tuple(p)) for r, p in enumerate(starts)]
    start_ns = None
    rig.join(range(3))
    while not rig.core.finished and rig.w < 60.0:
        now_ns = at(rig.w).epoch_ns
        sim_t = 0.0 if start_ns is None else max(0.0, (now_ns - start_ns) / 1e9 * speed)
        mark = len(rig.said)
        rig.turn()
        for _, _, m in rig.said[mark:]:
            if isinstance(m, StartCommand):
                start_ns = m.start_wall_ns
            elif isinstance(m, RobotPlan):
                taken = take_plan(pilots[m.robot], None, m, 1.0)
                if taken.ack:
                    rig.hear(PlanAck(run=RUN, robot=m.robot, plan_id=m.plan_id))
            elif isinstance(m, MoveGrant):
                assert take_grant(pilots[m.robot], None, m, sim_t).refusal is None
        rig.w += 0.05
        for p in pilots:
            if start_ns is not None and at(rig.w).epoch_ns >= start_ns:
                p.start(sim_t)
            p.tick(max(0.0, (at(rig.w).epoch_ns - start_ns) / 1e9 * speed) if start_ns else 0.0)
            rig.hear(RobotState(run=RUN, stamp_ns=at(rig.w).epoch_ns, **p.snapshot()))
    assert rig.core.exit_code == 0 and rig.core.phase == Phase.COMPLETE
    assert [s.phase for s in rig.of(CoordinatorStatus)][-1] == Phase.COMPLETE
    assert rig.of(Shutdown)[0].reason.startswith("complete: formation complete: 2 targets at t = ")
    for t, (x, y) in enumerate(targets):
        assert min(np.hypot(p.x - x, p.y - y) for p in pilots) <= ARRIVAL_TOLERANCE_M, t
    assert pilots[2].mode == RobotMode.IDLE


# -- negotiated execution: plan, start, watch ------------------------------------------------------------------


def test_in_negotiated_execution_the_core_plans_and_starts_as_ever_and_sends_no_grant():
    """--execution negotiated: the same plans, setup and common start, each saying the mode; then no Traffic and
    no MoveGrant however long the robots take, while the status goes on."""
    rig = Rig([[0.5, 1.5], [7.5, 1.5], [3.5, 3.5]], [[7.5, 2.5], [0.5, 2.5]], {0: 0, 1: 1},
              execution=Execution.NEGOTIATED)
    rig.execute(range(3))
    assert rig.core.traffic is None
    assert {p.robot: (p.target, p.execution) for p in rig.of(RobotPlan)} == {
        0: (0, Execution.NEGOTIATED), 1: (1, Execution.NEGOTIATED), 2: (None, Execution.NEGOTIATED)}
    assert rig.of(RunSetup)[0].execution == Execution.NEGOTIATED
    assert rig.of(StartCommand)[0].execution == Execution.NEGOTIATED
    for r, xy in ((0, (2.0, 1.5)), (1, (6.0, 1.5))):      # the robots move on what they negotiated
        rig.state(r, xy=xy, mode=RobotMode.MOVING, t=1.0, plan_id=0, target=r)
    rig.run_until(rig.w + 5.0)
    assert rig.of(MoveGrant) == [] and not rig.core.finished
    status = rig.of(CoordinatorStatus)[-1]
    assert status.phase == Phase.EXECUTING and status.assigned == 2 and status.unfilled == [0, 1]


def test_in_negotiated_execution_completion_is_judged_from_the_states_alone():
    """A robot passing over a target fills nothing; at rest within the tolerance it does. Goals the robots
    traded among themselves show in the setup. Complete: the status, then Shutdown, exit 0."""
    rig = Rig([[0.5, 1.5], [7.5, 1.5]], [[7.5, 2.5], [0.5, 2.5]], {0: 0, 1: 1}, execution=Execution.NEGOTIATED)
    rig.execute([0, 1])
    rig.state(0, xy=(7.5, 2.5), mode=RobotMode.MOVING, t=8.0, plan_id=0, target=1)   # over target 0, moving
    rig.state(1, xy=(0.5, 2.53), mode=RobotMode.ARRIVED, t=8.0, plan_id=0, target=0)  # traded goals
    rig.turn(rig.w + 0.1)
    assert not rig.core.finished and rig.core.unfilled() == [0]
    assert {a.robot: a.target for a in rig.of(RunSetup)[-1].assignment} == {0: 1, 1: 0}
    rig.state(0, xy=(7.5 + ARRIVAL_TOLERANCE_M / 2, 2.5), mode=RobotMode.WAITING, t=9.0, plan_id=0, target=1)
    rig.turn(rig.w + 0.1)
    assert rig.core.finished and rig.core.exit_code == 0 and rig.core.phase == Phase.COMPLETE
    assert rig.of(CoordinatorStatus)[-1].phase == Phase.COMPLETE
    assert rig.of(Shutdown)[0].reason.startswith("complete: formation complete: 2 targets at t = ")
    assert rig.of(MoveGrant) == []


def test_a_resumed_coordinator_in_negotiated_execution_only_watches():
    """Restarted with --resume in negotiated mode, the core claims its epoch as ever but builds no Traffic and
    repairs nothing by grant: the robots' own goals stand."""
    rig = Rig([[0.5, 1.5], [0.5, 3.5]], [[6.5, 1.5], [6.5, 3.5]], {}, execution=Execution.NEGOTIATED)
    for r, y in ((0, 1.5), (1, 3.5)):
        rig.alive(r)
        rig.state(r, xy=(2.5, y), mode=RobotMode.MOVING, t=5.0, plan_id=0, target=r)
    rig.run_until(1.0)
    assert rig.core.phase == Phase.EXECUTING and rig.core.traffic is None
    assert rig.of(MoveGrant) == [] and all(p.execution == Execution.NEGOTIATED for p in rig.of(RobotPlan))
    # a late joiner builds its World from this setup: the starts every robot built theirs from, not where they are
    assert rig.of(RunSetup)[-1].robots == [(0.5, 1.5), (0.5, 3.5)]


def test_in_negotiated_execution_a_robot_declared_lost_that_talks_again_is_back_and_fills_its_target():
    """A starved robot's token lapses and it falls silent: lost. The core closed nothing for it (the robots hold
    the tokens), so once it talks again it is part of the run again, and the target it stands on is filled."""
    rig = Rig([[0.5, 1.5], [7.5, 1.5]], [[7.5, 2.5], [0.5, 2.5]], {0: 0, 1: 1}, execution=Execution.NEGOTIATED)
    rig.execute([0, 1])
    rig.state(0, xy=(7.5, 2.5), mode=RobotMode.ARRIVED, t=8.0, plan_id=0, target=0)
    rig.state(1, xy=(3.0, 2.5), mode=RobotMode.MOVING, t=8.0, plan_id=0, target=1)
    rig.alive(1, False)
    rig.run_until(rig.w + 3.0)
    rig.state(0, xy=(7.5, 2.5), mode=RobotMode.ARRIVED, t=9.0, plan_id=0, target=0)
    rig.run_until(rig.w + 3.0)
    assert rig.core.lost() == [1] and not rig.core.finished
    rig.state(1, xy=(0.5, 2.5), mode=RobotMode.ARRIVED, t=12.0, plan_id=0, target=1)
    rig.turn(rig.w + 0.1)
    assert rig.core.lost() == [] and rig.core.finished and rig.core.exit_code == 0
    assert any("robot 1 is back" in line for _, line in rig.logs) and rig.of(MoveGrant) == []
