"""The elite multi-population GA: operators keep assignments injective; it solves small instances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from reformation.coordinator.planning import ga
from reformation.coordinator.planning.ga import GAParams, run_ga
from reformation.protocol.errors import PlanningError


def injective(rows: np.ndarray, n: int) -> bool:
    return all(len(set(r.tolist())) == len(r) and r.min() >= 0 and r.max() < n for r in rows)


@st.composite
def parents(draw):
    m = draw(st.integers(1, 12))
    n = m + draw(st.integers(0, 6))
    k = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    pop = np.argsort(rng.random((2 * k, n)), axis=1)[:, :m]
    return m, n, pop, rng


@settings(max_examples=300, deadline=None)
@given(parents(), st.floats(0.05, 1.0))
def test_crossover_children_are_injective(case, fraction):
    m, n, pop, rng = case
    a, b = pop[0::2], pop[1::2]
    pairs = len(a)
    n_cross = max(1, int(round(fraction * m)))
    pos = np.sort(np.argsort(rng.random((pairs, m)), axis=1)[:, :n_cross], axis=1)
    in_s = np.zeros((pairs, m), dtype=bool)
    in_s[np.arange(pairs)[:, None], pos] = True
    for x, y in ((a, b), (b, a)):
        child = ga._child_numpy(x, y, pos, in_s, n)
        assert injective(child, n)
        # the exchanged points carry the partner's genes (Figure 10)
        assert np.array_equal(child[in_s], y[in_s])
        # a gene that made no duplicate is untouched
        keep = ~in_s & ~np.array([[v in set(y[r, pos[r]].tolist()) for v in x[r]] for r in range(pairs)])
        assert np.array_equal(child[keep], x[keep])


@settings(max_examples=300, deadline=None)
@given(parents())
def test_mutation_is_injective_and_touches_at_most_two_genes(case):
    m, n, pop, rng = case
    out = ga._mutate_numpy(pop, rng.random((len(pop), 2)), rng.random((len(pop), 2)), n)
    assert injective(out, n)
    assert ((out != pop).sum(axis=1) <= 2).all()


def test_mutation_draws_from_the_free_list():
    # 2 targets, 5 robots; both positions mutate and must be refilled from the free robots
    ind = np.array([[0, 1]])
    seen = set()
    rng = np.random.default_rng(3)
    for _ in range(200):
        out = ga._mutate_numpy(ind, rng.random((1, 2)), rng.random((1, 2)), 5)
        seen.update(out[0].tolist())
        assert injective(out, 5)
    assert seen == {0, 1, 2, 3, 4}


def geometric_cost(rng, m, n):
    targets, robots = rng.random((m, 2)) * 100, rng.random((n, 2)) * 100
    return np.hypot(*(targets[:, None, :] - robots[None, :, :]).transpose(2, 0, 1))


@pytest.mark.parametrize("m, n", [(1, 1), (1, 4), (5, 5), (6, 9)])
def test_run_ga_returns_an_injective_assignment(m, n):
    cost = geometric_cost(np.random.default_rng(m * 10 + n), m, n)
    res = run_ga(cost, np.random.default_rng(0), GAParams(populations=2, individuals=10, generations=20))
    assert res.assignment.shape == (m,)
    assert injective(res.assignment[None, :], n)
    assert res.cost == pytest.approx(cost[np.arange(m), res.assignment].sum())
    assert res.history.shape == (2, 20)


def test_ga_finds_the_optimum_on_small_instances():
    for seed in range(3):
        cost = geometric_cost(np.random.default_rng(seed), 7, 9)
        r, c = linear_sum_assignment(cost)
        res = run_ga(cost, np.random.default_rng(seed), GAParams(populations=4, individuals=30, generations=300))
        assert res.cost == pytest.approx(cost[r, c].sum())


def test_elites_make_each_population_monotone():
    cost = geometric_cost(np.random.default_rng(5), 20, 24)
    res = run_ga(cost, np.random.default_rng(1), GAParams(populations=3, generations=100))
    assert (np.diff(res.history, axis=1) <= 1e-9).all()


def test_numba_kernel_equals_numpy_reference():
    cost = geometric_cost(np.random.default_rng(7), 12, 15)
    params = dict(populations=3, individuals=16, generations=40)
    a = run_ga(cost, np.random.default_rng(11), GAParams(backend="numpy", **params))
    b = run_ga(cost, np.random.default_rng(11), GAParams(backend="numba", **params))
    assert np.array_equal(a.assignment, b.assignment)
    assert np.array_equal(a.history, b.history)


def test_seeded_runs_repeat():
    cost = geometric_cost(np.random.default_rng(2), 10, 12)
    p = GAParams(populations=2, generations=30)
    a = run_ga(cost, np.random.default_rng(4), p)
    b = run_ga(cost, np.random.default_rng(4), p)
    assert np.array_equal(a.assignment, b.assignment)


def test_fewer_robots_than_targets_is_an_error():
    with pytest.raises(PlanningError, match="at least as many robots"):
        run_ga(np.ones((4, 3)), np.random.default_rng(0))


def test_unknown_backend_is_an_error():
    with pytest.raises(PlanningError, match="backend"):
        run_ga(np.ones((2, 3)), np.random.default_rng(0), GAParams(backend="gpu"))
