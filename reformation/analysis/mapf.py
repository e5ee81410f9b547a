"""Plans and executed runs in Kei18's MAPF format (mapf-visualizer, lacam3, tswap, pypibt).

PURE numpy: no files, no bus. A :class:`MapfSolution` is one configuration per time step (every
agent's cell, in agent order); :func:`render` writes the solution text, :func:`map_text` the
MovingAI ``.map`` of the planning grid, :func:`conflicts` finds vertex and swap conflicts and
:func:`validate` is the format's oracle (it raises ``ValidationError`` naming the agent, the step
and the reason).

Coordinates are the MovingAI file's: ``(x, y)`` = (column, row), ``(0, 0)`` the top-left cell of
the ``.map``. Our grids put row 0 at the bottom (``blocked[iy, ix]``), so cell ``(ix, iy)`` is
``(ix, ny - 1 - iy)`` here, the same flip as the map import (``coordinator/scenarios/movingai.py``).

Time: one step is the time a robot at full speed takes to cross one cell (``resolution /
max_speed`` simulated seconds). A robot's cell at a step is the cell its position falls in,
positions interpolated linearly between consecutive recorded states (a track, with the corners of
its granted route put back in). Should some robot move more than one cell in x or y between two
steps (a sampling skip), that step is cut into as many equal sub-steps as the largest jump, again
until no agent jumps: so every move between two configurations is at most one cell in x and in y.
The first configuration is the starts, the last the goals: the solution ends at the last step at
which some agent changes cell, and every agent's goal is its cell there (a spare's goal is where it
stayed).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from reformation.protocol.errors import ValidationError
from reformation.protocol.map import Grid, polyline_length

Coord = tuple[int, int]                 # (x column, y row), (0, 0) the top-left cell of the .map
Config = tuple[Coord, ...]              # every agent's cell at one step, in agent order
MAX_REFINE = 12                         # rounds of cutting skipped steps finer (each at least halves a jump)


@dataclass(frozen=True)
class MapfSolution:
    """A MAPF solution: ``configs[t][i]`` = agent i's cell at step t (``configs[0]`` the starts)."""

    map_file: str
    solver: str
    comp_time_ms: float
    configs: tuple[Config, ...]
    solved: bool = True

    @property
    def agents(self) -> int:
        return len(self.configs[0]) if self.configs else 0

    @property
    def starts(self) -> Config:
        return self.configs[0]

    @property
    def goals(self) -> Config:
        return self.configs[-1]

    @property
    def makespan(self) -> int:
        """Steps from the starts to the goals."""
        return max(len(self.configs) - 1, 0)

    @property
    def soc(self) -> int:
        """Sum of costs: per agent, the step after which it never leaves its goal, summed."""
        total = 0
        for i, goal in enumerate(self.goals):
            t = len(self.configs) - 1
            while t > 0 and self.configs[t - 1][i] == goal:
                t -= 1
            total += t
        return total


@dataclass(frozen=True)
class Conflict:
    """Two agents ``a < b`` in one cell at step ``t`` (``vertex``), or trading cells from ``t`` to ``t + 1``
    (``swap``)."""

    kind: str
    t: int
    a: int
    b: int
    cell: Coord


# ------------------------------------------------------------------------------ coordinates and map


def file_coords(grid: Grid, points: np.ndarray) -> np.ndarray:
    """(K, 2) metres -> (K, 2) int (x column, y row from the top) of the cells they fall in."""
    cells = grid.cells_of(points)
    return np.stack([cells[:, 0], grid.ny - 1 - cells[:, 1]], axis=1)


def map_text(grid: Grid) -> str:
    """The planning grid as a MovingAI map: ``type octile``, ``height``, ``width``, ``map``, rows of ``.``/``@``
    (top row first)."""
    rows = ["".join("@" if b else "." for b in row) for row in np.asarray(grid.blocked, dtype=bool)[::-1]]
    return "\n".join(["type octile", f"height {grid.ny}", f"width {grid.nx}", "map", *rows]) + "\n"


# ------------------------------------------------------------------------------------- sampling


def _positions(tracks: list[tuple[np.ndarray, np.ndarray]], times: np.ndarray) -> np.ndarray:
    """(T, N, 2) metres: each track (t, xy) interpolated at ``times``, held before its first and after its last
    point."""
    out = np.empty((len(times), len(tracks), 2))
    for i, (t, xy) in enumerate(tracks):
        out[:, i, 0] = np.interp(times, t, xy[:, 0])
        out[:, i, 1] = np.interp(times, t, xy[:, 1])
    return out


def sample_configs(tracks: list[tuple[np.ndarray, np.ndarray]], grid: Grid, step_s: float,
                   t_start: float = 0.0) -> tuple[Config, ...]:
    """Configurations every ``step_s`` from ``t_start`` (the module's rule: skips cut finer, ends at the last
    change). ``tracks[i]`` is agent i's (times, (K, 2) metres), times increasing."""
    if not tracks:
        return ()
    if not step_s > 0:
        raise ValueError(f"step {step_s}: must be > 0")
    t_end = max(float(t[-1]) for t, _ in tracks)
    steps = max(int(math.ceil((t_end - t_start) / step_s - 1e-9)), 0)
    times = t_start + step_s * np.arange(steps + 1)
    cells = _cells(tracks, grid, times)
    for _ in range(MAX_REFINE):
        jump = np.abs(np.diff(cells, axis=0)).max(axis=(1, 2)) if len(times) > 1 else np.zeros(0, dtype=int)
        skips = np.nonzero(jump > 1)[0]
        if not len(skips):
            break
        extra = np.concatenate([times[k] + (times[k + 1] - times[k]) * np.arange(1, jump[k]) / jump[k]
                                for k in skips])
        times = np.sort(np.concatenate([times, extra]))
        cells = _cells(tracks, grid, times)
    moved = np.nonzero((np.diff(cells, axis=0) != 0).any(axis=(1, 2)))[0]
    last = int(moved[-1]) + 1 if len(moved) else 0
    return tuple(tuple((int(x), int(y)) for x, y in step) for step in cells[: last + 1])


def _cells(tracks, grid: Grid, times: np.ndarray) -> np.ndarray:
    pos = _positions(tracks, times)
    flat = file_coords(grid, pos.reshape(-1, 2))
    return flat.reshape(len(times), len(tracks), 2)


def path_tracks(paths: list[np.ndarray], speed: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each polyline (K, 2) metres driven from time 0 at ``speed`` m/s: (times, points); a single point waits."""
    out = []
    for path in paths:
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(pts) < 2 or polyline_length(pts) == 0.0:
            out.append((np.zeros(1), pts[:1]))
            continue
        seg = np.hypot(*np.diff(pts, axis=0).T)
        keep = np.concatenate([[True], seg > 0])
        t = np.concatenate([[0.0], np.cumsum(seg)]) / speed
        out.append((t[keep], pts[keep]))
    return out


# ------------------------------------------------------------------------------- text and checks


def render(sol: MapfSolution) -> str:
    """The solution file: header lines, then ``t:(x,y),(x,y),...,`` per step, every tuple followed by a comma."""

    def config(c: Config) -> str:
        return "".join(f"({x},{y})," for x, y in c)

    head = [f"agents={sol.agents}", f"map_file={sol.map_file}", f"solver={sol.solver}",
            f"solved={int(sol.solved)}", f"soc={sol.soc}", f"makespan={sol.makespan}",
            f"comp_time={sol.comp_time_ms:.0f}", f"starts={config(sol.starts)}", f"goals={config(sol.goals)}",
            "solution="]
    return "\n".join(head + [f"{t}:{config(c)}" for t, c in enumerate(sol.configs)]) + "\n"


_POS = re.compile(r"\((\d+),(\d+)\),")


def parse(text: str) -> MapfSolution:
    """A solution file back (header fields and the ``t:`` lines); ValidationError when it is not one."""
    head: dict[str, str] = {}
    configs: list[Config] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if ":(" in line:
            t, _, rest = line.partition(":")
            if not t.isdigit() or int(t) != len(configs):
                raise ValidationError(f"line {n}: step {t!r}, expected {len(configs)}")
            configs.append(tuple((int(x), int(y)) for x, y in _POS.findall(rest)))
        elif "=" in line:
            key, _, value = line.partition("=")
            head[key] = value
    if not configs:
        raise ValidationError("no solution lines (t:(x,y),...)")
    try:
        return MapfSolution(map_file=head.get("map_file", ""), solver=head.get("solver", ""),
                            comp_time_ms=float(head.get("comp_time", 0)), configs=tuple(configs),
                            solved=head.get("solved", "1") == "1")
    except ValueError as exc:
        raise ValidationError(f"header: {exc}") from None


def conflicts(configs: tuple[Config, ...]) -> list[Conflict]:
    """Every vertex conflict (two agents in one cell at a step) and swap conflict (two agents trading cells
    between consecutive steps), in step order."""
    out: list[Conflict] = []
    for t, c in enumerate(configs):
        at: dict[Coord, int] = {}
        for i, cell in enumerate(c):
            if cell in at:
                out.append(Conflict("vertex", t, at[cell], i, cell))
            else:
                at[cell] = i
        if t + 1 < len(configs):
            nxt = configs[t + 1]
            before = {cell: i for i, cell in enumerate(c)}
            for i, (u, v) in enumerate(zip(c, nxt)):
                j = before.get(v)
                if u != v and j is not None and j > i and nxt[j] == u:
                    out.append(Conflict("swap", t, i, j, u))
    return out


def validate(sol: MapfSolution, blocked_rows: np.ndarray) -> None:
    """The format's rules, or ValidationError naming the agent, the step and the reason: every configuration
    has every agent; each agent's cell is on the map and free (``blocked_rows[y, x]``, the .map's rows, top
    first); between two configurations an agent moves at most one cell in x and in y. Conflicts between
    agents are not format errors (:func:`conflicts` lists them)."""
    height, width = blocked_rows.shape
    n = sol.agents
    for t, c in enumerate(sol.configs):
        if len(c) != n:
            raise ValidationError(f"step {t}: {len(c)} agents, step 0 has {n}")
        for i, (x, y) in enumerate(c):
            if not (0 <= x < width and 0 <= y < height):
                raise ValidationError(f"agent {i} at step {t}: cell ({x},{y}) is off the {width}x{height} map")
            if blocked_rows[y, x]:
                raise ValidationError(f"agent {i} at step {t}: cell ({x},{y}) is blocked")
            if t and max(abs(x - sol.configs[t - 1][i][0]), abs(y - sol.configs[t - 1][i][1])) > 1:
                raise ValidationError(f"agent {i} from step {t - 1} to {t}: {sol.configs[t - 1][i]} -> ({x},{y}) "
                                      "is more than one cell")


def summary(found: list[Conflict], limit: int = 5) -> str:
    """``N vertex and M swap conflicts`` and the first few."""
    vertex = sum(1 for c in found if c.kind == "vertex")
    text = f"{vertex} vertex and {len(found) - vertex} swap conflicts"
    if found:
        text += ": " + "; ".join(f"{c.kind} t={c.t} agents {c.a},{c.b} at ({c.cell[0]},{c.cell[1]})"
                                 for c in found[:limit]) + (" ..." if len(found) > limit else "")
    return text


# ------------------------------------------------------------------------------ plans and runs


def plan_solution(grid: Grid, robots: np.ndarray, paths: dict[int, np.ndarray], *, map_file: str, solver: str,
                  comp_time_ms: float, speed: float = 1.0) -> MapfSolution:
    """A plan as a solution: every robot an agent (in robot order), each assigned robot driving its path from
    step 0 at ``speed`` m/s with no waiting (the plan carries no timing: execution adds right-of-way), spares
    staying put."""
    starts = np.asarray(robots, dtype=float).reshape(-1, 2)
    polylines = [np.asarray(paths.get(i, starts[i:i + 1]), dtype=float) for i in range(len(starts))]
    configs = sample_configs(path_tracks(polylines, speed), grid, grid.resolution / speed)
    return MapfSolution(map_file=map_file, solver=solver, comp_time_ms=comp_time_ms, configs=configs)


def run_solution(messages, *, map_file: str) -> tuple[MapfSolution, Grid]:
    """An executed run (its messages in recorded order) as a solution on its planning grid: every robot of the
    run setup an agent, from the common start, cells of the executed tracks (recorded states, interpolated).
    ValidationError when the run has no run setup or no robot state."""
    from reformation.analysis.metrics import common_start, replay, robot_tracks
    from reformation.protocol.map import setup_grid
    from reformation.protocol.messages import MAX_SPEED_MPS

    rp = replay(messages)
    setup = rp.setup
    if setup is None:
        raise ValidationError("no run setup recorded: the map and the robots are unknown")
    tracks = robot_tracks(rp)
    if not tracks:
        raise ValidationError("no robot state recorded")
    grid = setup_grid(setup)
    starts = np.asarray(setup.robots, dtype=float).reshape(-1, 2)
    speeds = [p.max_speed for rb in rp.robots.values() for p in rb.plans if p.max_speed > 0]
    speed = max(speeds) if speeds else MAX_SPEED_MPS
    t0 = common_start(rp).t
    agents = []
    for i, start in enumerate(starts):
        tr = tracks.get(i)
        if tr is None or not len(tr.t):
            agents.append((np.array([t0]), start[None, :]))
            continue
        t, xy = tr.t, tr.xy
        if t[0] > t0:                      # before its first state a robot stands at its start
            t, xy = np.concatenate([[t0], t]), np.concatenate([start[None, :], xy])
        agents.append((t, xy))
    configs = sample_configs(agents, grid, grid.resolution / speed, t_start=t0)
    solver = f"reformation-{setup.method}"
    return MapfSolution(map_file=map_file, solver=solver, comp_time_ms=1000.0 * float(setup.planning_seconds),
                        configs=configs), grid


def file_stem(name: str) -> str:
    """A name (run id, scenario name) as a file name stem: letters, digits, ``_``, ``-`` and ``.``."""
    return "".join(ch if ch.isalnum() or ch in "_-." else "-" for ch in name).strip(".") or "run"


def write_files(out_dir, stem: str, sol: MapfSolution, grid: Grid) -> tuple:
    """Write ``DIR/<stem>.map`` (the grid) and ``DIR/<stem>.txt`` (the solution, whose ``map_file`` should be
    ``<stem>.map``); returns both paths. OSError when they cannot be written."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = (out / f"{stem}.map", out / f"{stem}.txt")
    for path, text in zip(paths, (map_text(grid), render(sol))):
        path.write_text(text, encoding="ascii")
    return paths
