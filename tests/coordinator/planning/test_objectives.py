"""Each objective (sum, makespan, squares) equals brute force; lazy equals the full matrix (scipy)."""

import itertools

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from reformation.coordinator.planning.assignment import assign_lazy, assign_matrix, bottleneck_value
from reformation.coordinator.planning.geodesic import Searcher, distances_scipy
from reformation.coordinator.planning.types import Objective
from reformation.protocol.errors import PlanningError

OBJECTIVES = list(Objective)


def score(d: np.ndarray, objective: Objective) -> tuple:
    """What each objective compares, smaller is better (tuples compare lexicographically)."""
    if objective is Objective.SUM:
        return (float(d.sum()),)
    if objective is Objective.SQUARES:
        return (float((d * d).sum()),)
    return (float(d.max()), float(d.sum()))


def brute_force(cost: np.ndarray, objective: Objective) -> tuple | None:
    """The best score over every injective target -> robot map (None: every one uses an unreachable pair)."""
    m, n = cost.shape
    perms = np.array(list(itertools.permutations(range(n), m)), dtype=np.int64).reshape(-1, m)
    d = cost[np.arange(m)[None, :], perms]
    d = d[np.isfinite(d).all(axis=1)]
    if len(d) == 0:
        return None
    if objective is Objective.SUM:
        return (float(d.sum(axis=1).min()),)
    if objective is Objective.SQUARES:
        return (float((d * d).sum(axis=1).min()),)
    longest = d.max(axis=1)
    best = longest.min()
    return (float(best), float(d[longest <= best + 1e-9].sum(axis=1).min()))


def assert_score(result_cost: np.ndarray, objective: Objective, best: tuple) -> None:
    got = score(result_cost, objective)
    assert got == pytest.approx(best, rel=1e-12, abs=1e-9), (objective, got, best)


@settings(max_examples=60, deadline=None)
@given(m=st.integers(1, 7), extra=st.integers(0, 2), seed=st.integers(0, 10_000),
       holes=st.floats(0.0, 0.3))
def test_matrix_objectives_equal_brute_force(m, extra, seed, holes):
    rng = np.random.default_rng(seed)
    n = min(m + extra, 8)
    cost = rng.integers(0, 12, (m, n)).astype(float) + rng.random((m, n)) * rng.integers(0, 2)
    cost[rng.random((m, n)) < holes] = np.inf
    for objective in OBJECTIVES:
        best = brute_force(cost, objective)
        if best is None:
            with pytest.raises(PlanningError, match="target"):
                assign_matrix(cost, objective=objective)
            continue
        result = assign_matrix(cost, objective=objective)
        assert len(set(result.robot_of.tolist())) == m
        assert_score(result.cost, objective, best)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 8), extra=st.integers(0, 2),
       p=st.floats(0.0, 0.35), size=st.integers(3, 12))
@example(seed=126, m=3, extra=0, p=0.0, size=7)   # an exact sum rounds 1 ulp below its octile bound
def test_lazy_objectives_equal_brute_force_on_grids(seed, m, extra, p, size):
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size + 2)) < p
    free = np.argwhere(~blocked)[:, ::-1]
    n = min(m + extra, 8)
    rc = free[rng.integers(0, len(free), n)] if len(free) else None   # robots may share a cell
    if rc is None:
        return
    tc = free[rng.integers(0, len(free), m)]
    full = distances_scipy(blocked, tc)[:, rc[:, 1], rc[:, 0]]
    searcher = Searcher(blocked)
    for objective in OBJECTIVES:
        best = brute_force(full, objective)
        if best is None:
            with pytest.raises(PlanningError, match="target"):
                assign_lazy(searcher, rc, tc, objective=objective)
            continue
        for growth in (1.0, 1.5):
            result = assign_lazy(searcher, rc, tc, objective=objective, growth=growth)
            assert len(set(result.robot_of.tolist())) == m
            np.testing.assert_allclose(result.cost, full[np.arange(m), result.robot_of], rtol=1e-12)
            assert_score(result.cost, objective, best)


@pytest.mark.parametrize("cost, picks", [
    # rows are targets, columns robots; picks: robot_of per objective (sum, makespan, squares)
    ([[0, 6], [6, 10]], {"sum": (0, 1), "makespan": (1, 0), "squares": (1, 0)}),   # 0+10 vs 6+6
    ([[5, 1], [6, 5]], {"sum": (1, 0), "makespan": (0, 1), "squares": (1, 0)}),    # 1+6 (sq 37) vs 5+5 (sq 50)
    ([[0, 6], [5, 10]], {"sum": (0, 1), "makespan": (1, 0), "squares": (1, 0)}),   # 0+10 (sq 100) vs 6+5 (sq 61)
    ([[2, 2, 9], [2, 1, 2]], {"sum": (0, 1), "makespan": (0, 1), "squares": (0, 1)}),  # max 2 three ways; least total 3
    ([[9, 9, 3], [9, 1, 9]], {"sum": (2, 1), "makespan": (2, 1), "squares": (2, 1)}),
])
def test_objectives_by_hand(cost, picks):
    cost = np.array(cost, dtype=float)
    for name, robot_of in picks.items():
        assert tuple(assign_matrix(cost, objective=name).robot_of.tolist()) == robot_of, name


def test_bottleneck_value_by_hand():
    cost = np.array([[1.0, 7.0], [2.0, 3.0]])
    assert bottleneck_value(cost) == 3.0          # 1 + 3, not 7 + 2
    assert bottleneck_value(np.array([[np.inf, 1.0], [np.inf, 2.0]])) == np.inf
    assert bottleneck_value(np.array([[5.0, 1.0, 9.0], [1.0, 8.0, 9.0]])) == 1.0
    assert bottleneck_value(np.array([[1.0, 1.0, 1.0], [2.0, 9.0, 9.0]])) == 2.0   # 2 rows, 3 columns


def test_warm_bottleneck_stays_optimal_under_increases():
    from reformation.coordinator.planning.assignment import BottleneckAssignment

    rng = np.random.default_rng(8)
    cost = rng.random((7, 8)) * 10
    warm = BottleneckAssignment(cost)
    for _ in range(25):
        rows = rng.choice(7, rng.integers(1, 4), replace=False)
        cost[rows] += rng.random((len(rows), 8)) * rng.integers(0, 2, (len(rows), 8)) * 4
        warm.raise_rows(rows, cost[rows])
        best = brute_force(cost, Objective.MAKESPAN)[0]
        assert warm.complete and warm.threshold == pytest.approx(best, abs=1e-12)
        assert cost[np.arange(7), warm.robot_of].max() <= best + 1e-12
        assert len(set(warm.robot_of.tolist())) == 7


def test_lazy_objectives_equal_full_matrix_on_a_300x300_map():
    rng = np.random.default_rng(11)
    blocked = np.zeros((300, 300), dtype=bool)
    while blocked.mean() < 0.15:
        x, y = rng.integers(0, 290, 2)
        blocked[y : y + rng.integers(3, 40), x : x + rng.integers(3, 40)] = True
    free = np.argwhere(~blocked)[:, ::-1]
    rc = free[rng.choice(len(free), 40, replace=False)]
    tc = free[rng.choice(len(free), 30, replace=False)]
    full = distances_scipy(blocked, tc)[:, rc[:, 1], rc[:, 0]]
    full[~np.isfinite(full)] = np.inf
    if not np.isfinite(full).any(axis=1).all():
        pytest.fail("fixture: a target cut off from every robot")
    searcher = Searcher(blocked)
    scores = {}
    for objective in OBJECTIVES:
        exact = assign_matrix(full, objective=objective)
        lazy = assign_lazy(searcher, rc, tc, objective=objective)
        np.testing.assert_allclose(lazy.cost, full[np.arange(len(tc)), lazy.robot_of], rtol=1e-12)
        assert score(lazy.cost, objective) == pytest.approx(score(exact.cost, objective), rel=1e-12)
        scores[objective] = lazy.cost
    # the trade-off the objectives exist for, on this instance
    assert scores[Objective.MAKESPAN].max() <= scores[Objective.SUM].max()
    assert scores[Objective.SUM].sum() <= scores[Objective.MAKESPAN].sum() + 1e-9
    assert scores[Objective.SUM].sum() <= scores[Objective.SQUARES].sum() + 1e-9
    assert (scores[Objective.SQUARES] ** 2).sum() <= (scores[Objective.SUM] ** 2).sum() + 1e-9


def paper_problem():
    from reformation.coordinator.scenario import load_scenario

    return load_scenario("paper-1:46x50").problem()


def test_plan_records_and_applies_the_objective():
    import dataclasses

    from reformation.coordinator.planning.pipeline import plan

    problem = paper_problem()
    plans = {o: plan(problem, params={"objective": o.value}) for o in OBJECTIVES}
    for o, p in plans.items():
        assert p.objective is o and p.params["objective"] == o.value
        doc = p.to_json()
        assert doc["objective"] == o.value
        assert doc["longest_grid_length"] == max(a["grid_length"] for a in doc["assignment"])
    longest = {o: p.longest_grid_length for o, p in plans.items()}
    total = {o: sum(a.grid_length for a in p.assignment) for o, p in plans.items()}
    assert longest[Objective.MAKESPAN] < longest[Objective.SUM]          # on this map they differ
    assert longest[Objective.MAKESPAN] <= longest[Objective.SQUARES] + 1e-9
    assert total[Objective.SUM] < total[Objective.MAKESPAN]
    assert total[Objective.SUM] <= total[Objective.SQUARES] + 1e-9
    # the objective as a field of the problem, and kept by extra obstacles
    same = plan(dataclasses.replace(problem, objective=Objective.MAKESPAN), blocked_extra=np.zeros((0, 2)))
    assert same.objective is Objective.MAKESPAN
    assert same.longest_grid_length == pytest.approx(longest[Objective.MAKESPAN])


def test_paper_methods_refuse_another_objective():
    from reformation.coordinator.planning.pipeline import plan

    with pytest.raises(PlanningError, match="optimal method only"):
        plan(paper_problem(), "paper", seed=1, params={"objective": "makespan"})
