"""The shared simulated clock: continuous at a change of pace, never backwards, same answer everywhere."""

from reformation.protocol.clock import Segment, SimClock

S = 1_000_000_000   # ns per s


def test_runs_speed_times_wall_from_the_start_and_zero_before():
    c = SimClock.starting(10 * S, speed=10.0)
    assert c.at(9 * S) == 0.0
    assert c.at(12 * S) == 20.0


def test_a_change_of_factor_is_continuous_at_its_anchor_and_holds_after_it():
    c = SimClock.starting(0, speed=10.0)
    seg = c.change(5 * S, 0.5)
    assert seg.t_anchor == 50.0
    assert c.at(4 * S) == 40.0           # before the anchor: the old pace
    assert c.at(7 * S) == 60.0           # after: 50 + 2 s x 10 x 0.5
    assert c.factor(7 * S) == 0.5 and c.factor(4 * S) == 1.0


def test_a_robot_adopting_the_announced_segment_agrees_with_the_coordinator():
    coord = SimClock.starting(0, speed=10.0)
    robot = SimClock.starting(0, speed=10.0)
    seg = coord.change(3 * S, 0.25)
    robot.add(Segment(seg.anchor_wall_ns, seg.t_anchor, seg.speed, seg.factor))
    for wall in (1 * S, 3 * S, 8 * S):
        assert robot.at(wall) == coord.at(wall)


def test_never_runs_backwards_when_a_slower_segment_arrives_late():
    c = SimClock.starting(0, speed=10.0)
    assert c.at(6 * S) == 60.0
    c.add(Segment(5 * S, 50.0, 10.0, 0.1))    # heard after its anchor: by the new rule t(6 s) = 51
    assert c.at(6 * S) == 60.0                # held, not rewound
    assert c.at(100 * S) > 60.0
