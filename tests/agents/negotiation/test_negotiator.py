"""The robots' negotiation (agents/negotiation): safety by tokens under any delay, loss and stall; the
paper's step back; goal swaps and rotations that keep one robot per target."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reformation.agents.negotiation import Negotiator, World
from reformation.agents.negotiation.negotiator import DEFERRED_RESEND_S, DEFERRED_RESENDS, Want
from reformation.agents.pilot import Pilot
from reformation.bench.negotiated import simulate_negotiated
from reformation.bench.simulate import SimConfig
from reformation.protocol.kinds import RightOfWayKind
from reformation.protocol.map import Grid
from reformation.protocol.messages import (
    CellGrant,
    CellRequest,
    CensusAck,
    GoalCensus,
    HomeTouch,
    HomeTouchAck,
    SwapOffer,
    SwapReply,
    TakeGoal,
    TakeReply,
)

OPEN = Grid(np.zeros((6, 12), dtype=bool), 1.0)


def _lane() -> Grid:
    """A 12 m x 3 m map whose middle row is the only lane, with one side pocket at x = 5."""
    b = np.ones((3, 12), dtype=bool)
    b[1, :] = False
    b[2, 5] = False
    return Grid(b, 1.0)


def test_homes_are_the_same_for_every_robot_and_cover_each_free_cell_once():
    w1 = World.of(OPEN, 0.4, [[0.5, 0.5], [1.35, 0.5], [8.5, 3.5]], [[5.5, 5.5], [6.5, 5.5], [7.5, 5.5]])
    w2 = World.of(OPEN, 0.4, [[0.5, 0.5], [1.35, 0.5], [8.5, 3.5]], [[5.5, 5.5], [6.5, 5.5], [7.5, 5.5]])
    assert (w1.homes() == w2.homes()).all()
    cells = [c for r in range(3) for c in w1.home_cells(r)]
    assert len(cells) == len(set(cells)) == OPEN.blocked.size
    # robot 1 starts 0.85 m from robot 0 (r = 0.4): its disc reaches into robot 0's cell, whose token robot 0
    # holds, so robot 1 rides on that token as a stander (retreating to its centre, 1.5 m) until it gets it
    assert w1.home((0, 0)) == 0 and w1.start_standers((0, 0)) == [(1, 1.35, 0.5, 1.5, 0.5, 0)]


def _run(grid, starts, targets, cfg, seed=0, loss=0.0):
    assignment = {r: r for r in range(len(targets))}
    return simulate_negotiated(grid, 0.4, np.array(starts, float), np.array(targets, float), assignment, cfg,
                               np.random.default_rng(seed), 12.0, loss=loss)


def test_a_head_on_meeting_in_an_open_room_completes_without_contact():
    r = _run(OPEN, [[0.5, 2.5], [11.5, 2.5]], [[11.5, 2.5], [0.5, 2.5]],
             SimConfig(latency_s=0.05, jitter=0.0, stall_rate=0.0, max_sim_s=120))
    assert r.complete and r.contacts == 0 and r.min_separation_m >= 0.8 - 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_tokens_keep_robots_apart_under_delays_loss_and_stalls(seed):
    """Safety never depends on timing: whatever the run comes to, no two discs ever overlap."""
    rng = np.random.default_rng(seed)
    free = [(x + 0.5, y + 0.5) for y in range(6) for x in range(12)]
    pick = rng.choice(len(free), size=16, replace=False)
    starts, targets = [free[i] for i in pick[:8]], [free[i] for i in pick[8:]]
    cfg = SimConfig(latency_s=0.6, jitter=0.3, stall_rate=0.05, stall_max_s=5.0, max_sim_s=80)
    r = _run(OPEN, starts, targets, cfg, seed=seed, loss=0.2)
    assert r.contacts == 0 and r.min_separation_m >= 0.8 - 1e-6
    assert r.lost > 0


def _fleet(world: World):
    pilots = [Pilot(r, world.starts[r], halves=False) for r in range(len(world.starts))]
    negs = [Negotiator(world, r, pilots[r], r) for r in range(len(world.starts))]
    for p in pilots:
        p.start(0.0)
    return pilots, negs


def _drive(negs, ticks: int, after_tick=None) -> list:
    """Lock-step: every message sent in one tick arrives at the next; returns (robot, event) pairs.
    ``after_tick(t)`` is called after every tick and stops the run when it returns True."""
    events, flight = [], []
    for k in range(1, ticks):
        t = k * 0.05
        for m in flight:
            negs[m.to].hear(m)
        flight = []
        for n in negs:
            n.pilot.tick(t)
            flight += n.step(t, t)
            events += [(n.robot, e) for e in n.take_events()]
        if after_tick is not None and after_tick(t):
            break
    return events


def test_one_token_per_cell_at_every_tick():
    """Between the robots (and the messages in flight) each cell's token is held at most once."""
    world = World.of(OPEN, 0.4, [[0.5, 2.5], [11.5, 2.5], [5.5, 0.5]], [[11.5, 2.5], [0.5, 2.5], [5.5, 5.5]])
    pilots, negs = _fleet(world)

    def once(t):
        held = [c for n in negs for c in n.held]
        assert len(held) == len(set(held)), f"a token held twice at t={t}"

    _drive(negs, 600, once)
    assert all(p.at_target() for p in pilots)


def test_the_higher_number_steps_back_for_the_lower_in_a_lane():
    """Robots 0 and 1 meet head-on in a lane beside a pocket: robot 1 steps into the pocket (the paper's rule:
    a step_back event, robot 1 giving way to robot 0), robot 0 passes, and both arrive."""
    world = World.of(_lane(), 0.4, [[4.5, 1.5], [5.5, 1.5]], [[10.5, 1.5], [0.5, 1.5]])
    pilots, negs = _fleet(world)
    events = _drive(negs, 1200, lambda t: all(p.at_target() for p in pilots))
    assert all(p.at_target() for p in pilots)
    backs = [(r, e.other) for r, e in events if e.kind == RightOfWayKind.STEP_BACK]
    assert backs == [(1, 0)]
    assert negs[1].step_backs == 1 and negs[0].rotations == 0


def test_a_follower_takes_the_cell_its_leader_is_leaving_before_the_leaders_disc_is_out():
    """Close following: robot 1 follows robot 0 east along the lane. Robot 0 hands on a cell it is leaving as
    soon as only the rest of its current leg sweeps it, riding on the token until its disc is out and
    narrowing its segment on it as it goes; robot 1 takes its leg into the cell at once but holds 2 r behind
    that segment, moving on as it narrows. So robot 1 follows closer than an exclusive hand-over allows
    (1.95 m here: the leader's disc out of the cell, 1.9 m, plus a tick), closer than waiting for its whole
    leg to keep 2 r from the leader's rest (1.8 m), and never within 2 r."""
    world = World.of(_lane(), 0.4, [[2.5, 1.5], [1.5, 1.5]], [[10.5, 1.5], [8.5, 1.5]])
    pilots, negs = _fleet(world)
    gaps, early = [], []

    def watch(t):
        a, b = pilots
        gap = math.hypot(a.x - b.x, a.y - b.y)
        assert gap >= 0.8 - 1e-6, f"contact at t={t}"
        if not a.standing and not b.standing:
            gaps.append(gap)
        early.extend(c for c, tok in negs[1].held.items() if any(st[0] == 0 for st in tok.standers))
        return all(p.at_target() for p in pilots)

    _drive(negs, 1200, watch)
    assert all(p.at_target() for p in pilots)
    assert early, "robot 0 never handed on a cell its disc was still in"
    assert min(gaps) < 1.2 and sorted(gaps)[len(gaps) // 2] < 1.5


def test_a_swap_keeps_one_robot_per_target():
    """Robot 1 is parked on the lane cell robot 0 must cross to reach its goal beyond: they trade goals by
    a two-party commit, and every target ends filled by one robot."""
    grid = _lane()
    r = simulate_negotiated(grid, 0.4, np.array([[1.5, 1.5], [5.5, 1.5]]), np.array([[10.5, 1.5], [5.5, 1.5]]),
                            {0: 0, 1: 1}, SimConfig(latency_s=0.1, jitter=0.0, stall_rate=0.0, max_sim_s=120),
                            np.random.default_rng(0), 9.0)
    assert r.complete and r.contacts == 0


def test_start_standers_allowed_to_retreat_keep_their_segments_apart():
    """Two robots whose start discs reach into one cell may both go to their centres without its token only
    if those two segments keep 2 r apart, and apart from the token's holder standing at its start;
    otherwise the higher number waits for the token."""
    from itertools import combinations

    from reformation.protocol.geometry import segment_distance

    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        r = float(rng.uniform(0.2, 0.49))
        pts: list = []
        while len(pts) < 6:
            p = rng.uniform(0, 4, 2)
            if all(np.hypot(*(p - q)) >= 2 * r for q in pts):
                pts.append(p)
        w = World.of(Grid(np.zeros((4, 4), dtype=bool), 1.0), r, pts, [[0.5, 0.5]])
        for c in list(w._at_start):
            free = [s for s in w.start_standers(c) if w.may_retreat(s[0], c)]
            hx, hy = w.starts[w.home(c)]
            for s1, s2 in combinations([(w.home(c), hx, hy, hx, hy, 0), *free], 2):
                checked += 1
                assert segment_distance(s1[1:3], s1[3:5], s2[1:3], s2[3:5]) >= 2 * r - 1e-9
    assert checked > 0


def _scatter(rng, n: int, r: float, size=(12.0, 6.0)) -> list:
    pts: list = []
    while len(pts) < n:
        p = rng.uniform((0.05, 0.05), (size[0] - 0.05, size[1] - 0.05))
        if all(np.hypot(*(p - q)) >= 2 * r + 1e-6 for q in pts):
            pts.append(p)
    return pts


@pytest.mark.parametrize("seed", range(8))
def test_off_centre_starts_and_targets_keep_apart_under_disturbances(seed):
    """Points anywhere (discs reaching into neighbour cells: lendings, standers, withdrawals) and targets
    packed 2 r apart: still no two discs ever overlap, under delays, reordering, 20 % loss and stalls."""
    rng = np.random.default_rng(100 + seed)
    r = 0.3
    pts = _scatter(rng, 20, r)
    starts, targets = pts[:10], pts[10:]
    cfg = SimConfig(latency_s=0.6, jitter=0.3, stall_rate=0.05, stall_max_s=5.0, max_sim_s=60)
    res = simulate_negotiated(OPEN, r, np.array(starts), np.array(targets), {k: k for k in range(10)}, cfg,
                              np.random.default_rng(seed), 12.0, loss=0.2)
    assert res.contacts == 0 and res.min_separation_m >= 2 * r - 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_a_lattice_tighter_than_a_cell_completes_under_disturbances(seed):
    """Nine targets 0.5 m apart (r = 0.2 m, 1 m map cells, so 0.5 m lock cells with every target on a
    corner): a robot settled on its point reaches into its neighbours' cells, so settling waits on the
    neighbours, keeps to its point only when its way back would crowd a neighbour's, and goes back to its
    centre when its point is in the way of a robot passing by."""
    targets = [[5.5 + 0.5 * i, 2.5 + 0.5 * j] for i in range(3) for j in range(3)]
    starts = [[0.5 + (k // 6), 0.5 + k % 6] for k in range(9)] + [[11.5, 5.5]]
    order = sorted(range(9), key=lambda k: (targets[k][0], targets[k][1]))
    r = simulate_negotiated(OPEN, 0.2, np.array(starts, float), np.array(targets, float),
                            {k: order[k] for k in range(9)}, SimConfig(max_sim_s=150),
                            np.random.default_rng(seed), 14.0)
    assert r.complete and r.contacts == 0 and r.min_separation_m >= 0.4 - 1e-6


def test_a_narrowed_lending_replaces_only_the_one_it_names():
    """A stander that gives up its way back stands on its point only: the holder swaps that lending for
    the point, and a late narrowing of a lending already struck off adds nothing."""
    world = World.of(OPEN, 0.4, [[0.5, 0.5], [1.35, 0.5]], [[5.5, 5.5], [6.5, 5.5]])
    holder = Negotiator(world, 0, Pilot(0, (0.5, 0.5), halves=False), 0)
    cell = (0, 0)
    assert holder.held[cell].standers == [(1, 1.35, 0.5, 1.5, 0.5, 0)]
    narrow = dict(run="", robot=1, to=0, epoch=0, cell=cell, origin=1, withdraw=True)
    holder.hear(CellRequest(ask=0, narrow_to=(1.35, 0.5, 1), **narrow))
    holder.step(0.0, 0.0)
    assert holder.held[cell].standers == [(1, 1.35, 0.5, 1.35, 0.5, 1)]
    holder.hear(CellRequest(ask=0, narrow_to=(1.35, 0.5, 2), **narrow))     # names lending 0, gone already
    holder.hear(CellRequest(ask=1, **narrow))                                # the point's own withdrawal
    holder.step(0.0, 0.1)
    assert holder.held[cell].standers == []


@pytest.mark.parametrize("cfg", [SimConfig(latency_s=0.05, jitter=0.0, stall_rate=0.0, max_sim_s=120),
                                 SimConfig(max_sim_s=120)], ids=["calm", "disturbed"])
def test_a_robot_lost_mid_run_closes_its_cells_and_the_others_go_round_it(cfg):
    """Three rows of four robots cross an open room; robot 5 dies a second in, in the middle row, right in
    front of robot 4. Its body stays where it stopped; the homes (or their deputies, robot 5 was home to
    cells itself) close the cells whose tokens it took with it, robot 4 goes round, and every living robot
    arrives without touching anyone, the lost one included."""
    starts = [[0.5 + (k % 4), 0.5 + 2 * (k // 4)] for k in range(12)]
    targets = [[11.5 - (k % 4), 0.5 + 2 * (k // 4)] for k in range(12)]
    r = simulate_negotiated(OPEN, 0.4, np.array(starts, float), np.array(targets, float), {k: k for k in range(12)},
                            cfg, np.random.default_rng(0), 12.0, deaths={5: 1.0})
    # no spare: its goal then (it may have traded by then) is given up, and the run ends with the rest filled
    assert r.dead == [5] and not r.complete and len(r.unfilled) == 1 and r.unfilled == r.unfillable
    assert math.isfinite(r.makespan_s)
    assert r.contacts == 0 and r.min_separation_m >= 0.8 - 1e-6 and r.closed_cells >= 1


def test_a_lost_robots_target_goes_to_the_lowest_numbered_spare():
    """The same crossing with two spares standing by (robots 12 and 13): after robot 5 is lost, every living
    robot tells the census taker (robot 0, the lowest number alive) its goal, and again whenever a trade moves
    it; the one target nobody claims goes to one spare (the lowest-numbered when it is given: goal swaps with
    spares move who the spares are), and the formation completes. A robot that followed robot 5 closely and
    stands beside its body cannot leave and gives its goal up: that one goes to a spare too, and no more."""
    starts = [[0.5 + (k % 4), 0.5 + 2 * (k // 4)] for k in range(12)] + [[5.5, 5.5], [6.5, 0.5]]
    targets = [[11.5 - (k % 4), 0.5 + 2 * (k // 4)] for k in range(12)]
    r = simulate_negotiated(OPEN, 0.4, np.array(starts, float), np.array(targets, float), {k: k for k in range(12)},
                            SimConfig(max_sim_s=120), np.random.default_rng(0), 12.0, deaths={5: 1.0})
    assert r.complete and r.unfilled == [] and r.contacts == 0
    # the lost robot's goal then (it may have traded by then), and each goal given up
    assert len(r.taken) == 1 + len(r.given_up) and r.unfillable == []
    assert len({k for _, k in r.taken}) == len(r.taken)


def _five() -> list[Negotiator]:
    """Robots 0-4 in a row on the open map; targets 0-3 given 0->0, 1->1, 2->3, 3->2; robot 4 a spare."""
    starts = [[0.5 + 2 * k, 0.5] for k in range(5)]
    targets = [[0.5 + 2 * k, 5.5] for k in range(4)]
    world = World.of(OPEN, 0.4, starts, targets)
    goals = {0: 0, 1: 1, 2: 3, 3: 2, 4: None}
    return [Negotiator(world, r, Pilot(r, tuple(starts[r]), halves=False), goals[r]) for r in range(5)]


def _replies(out) -> list[bool]:
    return [m.accept for m in out if isinstance(m, SwapReply)]


def test_goal_trades_wait_while_a_census_is_taken():
    """After a loss a robot tells the census taker its goal and trades none until the taker says it has heard
    everyone: an offer meanwhile is refused, one after the taker's done is taken."""
    r1 = _five()[1]
    r1.peer_lost(2)
    out = r1.step(0.0, 0.0)
    assert [(m.to, m.goal, m.round) for m in out if isinstance(m, GoalCensus)] == [(0, 1, 1)]
    offer = dict(run="", robot=3, to=1, epoch=0, goal=2, goal_version=0, their_goal=1, their_version=0, cell=(2, 0))
    r1.hear(SwapOffer(offer=1, **offer))
    assert _replies(r1.step(0.0, 0.1)) == [False] and r1.goal == 1
    r1.hear(CensusAck(run="", robot=0, to=1, epoch=0, round=1, done=True))
    r1.hear(SwapOffer(offer=2, **offer))
    assert _replies(r1.step(0.0, 0.2)) == [True] and r1.goal == 2


@pytest.mark.parametrize("stale", [True, False], ids=["offered-on-an-old-goal", "offered-on-my-goal"])
def test_an_offer_on_an_old_goal_is_refused_and_the_cell_asked_for_again_at_once(stale):
    """Robot 1 waits for a cell robot 3 stands in (deferred: it would ask again only after four resend
    periods). Robot 3 offers a trade for the goal robot 1 had when it asked, and drops its request once
    refused: robot 1 asks again at once, with its goal as it is now. A refusal on its goal as it is (here:
    a census under way) leaves the request where it was."""
    r1 = _five()[1]
    cell = (2, 0)
    r1.wants[cell] = Want(ask=7, to=3, wall=0.0, deferred_by=3)
    if not stale:
        r1.peer_lost(4)                                  # a census under way: it trades no goal
        r1.step(0.0, 0.0)
    offer = dict(run="", robot=3, to=1, epoch=0, goal=2, goal_version=0, cell=cell, offer=1)
    r1.hear(SwapOffer(their_goal=0 if stale else 1, their_version=0, **offer))
    out = r1.step(0.0, 0.1)
    assert _replies(out) == [False] and r1.goal == 1
    asked = [(m.to, tuple(m.cell), m.ask, m.goal) for m in out if isinstance(m, CellRequest) and not m.withdraw]
    assert asked == ([(3, cell, 7, 1)] if stale else [])


@pytest.mark.parametrize("speed", [10.0, 1.0], ids=["fast-run", "slow-run"])
def test_a_deferred_request_is_asked_again_after_simulated_seconds_or_four_resend_periods(speed):
    """A deferred request is asked again once ``DEFERRED_RESEND_S`` simulated s passed (four wall-clock
    resend periods alone made it 12 simulated s at --speed 10), and never later than four periods (the
    holder forgets a request not repeated for ``REQUEST_TTL_WALL_S``)."""
    r1 = _five()[1]
    cell = (2, 0)
    r1.wants[cell] = Want(ask=7, to=3, wall=0.0, deferred_by=3, t=0.0)
    due = min(DEFERRED_RESEND_S / speed, DEFERRED_RESENDS * r1.resend_wall_s)
    assert r1._resend_due(r1.wants[cell], speed) == pytest.approx(due)

    def asked(wall):
        out = r1.step(wall * speed, wall)
        return [m.to for m in out if isinstance(m, CellRequest) and tuple(m.cell) == cell and not m.withdraw]

    assert asked(0.9 * due) == []
    assert asked(due + 1e-9) == [3]


@pytest.mark.parametrize("pending", [2, None], ids=["pending-counted", "pending-untold"])
def test_a_goal_halfway_through_a_trade_is_counted_as_claimed(pending):
    """Robot 1 offered robot 3 its goal 1 for 3's goal 2; 3 accepted (it now claims 1) and robot 2 (goal 3)
    is lost before 1 hears the reply. Robot 1 tells its goal and, pending, goal 2: the taker gives the spare
    only goal 3, the lost robot's. Untold, goal 2 would look lost too and go to the spare, and once robot 1
    hears the reply two robots would claim it."""
    r0 = _five()[0]
    r0.peer_lost(2)
    r0.step(0.0, 0.0)
    for robot, goal, pend in ((1, 1, pending), (3, 1, None), (4, None, None)):
        r0.hear(GoalCensus(run="", robot=robot, to=0, epoch=0, goal=goal, round=1, pending=pend))
    out = r0.step(0.0, 0.1)
    assert [(m.to, m.goal) for m in out if isinstance(m, TakeGoal)] == [(4, 3 if pending is not None else 2)]
    assert sorted(m.to for m in out if isinstance(m, CensusAck) and m.done) == [1, 3, 4]


def test_a_goal_handed_on_in_a_rotation_stays_claimed_until_its_holder_tells():
    """After robot 2's loss robots 1, 3 and 4 rotate goals: 1 gives goal 1 to 3, 3 gives goal 2 to 4, and 4
    (a spare) gives nothing to 1. Robot 1's tell comes first and says 3 has goal 1 now. Goal 2 is then in
    flight (3 has not told where it went): the taker keeps it claimed and gives the spares only goal 3, the
    lost robot's. Counted unclaimed, goal 2 would go to a spare while robot 4 takes it in the rotation."""
    r0 = _five()[0]
    r0.peer_lost(2)
    r0.step(0.0, 0.0)
    for robot, goal in ((1, 1), (3, 2), (4, None)):
        r0.hear(GoalCensus(run="", robot=robot, to=0, epoch=0, goal=goal, round=1, tell=1, version=0))
    r0.hear(GoalCensus(run="", robot=1, to=0, epoch=0, goal=None, round=1, tell=2, version=1, gave=[(3, 1, 1)]))
    out = r0.step(0.0, 0.1)
    assert [(m.to, m.goal) for m in out if isinstance(m, TakeGoal)] == [(1, 3)]


def test_a_goal_cut_off_by_closed_cells_is_given_up_and_told():
    """After robot 2's loss the taker passes on the cells it knows closed; robot 3's goal (target 2, in a cell
    robot 2 was home to) lies in one. Robot 3 gives the goal up, says it cannot reach target 2, and takes
    it in no trade."""
    r3 = _five()[3]
    r3.pilot.start(0.0)
    r3.peer_lost(2)
    r3.step(0.0, 0.0)
    cell = r3.g.target_cells[2]
    r3.hear(CensusAck(run="", robot=0, to=3, epoch=0, round=1, done=True, closed=[cell]))
    out = r3.step(0.0, 0.1)
    assert r3.goal is None and r3.cannot == {2} and cell in r3.closed
    assert [(m.goal, m.cannot) for m in out if isinstance(m, GoalCensus)] == [(None, [2])]
    offer = dict(run="", robot=1, to=3, epoch=0, goal=2, goal_version=5, their_goal=None,
                 their_version=r3.goal_version, cell=(6, 0))
    r3.hear(SwapOffer(offer=1, **offer))
    assert _replies(r3.step(0.0, 0.2)) == [False] and r3.goal is None


def test_a_spare_that_cannot_reach_a_target_refuses_it_and_the_target_is_declared_unfillable():
    """Robot 2 (goal 3) is lost and target 3's cell is closed with it. The taker (robot 0) offers target 3
    to spare 4, which refuses (it cannot reach it); with no other spare the taker declares target 3
    unfillable, and says so (a robot's state carries it)."""
    negs = _five()
    r0, r4 = negs[0], negs[4]
    for r in (r0, r4):
        r.peer_lost(2)
        r.step(0.0, 0.0)
    r4.hear(CensusAck(run="", robot=0, to=4, epoch=0, round=1, done=True, closed=[r4.g.target_cells[3]]))
    r4.step(0.0, 0.05)
    for robot, goal in ((1, 1), (3, 2), (4, None)):
        r0.hear(GoalCensus(run="", robot=robot, to=0, epoch=0, goal=goal, round=1, tell=1))
    offers = [m for m in r0.step(0.0, 0.1) if isinstance(m, TakeGoal)]
    assert [(m.to, m.goal) for m in offers] == [(4, 3)] and r0.unfillable == []
    r4.hear(offers[0])
    replies = [m for m in r4.step(0.0, 0.15) if isinstance(m, TakeReply)]
    assert [(m.accept, m.cannot) for m in replies] == [(False, True)] and r4.goal is None and 3 in r4.cannot
    r0.hear(replies[0])
    out = r0.step(0.0, 0.2)
    assert not any(isinstance(m, TakeGoal) for m in out) and r0.unfillable == [3]


def test_a_robot_lost_in_a_one_lane_door_ends_the_run_with_the_cut_off_targets_named():
    """door-12: robot 3 dies in the door's lane (simulated t = 5 s), so no robot still west of it can reach
    any target east. Every robot cut off gives its goal up, the taker declares those targets unfillable,
    and the run ends well before its time bound, FAILED, with the robots already through on their targets
    and no contact."""
    from reformation.coordinator.planning.lower_bound import lower_bound
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.types import Method
    from reformation.coordinator.scenarios.load import load_scenario

    sc = load_scenario("scenarios/door-12.toml")
    grid = sc.grid()
    asg = {a.robot: a.target for a in plan(sc.problem(), Method.OPTIMAL).assignment}
    lb = lower_bound(grid, sc.robots, sc.targets, sc.robot_radius).seconds
    cfg = SimConfig(latency_s=0.05, jitter=0.0, stall_rate=0.0, max_sim_s=150)
    r = simulate_negotiated(grid, sc.robot_radius, sc.robots, sc.targets, asg, cfg, np.random.default_rng(0), lb,
                            deaths={3: 5.0}, detect_wall_s=2.0)
    assert r.dead == [3] and r.contacts == 0
    assert math.isfinite(r.makespan_s) and r.makespan_s < 60.0 and not r.complete
    assert r.unfilled == r.unfillable and 1 < len(r.unfillable) < 12     # cut off, beyond its own target


def test_a_home_hands_an_untouched_token_on_only_once_its_witness_knows():
    """Robot 2 is home to cell (5, 3), whose witness is robot 3 (the next nearest start). Asked for it, robot 2
    first tells robot 3 (HomeTouch) and hands the token on only once robot 3 has acknowledged: should robot 2
    be lost, robot 3 knows which of its tokens may be anywhere and which never left it."""
    r2 = _five()[2]
    cell = (5, 3)
    assert r2.world.home(cell) == 2 and r2.world.witness(cell) == 3 and cell in r2.untouched
    r2.hear(CellRequest(run="", robot=3, to=2, epoch=0, cell=cell, origin=3, ask=1, vertex=(6, 3), toward=cell))
    out = r2.step(0.0, 0.0)
    touch = [m for m in out if isinstance(m, HomeTouch)]
    assert [(m.to, m.cells, m.untouch) for m in touch] == [(3, [cell], False)]
    assert not any(isinstance(m, CellGrant) for m in out)
    r2.hear(HomeTouchAck(run="", robot=3, to=2, epoch=0, n=touch[0].n))
    out = r2.step(0.0, 0.1)
    assert [(m.to, tuple(m.cell)) for m in out if isinstance(m, CellGrant)] == [(3, cell)] and cell not in r2.untouched


def test_the_witness_takes_over_the_untouched_tokens_of_a_lost_home_and_no_other():
    """Robot 3 witnesses cells of robot 2's home column 5. Robot 2 told it it touched (5, 3) and then lost:
    robot 3 takes over the tokens of (5, 0), (5, 1), (5, 2), (5, 4) and (5, 5), never touched (robot 2's
    body is in none of them, and no other token of them exists), but not (5, 3), nor the cells whose
    witness is another robot, nor the cells robot 2's start reached into."""
    r3 = _five()[3]
    r3.hear(HomeTouch(run="", robot=2, to=3, epoch=0, cells=[(5, 3)], n=1))
    acks = [m for m in r3.step(0.0, 0.0) if isinstance(m, HomeTouchAck)]
    assert [(m.to, m.n) for m in acks] == [(2, 1)]
    r3.peer_lost(2)
    taken = sorted(c for c in r3.held if r3.world.home(c) == 2)
    assert taken == [(5, 0), (5, 1), (5, 2), (5, 4), (5, 5)]
    assert all(r3.world.witness(c) == 3 for c in taken) and r3.world.start_cells(2) == {(4, 0)}
