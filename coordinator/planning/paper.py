"""The paper's method (experimental group) and its control group (section 5.2).

Paper (``plan_paper``), section 3.1.3 steps 1-4 and section 4:
  1. the (M targets x N robots) cost matrix gamma = d * delta (eq. 2, 3, 16);
  2. the elite multi-population GA on gamma picks the assignment;
  3. every assigned pair with delta == 1 gets its straight segment; every pair
     with delta != 1 gets the ant colony's path on the coarse grid.
  ``grid_length`` is gamma_ij, the cost the GA minimised. Two additions for
  maps unlike the paper's (MovingAI; neither fires on the built-ins): a pair
  whose robot and target lie in separate free regions gets a prohibitive cost,
  and pairs the colony cannot connect are barred and the GA rerun.

Control (``plan_control``), section 5.2: "first uses the ant colony algorithm to
solve the path planning of all robots to all deployment points and obtains the
corresponding distance matrix. Then, according to the distance matrix, the
multi-population genetic algorithm is used". The colony runs for every one of
the M x N pairs, in full. A pair's entry in the distance matrix is the length of
the shortest path known for it: the colony's, or the straight segment's when
that is free (delta == 1), since a free straight segment is never longer and the
paper's control plans show straight paths too (Figures 13-21, magenta lines).
``grid_length`` is that matrix entry. A pair no ant reached and with no free
straight segment is unreachable for the GA (a prohibitive cost); if the GA must
still use one, planning fails.

``params`` overrides any GA or ant colony field: ``{"ga": {"generations": 100},
"aco": {"ants": 20}}`` or, as ``reform plan --param`` gives them, ``{"ga.generations":
100}``; ``resolve_params`` gives the full set used.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields

import numpy as np

from reformation.coordinator.planning.aco import ACOParams, AntPlanner
from reformation.coordinator.planning.cost import cost_matrix
from reformation.coordinator.planning.ga import GAParams, run_ga
from reformation.coordinator.planning.types import PathAssignment, Problem
from reformation.protocol.errors import PlanningError
from reformation.protocol.map import polyline_length

Progress = Callable[[int, int], None]   # (pairs done, pairs in all)


def _override(cls, given: dict | None, section: str):
    given = dict(given or {})
    known = {f.name: f.type for f in fields(cls)}
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise PlanningError(f"unknown {section} parameter(s) {unknown}; known: {sorted(known)}")
    defaults = cls()
    out = {}
    for key, value in given.items():
        kind = type(getattr(defaults, key))
        try:
            out[key] = kind(value)
        except (TypeError, ValueError):
            raise PlanningError(f"{section}.{key} = {value!r} is not a {kind.__name__}") from None
    return cls(**out)


def _sections(params: dict | None) -> dict[str, dict]:
    """``{"ga": {...}, "aco": {...}}`` from nested sections and/or dotted keys (``ga.generations``)."""
    out: dict[str, dict] = {"ga": {}, "aco": {}}
    for key, value in (params or {}).items():
        section, dot, name = str(key).partition(".")
        if section in out and not dot and isinstance(value, dict):
            out[section].update(value)
        elif section in out and dot and name:
            out[section][name] = value
        else:
            raise PlanningError(f"unknown parameter {key!r} for the paper/control methods: "
                                "use ga.<field> or aco.<field>")
    return out


def params_of(params: dict | None) -> tuple[GAParams, ACOParams]:
    """The GA and ant colony parameters: Table 2 / Table 3 defaults with ``params`` over them."""
    sections = _sections(params)
    return _override(GAParams, sections["ga"], "ga"), _override(ACOParams, sections["aco"], "aco")


def resolve_params(params: dict | None) -> dict:
    """Every parameter the paper and control methods use, as plain JSON-able dicts."""
    ga, aco = params_of(params)
    return {"ga": ga.to_dict(), "aco": aco.to_dict()}


def same_region(grid, robots: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(M, N) True where robot j and target i lie in the same free region of the grid.

    Not in the paper (its maps are connected): on a map with separate regions
    gamma would happily pair a robot with a target it can never reach, so such
    pairs get a prohibitive cost. 4-connected labels are exact for 8 moves
    without corner cutting.
    """
    from scipy.ndimage import label

    labels, _ = label(~np.asarray(grid.blocked, dtype=bool))
    rc, tc = grid.cells_of(robots), grid.cells_of(targets)
    return labels[tc[:, 1], tc[:, 0]][:, None] == labels[rc[:, 1], rc[:, 0]][None, :]


def warm_up() -> None:
    """Load (or compile, once, into numba's on-disk cache) the GA and colony kernels.

    Call before timing so the first plan does not pay for it.
    """
    from reformation.coordinator.planning.aco import AntGrid, run_colony
    from reformation.protocol.map import Grid

    run_ga(np.array([[1.0, 2.0], [2.0, 1.0]]), np.random.default_rng(0),
           GAParams(populations=1, individuals=2, generations=1))
    ag = AntGrid.build(Grid(blocked=np.zeros((3, 3), dtype=bool), resolution=1.0))
    run_colony(ag, 0, 8, ACOParams(iterations=1, ants=1), seed=0)


def _assignment(robot, target, grid_length, path, curved) -> PathAssignment:
    path = np.asarray(path, dtype=float)
    return PathAssignment(robot=int(robot), target=int(target), grid_length=float(grid_length),
                          length=polyline_length(path), path=path, curved=bool(curved))


MAX_ROUNDS = 5    # GA reruns after pairs the colony could not connect


def plan_paper(problem: Problem, rng: np.random.Generator, params: dict | None = None) -> list[PathAssignment]:
    """The experimental group: cost matrix -> GA -> ant colony on the pairs with delta != 1.

    Not in the paper (on its maps every colony arrives): when the colony finds
    no path for an assigned pair (a maze whose detour eq. 11 cannot steer
    round), those pairs are barred and the GA rerun, up to ``MAX_ROUNDS`` times.
    """
    ga_p, aco_p = params_of(params)
    robots, targets = np.asarray(problem.robots, float), np.asarray(problem.targets, float)
    cm = cost_matrix(problem.grid, robots, targets)
    feasible = same_region(problem.grid, robots, targets)
    penalty = 10.0 * len(targets) * float(cm.gamma.max() + 1.0)
    ants = AntPlanner(problem.grid, aco_p)
    paths: dict[tuple[int, int], np.ndarray | None] = {}
    for _ in range(MAX_ROUNDS):
        best = run_ga(np.where(feasible, cm.gamma, penalty), rng, ga_p)
        pairs = list(enumerate(best.assignment.tolist()))
        barred = [(i, j) for i, j in pairs if not feasible[i, j]]
        if barred:
            i, j = barred[0]
            raise PlanningError(f"the GA left target {i} with robot {j}, which cannot reach it")
        for i, j in pairs:
            if not cm.straight[i, j] and (i, j) not in paths:
                found = ants.plan(robots[j], targets[i], rng)
                paths[i, j] = None if found is None else found.path
        failed = [(i, j) for i, j in pairs if not cm.straight[i, j] and paths[i, j] is None]
        if not failed:
            break
        for i, j in failed:
            feasible[i, j] = False
    else:
        i, j = failed[0]
        raise PlanningError(f"ant colony found no path from robot {j} to target {i} "
                            f"({len(failed)} pairs still unconnected after {MAX_ROUNDS} GA rounds)")
    out = []
    for i, j in pairs:
        if cm.straight[i, j]:
            out.append(_assignment(j, i, cm.gamma[i, j], [robots[j], targets[i]], False))
        else:
            out.append(_assignment(j, i, cm.gamma[i, j], paths[i, j], True))
    return sorted(out, key=lambda a: a.robot)


def plan_control(problem: Problem, rng: np.random.Generator, params: dict | None = None,
                 progress: Progress | None = None) -> list[PathAssignment]:
    """The control group: the ant colony for all M x N pairs, then the GA on those lengths."""
    ga_p, aco_p = params_of(params)
    robots, targets = np.asarray(problem.robots, float), np.asarray(problem.targets, float)
    m, n = len(targets), len(robots)
    cm = cost_matrix(problem.grid, robots, targets)
    ants = AntPlanner(problem.grid, aco_p)
    lengths = np.full((m, n), np.inf)
    paths: dict[tuple[int, int], np.ndarray] = {}
    for i in range(m):
        for j in range(n):
            found = ants.plan(robots[j], targets[i], rng)
            if found is not None:
                lengths[i, j], paths[i, j] = found.length, found.path
            if cm.straight[i, j] and cm.distance[i, j] <= lengths[i, j]:
                lengths[i, j] = cm.distance[i, j]
                paths.pop((i, j), None)
            if progress is not None:
                progress(i * n + j + 1, m * n)
    reachable = np.isfinite(lengths)
    if not reachable.any(axis=1).all():
        lost = int(np.flatnonzero(~reachable.any(axis=1))[0])
        raise PlanningError(f"ant colony found no path from any robot to target {lost}")
    penalty = 10.0 * m * float(lengths[reachable].max() + 1.0)
    best = run_ga(np.where(reachable, lengths, penalty), rng, ga_p)
    out = []
    for i, j in enumerate(best.assignment):
        if not reachable[i, j]:
            raise PlanningError(f"the GA left target {i} with robot {j}, which no ant reached")
        if (i, j) in paths:
            out.append(_assignment(j, i, lengths[i, j], paths[i, j], True))
        else:
            out.append(_assignment(j, i, lengths[i, j], [robots[j], targets[i]], False))
    return sorted(out, key=lambda a: a.robot)
