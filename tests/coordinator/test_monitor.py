"""The one rule of completion, judged per state through the target index, against the plain pairwise rule."""

from __future__ import annotations

import numpy as np

from reformation.coordinator.monitor import TargetIndex, unfilled_targets
from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M
from reformation.protocol.messages import RobotState


def _pairwise(targets: np.ndarray, states) -> list[int]:
    rest = [(s.x, s.y) for s in states if s.mode != RobotMode.MOVING and s.t > 0]
    return [t for t, (x, y) in enumerate(targets.tolist())
            if any(np.hypot(x - a, y - b) <= ARRIVAL_TOLERANCE_M for a, b in rest)]


def test_the_index_fills_exactly_the_targets_the_pairwise_rule_fills():
    rng = np.random.default_rng(7)
    for _ in range(200):
        targets = rng.uniform(0.0, 4.0, size=(rng.integers(1, 12), 2)).round(2)
        states = []
        for r in range(rng.integers(0, 10)):
            near = targets[rng.integers(len(targets))]
            # on a target, just inside or just outside the tolerance, across a metre line, or anywhere
            off = rng.choice([0.0, ARRIVAL_TOLERANCE_M * 0.999, ARRIVAL_TOLERANCE_M * 1.001, 0.3])
            angle = rng.uniform(0, 2 * np.pi)
            x, y = near + off * np.array([np.cos(angle), np.sin(angle)])
            mode = rng.choice([RobotMode.ARRIVED, RobotMode.WAITING, RobotMode.MOVING])
            states.append(RobotState(run="t", robot=r, x=float(x), y=float(y), mode=mode,
                                     t=float(rng.choice([0.0, 3.0]))))
        filled = _pairwise(targets, states)
        index = TargetIndex(targets)
        assert sorted({t for s in states for t in index.fills(s)}) == filled
        assert unfilled_targets(targets, states) == [t for t in range(len(targets)) if t not in filled]


def test_a_moving_or_unstarted_robot_fills_nothing_and_none_is_skipped():
    index = TargetIndex([[1.0, 1.0]])
    assert index.fills(RobotState(run="t", robot=0, x=1.0, y=1.0, mode=RobotMode.MOVING, t=2.0)) == ()
    assert index.fills(RobotState(run="t", robot=0, x=1.0, y=1.0, mode=RobotMode.ARRIVED, t=0.0)) == ()
    assert index.fills(None) == ()
    assert index.fills(RobotState(run="t", robot=0, x=1.0, y=1.0, mode=RobotMode.ARRIVED, t=2.0)) == (0,)
    assert unfilled_targets([[1.0, 1.0]], [None]) == [0]
