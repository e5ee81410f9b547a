"""The paper's elite multi-population genetic algorithm (section 4.2, Algorithm 1, Table 2).

Minimises sum_i cost[i, a_i] over injective assignments a: M targets -> N >= M robots.

Faithful to the paper:
- real-number coding: gene i holds the robot (0-based) that takes target i; the
  tabu list of an individual marks the robots it uses (step 1-2);
- populations run one after another (step 9), each with its own mutation
  probability drawn in [pm_low, pm_high] (eq. 17); a population after the first
  starts with its last ``migrants`` individuals replaced by the previous
  population's best ``migrants`` (elite migration, step 3);
- fitness 1 / f (eq. 7), individuals sorted by fitness (step 4), roulette
  selection of N/2 pairs (eq. 8-9, step 5);
- crossover (step 6, Figure 10): ``crossover_fraction`` of the gene positions are
  picked at random and swapped between the two partners; in each child the
  duplicates this makes in the untouched positions are replaced, in position
  order, by the child's displaced genes that the partner did not bring;
- mutation (step 7, Figure 11): with probability pm two positions are picked,
  their robots go back to the free list, and two distinct robots drawn from the
  free list fill them;
- the ``elites`` (three) fittest individuals of each generation are kept in the
  next one in place of its worst offspring (step 8); the best of every
  generation is recorded and the overall best returned (line 25).

Randomness: every draw of a population is made up front with the caller's
``np.random.Generator``; the generations are then a deterministic function of
those arrays. ``_evolve_numpy`` (vectorised over individuals) and the numba
kernel compiled from ``_evolve_kernel`` implement the same steps and return
identical results (the tests compare them).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from reformation.protocol.errors import PlanningError


@dataclass(frozen=True)
class GAParams:
    """Table 2 defaults plus the operator constants of section 4.2."""

    populations: int = 15
    individuals: int = 50          # even (paired for crossover)
    generations: int = 1000
    pm_low: float = 0.05           # eq. 17: per-population mutation probability range
    pm_high: float = 0.1
    crossover_fraction: float = 0.2
    migrants: int = 5
    elites: int = 3
    backend: str = "auto"          # "numba" (also "auto") or "numpy", the reference

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class GAResult:
    assignment: np.ndarray   # (M,) robot index per target
    cost: float              # sum of cost[i, assignment[i]]
    history: np.ndarray      # (populations, generations) best cost in each generation


def run_ga(cost: np.ndarray, rng: np.random.Generator, params: GAParams = GAParams()) -> GAResult:
    """Solve the rectangular assignment on ``cost`` (M targets x N robots)."""
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    if cost.ndim != 2 or cost.shape[0] == 0:
        raise PlanningError("GA needs a non-empty (targets x robots) cost matrix")
    m, n = cost.shape
    if n < m:
        raise PlanningError(f"GA needs at least as many robots ({n}) as targets ({m})")
    if not np.all(np.isfinite(cost)):
        raise PlanningError("GA cost matrix holds non-finite entries")
    size = int(params.individuals) + int(params.individuals) % 2
    if size < 2 or params.generations < 1 or params.populations < 1:
        raise PlanningError(f"GA parameters out of range: {params}")
    evolve = _backend(params.backend)
    n_cross = max(1, int(round(params.crossover_fraction * m)))
    n_elite = min(int(params.elites), size)
    n_mig = min(int(params.migrants), size)
    best_a, best_f = None, np.inf
    migrants = None
    history = np.empty((params.populations, params.generations))
    for k in range(params.populations):
        pm = params.pm_low + (params.pm_high - params.pm_low) * rng.random()
        pop = np.argsort(rng.random((size, n)), axis=1)[:, :m].astype(np.int64)
        if migrants is not None:
            pop[size - n_mig:] = migrants
        draws = _draw(rng, params.generations, size, n_cross)
        pop, f, hist = evolve(cost, pop, pm, n_elite, *draws)
        history[k] = hist
        migrants = pop[:n_mig].copy()
        if f[0] < best_f:
            best_f, best_a = float(f[0]), pop[0].copy()
    return GAResult(assignment=best_a, cost=_assignment_cost(cost, best_a), history=history)


def _draw(rng: np.random.Generator, gens: int, size: int, n_cross: int) -> tuple[np.ndarray, ...]:
    """All uniforms one population consumes: selection, crossover points, mutation."""
    return (
        rng.random((gens, size)),                  # roulette
        rng.random((gens, size // 2, n_cross)),    # crossover positions (partial Fisher-Yates)
        rng.random((gens, size)),                  # mutate or not
        rng.random((gens, size, 2)),               # the two mutated positions
        rng.random((gens, size, 2)),               # the two robots drawn from the free list
    )


def _assignment_cost(cost: np.ndarray, a: np.ndarray) -> float:
    return float(cost[np.arange(cost.shape[0]), a].sum())


def _costs_numpy(cost: np.ndarray, pop: np.ndarray) -> np.ndarray:
    """Objective (eq. 5) per individual, summed gene by gene (the kernel's order)."""
    f = np.zeros(len(pop))
    for i in range(cost.shape[0]):
        f += cost[i, pop[:, i]]
    return f


def _evolve_numpy(cost, pop, pm, n_elite, sel_u, cx_u, mut_u, mut_pos, mut_val):
    """``generations`` generations of one population, vectorised over individuals."""
    m, n = cost.shape
    size = len(pop)
    gens, pairs, n_cross = cx_u.shape
    rows_p = np.arange(pairs)
    f = _costs_numpy(cost, pop)
    order = np.argsort(f, kind="stable")
    pop, f = pop[order], f[order]
    hist = np.empty(gens)
    for t in range(gens):
        hist[t] = f[0]
        elite_pop, elite_f = pop[:n_elite].copy(), f[:n_elite].copy()
        # roulette selection (eq. 8-9) on fitness 1/f
        csum = np.cumsum(1.0 / (f + 1e-12))
        parents = np.minimum(np.searchsorted(csum, sel_u[t] * csum[-1], side="right"), size - 1)
        a, b = pop[parents[0::2]], pop[parents[1::2]]
        # crossover positions: partial Fisher-Yates over gene positions
        idx = np.tile(np.arange(m), (pairs, 1))
        for j in range(n_cross):
            r = j + (cx_u[t, :, j] * (m - j)).astype(np.int64)
            tmp = idx[rows_p, j].copy()
            idx[rows_p, j] = idx[rows_p, r]
            idx[rows_p, r] = tmp
        pos = np.sort(idx[:, :n_cross], axis=1)
        in_s = np.zeros((pairs, m), dtype=bool)
        in_s[rows_p[:, None], pos] = True
        off = np.empty_like(pop)
        off[0::2] = _child_numpy(a, b, pos, in_s, n)
        off[1::2] = _child_numpy(b, a, pos, in_s, n)
        # two-point mutation from the free list
        mut = np.flatnonzero(mut_u[t] < pm)
        if len(mut):
            off[mut] = _mutate_numpy(off[mut], mut_pos[t, mut], mut_val[t, mut], n)
        f_off = _costs_numpy(cost, off)
        order = np.argsort(f_off, kind="stable")
        off, f_off = off[order], f_off[order]
        if n_elite:
            off[size - n_elite:] = elite_pop
            f_off[size - n_elite:] = elite_f
        order = np.argsort(f_off, kind="stable")
        pop, f = off[order], f_off[order]
    return pop, f, hist


def _child_numpy(a, b, pos, in_s, n):
    """Children of ``a`` taking ``b``'s genes at ``pos``, repaired to stay injective."""
    pairs, m = a.shape
    rows = np.arange(pairs)[:, None]
    child = np.where(in_s, b, a)
    brought = np.zeros((pairs, n), dtype=bool)
    brought[rows, b[rows, pos]] = True
    displaced = a[rows, pos]                                   # (pairs, k) in position order
    lost = ~brought[rows, displaced]
    lost_vals = np.take_along_axis(displaced, np.argsort(~lost, axis=1, kind="stable"), axis=1)
    dup = ~in_s & brought[rows, a]
    rank = np.cumsum(dup, axis=1) - 1
    rr, cc = np.nonzero(dup)
    child[rr, cc] = lost_vals[rr, rank[rr, cc]]
    return child


def _mutate_numpy(ind, upos, uval, n):
    """Two-point mutation: two positions, refilled with two distinct free robots."""
    k, m = ind.shape
    ind = ind.copy()
    rows = np.arange(k)
    p1 = (upos[:, 0] * m).astype(np.int64)
    if m == 1:
        p2 = p1
    else:
        p2 = (upos[:, 1] * (m - 1)).astype(np.int64)
        p2 += p2 >= p1
    used = np.zeros((k, n), dtype=bool)
    used[rows[:, None], ind] = True
    used[rows, ind[rows, p1]] = False
    used[rows, ind[rows, p2]] = False
    n_free = n - m + (1 if m == 1 else 2)
    free = np.argsort(used, axis=1, kind="stable")[:, :n_free]   # free robots, ascending
    j1 = (uval[:, 0] * n_free).astype(np.int64)
    ind[rows, p1] = free[rows, j1]
    if m > 1:
        j2 = (uval[:, 1] * (n_free - 1)).astype(np.int64)
        j2 += j2 >= j1
        ind[rows, p2] = free[rows, j2]
    return ind


def _evolve_kernel(cost, pop, pm, n_elite, sel_u, cx_u, mut_u, mut_pos, mut_val):  # pragma: no cover - compiled
    """Scalar twin of ``_evolve_numpy`` for numba (same steps, same arithmetic order)."""
    m, n = cost.shape
    size = pop.shape[0]
    gens, pairs, n_cross = cx_u.shape
    f = np.zeros(size)
    for q in range(size):
        s = 0.0
        for i in range(m):
            s += cost[i, pop[q, i]]
        f[q] = s
    order = np.argsort(f, kind="mergesort")
    pop = pop[order].copy()
    f = f[order].copy()
    hist = np.empty(gens)
    off = np.empty_like(pop)
    f_off = np.empty(size)
    csum = np.empty(size)
    idx = np.empty(m, dtype=np.int64)
    in_s = np.zeros(m, dtype=np.bool_)
    brought = np.zeros(n, dtype=np.bool_)
    used = np.zeros(n, dtype=np.bool_)
    lost_vals = np.empty(n_cross, dtype=np.int64)
    free = np.empty(n, dtype=np.int64)
    for t in range(gens):
        hist[t] = f[0]
        elite_pop = pop[:n_elite].copy()
        elite_f = f[:n_elite].copy()
        acc = 0.0
        for q in range(size):
            acc += 1.0 / (f[q] + 1e-12)
            csum[q] = acc
        for pr in range(pairs):
            pa = min(np.searchsorted(csum, sel_u[t, 2 * pr] * csum[size - 1], side="right"), size - 1)
            pb = min(np.searchsorted(csum, sel_u[t, 2 * pr + 1] * csum[size - 1], side="right"), size - 1)
            for i in range(m):
                idx[i] = i
            for j in range(n_cross):
                r = j + np.int64(cx_u[t, pr, j] * (m - j))
                tmp = idx[j]
                idx[j] = idx[r]
                idx[r] = tmp
            pos = np.sort(idx[:n_cross])
            in_s[:] = False
            for j in range(n_cross):
                in_s[pos[j]] = True
            for side in range(2):
                ia, ib = (pa, pb) if side == 0 else (pb, pa)
                c = 2 * pr + side
                brought[:] = False
                for j in range(n_cross):
                    brought[pop[ib, pos[j]]] = True
                n_lost = 0
                for j in range(n_cross):
                    v = pop[ia, pos[j]]
                    if not brought[v]:
                        lost_vals[n_lost] = v
                        n_lost += 1
                nxt = 0
                for i in range(m):
                    if in_s[i]:
                        off[c, i] = pop[ib, i]
                    elif brought[pop[ia, i]]:
                        off[c, i] = lost_vals[nxt]
                        nxt += 1
                    else:
                        off[c, i] = pop[ia, i]
        for q in range(size):
            if not mut_u[t, q] < pm:
                continue
            p1 = np.int64(mut_pos[t, q, 0] * m)
            if m == 1:
                p2 = p1
            else:
                p2 = np.int64(mut_pos[t, q, 1] * (m - 1))
                if p2 >= p1:
                    p2 += 1
            used[:] = False
            for i in range(m):
                used[off[q, i]] = True
            used[off[q, p1]] = False
            used[off[q, p2]] = False
            n_free = 0
            for v in range(n):
                if not used[v]:
                    free[n_free] = v
                    n_free += 1
            j1 = np.int64(mut_val[t, q, 0] * n_free)
            off[q, p1] = free[j1]
            if m > 1:
                j2 = np.int64(mut_val[t, q, 1] * (n_free - 1))
                if j2 >= j1:
                    j2 += 1
                off[q, p2] = free[j2]
        for q in range(size):
            s = 0.0
            for i in range(m):
                s += cost[i, off[q, i]]
            f_off[q] = s
        order = np.argsort(f_off, kind="mergesort")
        off2 = off[order].copy()
        f2 = f_off[order].copy()
        for e in range(n_elite):
            off2[size - n_elite + e] = elite_pop[e]
            f2[size - n_elite + e] = elite_f[e]
        order = np.argsort(f2, kind="mergesort")
        pop = off2[order].copy()
        f = f2[order].copy()
    return pop, f, hist


_COMPILED: dict[str, object] = {}


def _backend(name: str):
    if name == "numpy":
        return _evolve_numpy
    if name not in ("numba", "auto"):
        raise PlanningError(f"unknown GA backend {name!r} (numba, numpy, auto)")
    if "kernel" not in _COMPILED:
        _COMPILED["kernel"] = njit(cache=True, nogil=True)(_evolve_kernel)
    return _COMPILED["kernel"]
