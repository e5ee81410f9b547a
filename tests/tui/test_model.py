"""The dashboard model: pure updates from protocol messages."""

from __future__ import annotations

import numpy as np

from reformation.protocol.kinds import Phase, RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    CoordinatorStatus,
    PlannedPath,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
)
from reformation.tui.model import EventKind, Liveness, Model

RUN = "r1"


def state(robot=7, t=1.0, x=1.0, y=2.0, mode=RobotMode.MOVING, **kw):
    return RobotState(run=RUN, robot=robot, t=t, x=x, y=y, mode=mode, **kw)


def test_state_updates_pose_mode_distances_and_trail():
    m = Model()
    m.apply(state(x=1.0, distance_done=1.0, distance_left=3.0, target=2), 10)
    m.apply(state(x=2.0, t=2.0, distance_done=2.0, distance_left=2.0, target=2), 20)
    r = m.robots[7]
    assert (r.x, r.y, r.mode, r.target) == (2.0, 2.0, RobotMode.MOVING, 2)
    assert r.progress == 0.5
    assert list(r.trail) == [(1.0, 2.0), (2.0, 2.0)]
    assert m.t == 2.0 and m.run == RUN and m.messages == 2
    assert m.total_distance == 2.0
    assert m.age_s(7, 1_000_000_020) == 1.0


def test_every_message_is_applied_and_bumps_the_version():
    m = Model()
    v0 = m.version
    for i in range(500):
        m.apply(state(t=i * 0.1, x=i * 0.5), i)
    assert m.version == v0 + 500
    assert m.messages == 500
    assert m.robots[7].x == 499 * 0.5


def test_yield_event_names_both_robots():
    m = Model()
    m.apply(RightOfWay(run=RUN, event=RightOfWayKind.YIELD, robot=7, other=3, t=4.0, x=0, y=0), 5)
    m.apply(RightOfWay(run=RUN, event=RightOfWayKind.RESUME, robot=7, other=3, t=6.0, x=0, y=0), 6)
    assert [e.text for e in m.events] == ["7 gives way to 3", "7 goes on after 3"]
    assert m.events[0].kind is EventKind.YIELD and m.events[0].robots == (7, 3)
    assert m.robots[7].yields == 1


def test_step_backs_are_counted_per_robot_and_logged_naming_both():
    m = Model()
    for t, robot, other in ((4.0, 7, 3), (5.0, 7, 2), (6.0, 5, 3)):
        m.apply(RightOfWay(run=RUN, event=RightOfWayKind.STEP_BACK, robot=robot, other=other, t=t, x=0, y=0), 5)
    assert [e.text for e in m.events] == ["robot 7 steps back for robot 3", "robot 7 steps back for robot 2",
                                          "robot 5 steps back for robot 3"]
    assert {e.kind for e in m.events} == {EventKind.STEP_BACK} and m.events[0].robots == (7, 3)
    assert (m.robots[7].step_backs, m.robots[5].step_backs, m.step_backs) == (2, 1, 3)
    assert m.robots[7].yields == 0 and m.t == 6.0          # a step-back is not a yield


def test_dropout_by_liveliness_and_status_is_reported_once():
    m = Model()
    m.apply(state(robot=4), 1)
    m.apply(Liveness(4, False), 2)
    m.apply(CoordinatorStatus(run=RUN, phase=Phase.EXECUTING, t=3.0, robots_known=4, robots_total=5,
                              assigned=4, arrived=0, lost=[4]), 3)
    assert m.robots[4].mode is RobotMode.LOST and m.lost == {4}
    assert [e.kind for e in m.events].count(EventKind.DROPOUT) == 1
    m.apply(state(robot=4, mode=RobotMode.MOVING), 4)
    assert m.lost == set() and m.robots[4].mode is RobotMode.MOVING


def test_plan_sets_path_and_makes_an_event():
    m = Model()
    m.apply(RobotPlan(run=RUN, robot=3, plan_id=2, target=5, path=[(0, 0), (3, 4)]), 1)
    r = m.robots[3]
    assert r.path == [(0, 0), (3, 4)] and r.target == 5 and (r.x, r.y) == (0, 0)
    assert m.events[-1].text == "3 to target 5 (5.0 m)"


def test_demo_run_end_to_end(demo_samples):
    m = Model()
    for s in demo_samples:
        m.apply(s.msg, s.recv_ns)
    assert m.phase is Phase.COMPLETE and m.shutdown == "formation complete"
    assert (m.arrived, m.total) == (4, 4)
    assert m.lost == {1}
    assert m.robots[4].target == 1 and m.robots[4].mode is RobotMode.ARRIVED
    kinds = {e.kind for e in m.events}
    assert {EventKind.PLAN, EventKind.ACK, EventKind.START, EventKind.YIELD, EventKind.RESUME, EventKind.ARRIVAL,
            EventKind.DROPOUT, EventKind.REASSIGN, EventKind.PHASE, EventKind.SHUTDOWN} <= kinds
    assert "3 gives way to 2" in [e.text for e in m.events]
    assert m.size == (40.0, 16.0) and len(m.targets) == 4 and m.obstacles
    # the setup's plan counts once even if it is published again
    before = len(m.events)
    setup = next(s for s in demo_samples if type(s.msg).__name__ == "RunSetup")
    m.apply(setup.msg, setup.recv_ns)
    assert len(m.events) == before


def test_rate_counts_the_last_second():
    m = Model()
    for i in range(30):
        m.apply(state(t=i), i * 100_000_000)        # 10 per second for 3 s
    assert m.rate() == 10.0
    assert m.rate(m.clock_ns + 2_000_000_000) == 0.0


def test_reset_forgets_and_changes_epoch():
    m = Model()
    m.apply(state(), 1)
    epoch = m.epoch
    m.reset()
    assert m.robots == {} and m.events == [] and m.epoch == epoch + 1


def grid_setup(runs, size=(1.5, 1.0)) -> RunSetup:
    return RunSetup(run=RUN, scenario_name="grid", size=size, resolution=0.5, robot_radius=0.25,
                    obstacles=[], robots=[], targets=[], method="optimal", planning_seconds=0.0,
                    plan_id=0, assignment=[], total_length=0.0, blocked_rle=runs)


def test_setup_blocked_rle_decodes_row_major_free_first():
    m = Model()
    m.apply(grid_setup([2, 1, 3]), 1)                  # 1.5 m x 1 m at 0.5 m: 2 rows of 3 cells
    assert np.asarray(m.blocked).tolist() == [[False, False, True], [False, False, False]]
    m.apply(grid_setup([0, 6]), 2)
    assert np.asarray(m.blocked).all()
    m.apply(grid_setup([1, 1]), 3)                     # does not fit the map
    assert m.blocked is None
    m.apply(grid_setup([]), 4)                         # a rectangle map
    assert m.blocked is None


def test_robots_leaving_after_the_run_are_not_dropouts():
    m = Model()
    m.apply(state(robot=4, mode=RobotMode.ARRIVED), 1)
    m.apply(Shutdown(run=RUN, reason="formation complete"), 2)
    m.apply(Liveness(4, False), 3)
    assert m.robots[4].mode is RobotMode.ARRIVED and not m.lost


def test_a_slowed_clock_shows_as_an_event_and_in_the_header():
    from reformation.protocol.kinds import Phase
    from reformation.protocol.messages import ClockChange, CoordinatorStatus
    from reformation.tui.model import EventKind, Model
    from reformation.tui.widgets.status import header_text

    class _Live:
        replay = False

    m = Model()
    m.apply(ClockChange(run="r", anchor_wall_ns=10, t_anchor=12.5, speed=10.0, factor=0.7), 20)
    assert m.real_time_factor == 0.7
    ev = [e for e in m.events if e.kind == EventKind.PACE]
    assert ev and "0.70" in ev[-1].text and ev[-1].t == 12.5
    assert "pace x0.70" in header_text(m, _Live(), 30).plain
    m.apply(CoordinatorStatus(run="r", phase=Phase.EXECUTING, t=20.0, robots_known=1, robots_total=1, assigned=1,
                              arrived=0, real_time_factor=1.0), 40)
    assert "pace" not in header_text(m, _Live(), 50).plain


def test_a_plan_event_names_the_method_its_objective_and_the_longest_path():
    paths = [PlannedPath(robot=0, target=1, grid_length=3.0, length=2.5, path=[(0.0, 0.0), (2.5, 0.0)]),
             PlannedPath(robot=1, target=0, grid_length=8.0, length=7.25, path=[(0.0, 1.0), (7.25, 1.0)])]
    m = Model()
    for plan_id, method, objective in [(1, "optimal", "makespan"), (2, "paper", "sum")]:
        m.apply(RunSetup(run=RUN, scenario_name="s", size=(10.0, 2.0), resolution=0.5, robot_radius=0.25,
                         obstacles=[], robots=[(0.0, 0.0), (0.0, 1.0)], targets=[(7.25, 1.0), (2.5, 0.0)],
                         method=method, objective=objective, planning_seconds=0.01, plan_id=plan_id,
                         assignment=paths, total_length=9.75), plan_id)
    assert [e.text for e in m.events if e.kind is EventKind.PLAN] == [
        "plan 1 (optimal, makespan): 2 robots to 2 targets, 9.8 m, longest 7.2 m, planned in 0.01 s",
        "plan 2 (paper): 2 robots to 2 targets, 9.8 m, longest 7.2 m, planned in 0.01 s",
    ]
