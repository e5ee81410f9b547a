"""Exact assignment equals brute force; the lazy bound-refining scheme equals the full matrix."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reformation.coordinator.planning.assignment import WarmAssignment, assign_lazy, assign_matrix
from reformation.coordinator.planning.geodesic import Searcher, distances_scipy
from reformation.protocol.errors import PlanningError


def brute_force(cost):
    m, n = cost.shape
    best = np.inf
    for cols in itertools.permutations(range(n), m):
        best = min(best, sum(cost[i, c] for i, c in enumerate(cols)))
    return best


@settings(max_examples=50, deadline=None)
@given(m=st.integers(1, 5), extra=st.integers(0, 2), seed=st.integers(0, 10_000))
def test_matrix_assignment_equals_brute_force(m, extra, seed):
    cost = np.random.default_rng(seed).integers(0, 20, (m, m + extra)).astype(float)
    result = assign_matrix(cost)
    assert len(set(result.robot_of.tolist())) == m  # injective
    assert result.total == pytest.approx(brute_force(cost))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 5), extra=st.integers(0, 2),
       p=st.floats(0.0, 0.35), size=st.integers(3, 12))
def test_lazy_geodesic_assignment_equals_brute_force(seed, m, extra, p, size):
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size + 2)) < p
    free = np.argwhere(~blocked)[:, ::-1]
    n = m + extra
    if len(free) < 1:
        return
    rc = free[rng.integers(0, len(free), n)]          # robots may share a cell
    tc = free[rng.integers(0, len(free), m)]
    full = distances_scipy(blocked, tc)[:, rc[:, 1], rc[:, 0]]
    best = brute_force(full)
    searcher = Searcher(blocked)
    if not np.isfinite(best):
        with pytest.raises(PlanningError, match="target"):
            assign_lazy(searcher, rc, tc)
        return
    for growth in (1.0, 1.5):
        result = assign_lazy(searcher, rc, tc, growth=growth)
        assert len(set(result.robot_of.tolist())) == m
        assert result.total == pytest.approx(best, abs=1e-9)
        np.testing.assert_allclose(result.cost, full[np.arange(m), result.robot_of])


def test_lazy_equals_full_matrix_on_a_larger_map():
    rng = np.random.default_rng(7)
    blocked = np.zeros((120, 160), dtype=bool)
    for _ in range(25):
        x, y = rng.integers(0, 150), rng.integers(0, 110)
        blocked[y : y + rng.integers(2, 15), x : x + rng.integers(2, 15)] = True
    free = np.argwhere(~blocked)[:, ::-1]
    rc = free[rng.choice(len(free), 60, replace=False)]
    tc = free[rng.choice(len(free), 45, replace=False)]
    full = distances_scipy(blocked, tc)[:, rc[:, 1], rc[:, 0]]
    exact = assign_matrix(full)
    lazy = assign_lazy(Searcher(blocked), rc, tc)
    assert lazy.total == pytest.approx(exact.total, rel=1e-12)
    assert lazy.searches < 3 * len(tc) + 50


def test_warm_assignment_stays_optimal_under_increases():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(3)
    cost = rng.random((30, 40)) * 10
    warm = WarmAssignment(cost, big=1e6)
    for _ in range(20):
        rows = rng.choice(30, rng.integers(1, 8), replace=False)
        cost[rows] += rng.random((len(rows), 40)) * rng.integers(0, 2, (len(rows), 40)) * 5
        warm.raise_rows(rows, cost[rows])
        r, c = linear_sum_assignment(cost)
        assert cost[np.arange(30), warm.robot_of].sum() == pytest.approx(cost[r, c].sum(), rel=1e-12)
        assert len(set(warm.robot_of.tolist())) == 30


def test_unreachable_target_is_named():
    blocked = np.zeros((5, 9), dtype=bool)
    blocked[:, 4] = True  # a wall splits the map
    with pytest.raises(PlanningError, match=r"target 1\b.*no robot can reach it"):
        assign_lazy(Searcher(blocked), np.array([[0, 0], [1, 1]]), np.array([[2, 2], [7, 3]]))
    # reachable by a robot, but that robot is needed elsewhere
    with pytest.raises(PlanningError, match="target"):
        assign_lazy(Searcher(blocked), np.array([[0, 0], [8, 1]]), np.array([[7, 2], [7, 3]]))


def test_more_targets_than_robots():
    with pytest.raises(PlanningError, match="targets but only"):
        assign_lazy(Searcher(np.zeros((3, 3), bool)), np.array([[0, 0]]), np.array([[1, 1], [2, 2]]))
