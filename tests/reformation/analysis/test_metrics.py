"""The pure metrics on hand-built message lists with figures known by hand (see cases.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np
import pytest

from reformation.analysis.metrics import bus_metrics, run_metrics, sequence_gaps
from reformation.analysis.tracks import build_track, passed_corners, proximity
from reformation.protocol.kinds import Phase, RobotMode
from reformation.protocol.messages import Arrival, CoordinatorStatus, MoveGrant, Reassignment, RobotPlan, RobotState
from tests.reformation.analysis.cases import RUN, crossing_run, setup_message, state


def test_crossing_totals_exact():
    m = run_metrics(crossing_run())
    t = m.totals
    assert (t.robots, t.targets, t.assigned, t.arrived) == (4, 3, 3, 3)
    assert t.complete
    assert t.makespan_s == 10.0
    assert t.total_length == 20.0
    assert t.mean_length == pytest.approx(20.0 / 3)
    assert t.total_executed_length == 20.0
    assert t.collisions == 3
    assert t.yields == 2
    assert t.deadlock_resolutions == 0 and t.reassignments == 0
    assert t.robots_lost == () and t.targets_unfilled == ()
    assert t.planning_seconds == 0.25
    assert t.sim_duration_s == 23.0
    assert (t.method, t.scenario, t.run) == ("optimal", "crossing", RUN)


def test_crossing_contact_episodes_exact():
    contacts = run_metrics(crossing_run()).contacts
    assert [(c.a, c.b) for c in contacts] == [(2, 3), (0, 1), (2, 3)]
    first, cross, second = contacts
    assert (cross.t_start, cross.t_end) == (pytest.approx(4.30), pytest.approx(5.70))
    assert cross.min_distance == pytest.approx(0.0, abs=1e-9)
    assert (first.t_start, first.t_end) == (pytest.approx(4.15), pytest.approx(5.85))
    assert (second.t_start, second.t_end) == (pytest.approx(14.15), pytest.approx(15.85))
    assert first.min_distance == pytest.approx(0.5)


def test_crossing_per_robot_exact():
    robots = {r.robot: r for r in run_metrics(crossing_run()).robots}
    r0, r1, r2, r3 = robots[0], robots[1], robots[2], robots[3]
    assert (r0.target, r1.target, r2.target, r3.target) == (0, 1, 2, None)
    assert (r0.planned_length, r1.planned_length, r2.planned_length, r3.planned_length) == (10.0, 10.0, 0.0, 0.0)
    assert (r0.arrival_t, r1.arrival_t, r2.arrival_t, r3.arrival_t) == (10.0, 10.0, 0.0, None)
    assert (r0.start_t, r1.start_t, r2.start_t, r3.start_t) == (0.0, 0.0, None, 0.0)
    assert (r0.yields_given, r1.yields_given, r2.yields_given, r3.yields_given) == (0, 1, 0, 1)
    assert (r0.yields_received, r1.yields_received, r2.yields_received, r3.yields_received) == (1, 0, 1, 0)
    # robot 3 stands still in mode waiting t 21..23, but idle (no target): not waiting; robot 2 has arrived
    assert (r0.waiting_s, r1.waiting_s, r2.waiting_s, r3.waiting_s) == (0.0, 0.0, 0.0, 0.0)
    assert r3.executed_length == 20.0            # idle: its recorded track
    assert r2.min_separation == pytest.approx(0.5) and r2.nearest == 3
    assert r0.min_separation == pytest.approx(0.0, abs=1e-9) and r0.nearest == 1


def test_resume_events_are_not_yields():
    m = run_metrics(crossing_run())
    assert [(y.robot, y.other, y.t) for y in m.yields] == [(1, 0, 4.0), (3, 2, 9.0)]


def test_parked_side_by_side_at_exactly_two_radii_is_not_contact():
    msgs = [setup_message([(0, 0, 0.0, [(0, 0), (0, 0)]), (1, 1, 0.0, [(1, 0), (1, 0)])],
                          [(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.0), (1.0, 0.0)])]
    msgs += [state(r, t, r * 1.0, 0, RobotMode.ARRIVED, r) for t in range(3) for r in (0, 1)]
    assert run_metrics(msgs).totals.collisions == 0


@pytest.mark.parametrize("announced", [[(1.0, 0.0), (1.0, 1.0)], [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]])
def test_corner_announced_in_next_is_not_cut(announced):
    # A turns the corner (1, 0) between two samples; B sits 0.28 m off the diagonal but 0.7 m off the path.
    a = build_track(0, [0.0, 2.0], [0.0, 1.0], [0.0, 1.0], [announced, [(1.0, 1.0)]])
    assert a.xy.tolist() == [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
    assert a.t.tolist() == [0.0, 1.0, 2.0]
    b = build_track(1, [0.0, 2.0], [0.3, 0.3], [0.7, 0.7])
    assert len(proximity([a, b], 0.4).contacts) == 0
    straight = build_track(0, [0.0, 2.0], [0.0, 1.0], [0.0, 1.0])
    assert len(proximity([straight, b], 0.4).contacts) == 1


def test_passed_corners():
    path = [(0, 0), (1, 0), (2, 0), (2, 5)]
    assert passed_corners((0, 0), path, (2, 1)) == [(1, 0), (2, 0)]
    assert passed_corners((0, 0), path[1:], (2, 1)) == [(1, 0), (2, 0)]     # without its own position
    assert passed_corners((0, 0), path, (0.5, 0)) == []                       # still on the first segment
    assert passed_corners((0, 0), path, (7, 7)) == [tuple(p) for p in path[1:]]   # all of it, then on
    assert passed_corners((0, 0), [(1, 0)], (1, 2)) == [(1, 0)]              # its grant ended at a corner
    assert passed_corners((0, 0), [(0, 0), (3, 0)], (2, 0)) == []             # straight: no corner


def test_lost_robot_and_reassignment():
    robots = [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)]
    targets = [(0.0, 5.0), (10.0, 5.0)]
    msgs = [setup_message([(0, 0, 5.0, [(0, 0), (0, 5)]), (1, 1, 5.0, [(10, 0), (10, 5)])], robots, targets)]
    msgs += [state(r, 0, *robots[r], RobotMode.READY) for r in range(3)]
    msgs.append(state(1, 1, 10, 1, RobotMode.MOVING, 1))              # robot 1 dies at (10, 1)
    msgs.append(CoordinatorStatus(run=RUN, phase=Phase.EXECUTING, t=2.0, robots_known=2, robots_total=3,
                                  assigned=2, arrived=0, lost=[1]))
    msgs.append(Reassignment(run=RUN, target=1, old_robot=1, new_robot=2, reason="robot lost", t=2.0))
    msgs.append(RobotPlan(run=RUN, robot=2, plan_id=1, target=1,
                          path=[(20.0, 0.0), (13.0, 5.0), (10.0, 5.0)]))
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=5.0, x=0, y=5, distance=5.0))
    msgs.append(Arrival(run=RUN, robot=2, target=1, t=12.0, x=10, y=5, distance=11.0))
    msgs.append(state(0, 5, 0, 5, RobotMode.ARRIVED, 0))
    msgs.append(state(2, 12, 10, 5, RobotMode.ARRIVED, 1))
    m = run_metrics(msgs)
    t = m.totals
    assert t.robots_lost == (1,) and t.reassignments == 1
    assert (t.assigned, t.arrived, t.complete, t.makespan_s) == (2, 2, True, 12.0)
    robots_m = {r.robot: r for r in m.robots}
    assert robots_m[1].lost and robots_m[1].target is None
    assert robots_m[2].target == 1
    assert robots_m[2].planned_length == pytest.approx(math.hypot(7, 5) + 3)
    assert t.total_length == pytest.approx(5 + math.hypot(7, 5) + 3)


def test_unfinished_run_has_no_makespan_and_unfilled_targets():
    msgs = [setup_message([(0, 0, 5.0, [(0, 0), (0, 5)]), (1, 1, 5.0, [(10, 0), (10, 5)])],
                          [(0.0, 0.0), (10.0, 0.0)], [(0.0, 5.0), (10.0, 5.0)])]
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=5.0, x=0, y=5, distance=5.0))
    msgs.append(state(0, 5, 0, 5, RobotMode.ARRIVED, 0))
    msgs.append(state(1, 5, 10, 4.5, RobotMode.WAITING, 1))      # 0.5 m short of its target
    t = run_metrics(msgs).totals
    assert t.makespan_s is None and not t.complete
    assert t.targets_unfilled == (1,)


def test_completion_is_judged_by_position_in_the_final_states():
    """An arrival event is not enough: the robot stepped off its target (1.4 m) and the run is incomplete;
    a robot passing over a target does not fill it."""
    msgs = [setup_message([(0, 0, 5.0, [(0, 0), (0, 5)])], [(0.0, 0.0)], [(0.0, 5.0)])]
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=5.0, x=0, y=5, distance=5.0))
    msgs.append(state(0, 5, 0, 5, RobotMode.ARRIVED, 0))
    msgs.append(state(0, 7, 1.4, 5, RobotMode.ARRIVED, 0))
    t = run_metrics(msgs).totals
    assert not t.complete and t.targets_unfilled == (0,)
    msgs[-1] = state(0, 7, 0, 5, RobotMode.MOVING, 0)
    assert not run_metrics(msgs).totals.complete
    msgs[-1] = state(0, 7, 0.02, 5, RobotMode.ARRIVED, 0)
    assert run_metrics(msgs).totals.complete


def test_robot_that_left_its_target_arrives_when_it_is_back():
    msgs = [setup_message([(0, 0, 1.0, [(0, 0), (1, 0)])], [(0.0, 0.0)], [(1.0, 0.0)])]
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=1.0, x=1, y=0, distance=1.0))
    modes = [RobotMode.MOVING, RobotMode.ARRIVED, RobotMode.MOVING, RobotMode.ARRIVED, RobotMode.ARRIVED]
    xs = [0, 1, 0.5, 1, 1]
    msgs += [state(0, t, xs[t], 0, modes[t], 0) for t in range(5)]
    r = run_metrics(msgs).robots[0]
    assert r.arrival_t == 3.0
    assert run_metrics(msgs).totals.makespan_s == 3.0


def test_start_time_is_the_last_instant_at_the_start():
    msgs = [setup_message([(0, 0, 2.0, [(0, 0), (2, 0)])], [(0.0, 0.0)], [(2.0, 0.0)])]
    xs = [0, 0, 0, 0, 1, 2]
    msgs += [state(0, t, xs[t], 0, RobotMode.MOVING, 0) for t in range(6)]
    assert run_metrics(msgs).robots[0].start_t == 3.0


def test_no_states_warns():
    m = run_metrics([setup_message([], [], [])])
    assert any("no robot states" in w for w in m.warnings)


@dataclass
class _Entry:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    msg: object
    payload: bytes


def test_sequence_gaps():
    assert sequence_gaps([0, 1, 2, 3]) == 0
    assert sequence_gaps([0, 1, 4, 5]) == 2
    assert sequence_gaps([0, 2, 1, 3]) == 0           # reordered by one, nothing lost
    assert sequence_gaps([0, 1, 2, 0, 1, 3]) == 1     # a restart, then one gap
    assert sequence_gaps([5, 5, 6]) == 0


def test_bus_metrics_exact():
    ms = 1_000_000
    entries = []
    for k, seq in enumerate([0, 1, 2, 4, 5]):        # seq 3 lost
        msg = RobotState(run=RUN, robot=0, seq=seq, t=k, x=0, y=0, mode=RobotMode.MOVING)
        entries.append(_Entry("reform/r/robot/0/state", k * 100 * ms + (k + 1) * ms, k * 100 * ms, 0, msg, b"x" * 10))
    entries.append(_Entry("reform/r/robot/1/state", 0, 0, 7, None, b"garbage"))
    channels, totals = bus_metrics(entries)
    c0, c1 = channels
    assert c0.topic == "reform/r/robot/0/state" and c0.kind == "robot_state"
    assert (c0.count, c0.lost, c0.bytes) == (5, 1, 50)
    assert c0.rate_hz == pytest.approx(4 / 0.404)
    assert c0.latency_p50_ms == pytest.approx(3.0)
    assert c0.latency_p99_ms == pytest.approx(4.96)
    assert (c1.count, c1.kind, c1.lost) == (1, "?", 0)
    assert (totals.messages, totals.bytes, totals.lost, totals.undecoded) == (6, 57, 1, 1)


def _brute(tracks, contact, dt=0.05):
    """Reference: every pair at every resampled instant."""
    import numpy as np

    from reformation.analysis.tracks import _runs, resample

    clock, pos = resample(tracks, dt)
    robots = [tr.robot for tr in tracks]
    mins, episodes = {}, []
    for a in range(len(tracks)):
        for b in range(a + 1, len(tracks)):
            d = np.hypot(*(pos[:, a] - pos[:, b]).T)
            for r, o in ((a, b), (b, a)):
                if d.min() < mins.get(robots[r], (math.inf,))[0]:
                    mins[robots[r]] = (float(d.min()), robots[o])
            episodes += [(robots[a], robots[b], float(clock[s])) for s, _ in _runs(d < contact - 1e-9)]
    return mins, sorted(episodes, key=lambda e: (e[2], e[0], e[1]))


@pytest.mark.parametrize("seed", range(4))
def test_proximity_pruning_matches_brute_force(seed):
    import numpy as np

    rng = np.random.default_rng(seed)
    tracks = []
    for r in range(12):
        t = np.sort(rng.uniform(0, 30, 40))
        xy = np.cumsum(rng.normal(0, 1.5, (40, 2)), axis=0) + rng.uniform(0, 25, 2)
        tracks.append(build_track(r, t, xy[:, 0], xy[:, 1]))
    prox = proximity(tracks, 1.0)
    mins, episodes = _brute(tracks, 1.0)
    assert [(c.a, c.b, round(c.t_start, 6)) for c in prox.contacts] == [(a, b, round(t, 6)) for a, b, t in episodes]
    assert len(episodes) > 0
    for r, (d, other) in mins.items():
        assert prox.min_separation[r] == pytest.approx(d, abs=1e-9)
        assert prox.nearest[r] == other


def test_corners_granted_after_a_state_come_from_the_grants():
    """States far apart (a big fleet reports slowly): the first state announced only (1, 0) ahead, the corner
    (2, 0) was granted later. With the route rebuilt from the MoveGrants and the states' ``reached``, the track
    goes through both corners instead of the chord that would pass robot B."""
    route = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 1.0)]
    t, x, y = [0.0, 3.0], [0.0, 2.0], [0.0, 1.0]
    a = build_track(0, t, x, y, [[(1.0, 0.0)], []], route=route, reached=[0, 3])
    assert a.xy.tolist() == [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    b = build_track(1, [0.0, 3.0], [1.5, 1.5], [0.75, 0.75])          # 0.75 m off the route, 0.2 m off the chord
    assert len(proximity([a, b], 0.5).contacts) == 0
    from_next = build_track(0, t, x, y, [[(1.0, 0.0)], []])
    assert len(proximity([from_next, b], 0.5).contacts) == 1


def test_run_metrics_rebuild_each_route_from_the_grants():
    """The same through run_metrics (radius 0.5 m): B stands on the chord, 1.5 m off the route A was granted."""
    msgs = [MoveGrant(run=RUN, robot=0, version=1, first=0, points=[(0.0, 0.0), (3.0, 0.0)], target=None),
            MoveGrant(run=RUN, robot=0, version=2, first=1, points=[(3.0, 0.0), (6.0, 0.0), (6.0, 3.0)], target=None),
            state(0, 0.0, 0.0, 0.0, RobotMode.MOVING),
            msgspec.structs.replace(state(0, 3.0, 6.0, 3.0, RobotMode.IDLE), reached=3),
            state(1, 0.0, 4.5, 2.25, RobotMode.IDLE), state(1, 3.0, 4.5, 2.25, RobotMode.IDLE)]
    assert run_metrics(msgs).totals.collisions == 0
    no_grants = [m for m in msgs if not isinstance(m, MoveGrant)]
    assert run_metrics(no_grants).totals.collisions == 1


def test_a_run_with_a_clearance_counts_the_episodes_closer_than_two_radii_plus_it():
    """Parked 1.2 m apart (r = 0.5): no contact, but a breach of a 0.3 m clearance; none without one."""
    msgs = [setup_message([(0, 0, 0.0, [(0, 0), (0, 0)]), (1, 1, 0.0, [(1.2, 0), (1.2, 0)])],
                          [(0.0, 0.0), (1.2, 0.0)], [(0.0, 0.0), (1.2, 0.0)])]
    msgs += [state(r, t, r * 1.2, 0, RobotMode.ARRIVED, r) for t in range(3) for r in (0, 1)]
    plain = run_metrics(msgs).totals
    msgs[0] = msgspec.structs.replace(msgs[0], clearance_m=0.3)
    wide = run_metrics(msgs).totals
    assert (plain.collisions, plain.clearance_breaches) == (0, 0)
    assert (wide.collisions, wide.clearance_breaches, wide.clearance_m) == (0, 1, 0.3)


def test_sum_of_costs_counts_each_robot_until_it_last_came_to_rest_spares_included():
    from reformation.analysis.metrics import sum_of_costs
    from reformation.analysis.tracks import Track

    moving = Track(0, np.array([0.0, 4.0, 6.0, 9.0]), np.array([[0, 0], [4, 0], [4, 0], [5, 0]], float))
    back = Track(1, np.array([0.0, 2.0, 5.0]), np.array([[0, 3], [1, 3], [0, 3]], float))
    still = Track(2, np.array([0.0, 9.0]), np.array([[9, 9], [9, 9]], float))
    assert sum_of_costs({0: moving, 1: back, 2: still}, 0.0) == pytest.approx(9.0 + 5.0 + 0.0)
    assert sum_of_costs({0: moving}, 1.0) == pytest.approx(8.0)


def test_an_inbox_written_by_many_robots_counts_gaps_per_sender():
    """Negotiation inboxes: every sender numbers its own messages on the key, so gaps are per sender."""
    from reformation.protocol.messages import CellAck

    entries = []
    for k, (sender, seq) in enumerate([(1, 0), (2, 0), (1, 1), (2, 1), (1, 2), (2, 3)]):   # robot 2's seq 2 lost
        msg = CellAck(run=RUN, robot=sender, to=0, seq=seq, cell=(0, 0), version=k)
        entries.append(_Entry("reform/r/robot/0/mx", k * 1000, k * 1000, 0, msg, b"x"))
    channels, totals = bus_metrics(entries)
    assert [c.lost for c in channels] == [1] and totals.lost == 1
