"""An independent reader of a run's recording: straight lines between each robot's consecutive states, nothing more.

The project's own analysis (``tracks.py``) puts back the corners a robot announced in
``next`` and the waypoints it was granted, so it can judge a sparse recording. This
reader does not: it reads the MCAP file with the plain ``mcap`` reader and JSON, takes
each robot's recorded ``(t, x, y)`` states in time order, and assumes the robot moved on
the straight line between two consecutive ones at constant speed, as any outside tool
drawing the recording would. Where a robot reports every instant its velocity changes
(its knots, ``agents/pilot.py``), those lines are its true path and this reader finds
what the project's analysis finds; where states are too sparse it cuts corners, and the
contacts and obstacle crossings it reports then say the recording is too sparse.

What it reports: states per robot per simulated second, contact episodes (two centres
closer than twice the robot radius at an instant of a fine common clock, 0.02 simulated
s by default; an episode per rising edge per pair), the minimum separation, and the
segments that pass through blocked cells of the run's map (the first RunSetup's grid),
with how deep they cut in. The map's format is read with ``protocol/map.py``, its one
home; nothing else of the project is used.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

import numpy as np

from reformation.protocol.map import Grid, build_grid, decode_blocked

DEFAULT_DT = 0.02          # simulated s between the instants at which distances are judged
SAMPLE_M = 0.02            # metres between the points at which a segment is tested against the map
_EDGE = 1e-6               # metres: a point this close to a cell's edge is not inside the cell
_STATE_TOPIC = re.compile(r"^reform/[^/]+/robot/(\d+)/state$")
_SETUP_TOPIC = re.compile(r"^reform/[^/]+/coordinator/setup$")


@dataclass(frozen=True)
class Polyline:
    """One robot's recorded states: ``t`` increasing simulated s, ``xy`` (K, 2) metres."""

    robot: int
    t: np.ndarray
    xy: np.ndarray


@dataclass(frozen=True)
class Crossing:
    """A segment between two consecutive states of ``robot`` that passes through a blocked cell."""

    robot: int
    t0: float
    t1: float
    depth_m: float             # how far into the blocked cells it goes (distance to the nearest free cell)


@dataclass(frozen=True)
class Verdict:
    robots: int
    states: int
    sim_s: float                          # simulated s from the first to the last state
    states_per_robot_s: float             # states / (robots x sim_s)
    contacts: list[tuple[int, int, float, float]]   # (a, b, t start, closest distance m) per episode
    min_separation_m: float
    crossings: list[Crossing] = field(default_factory=list)
    dt: float = DEFAULT_DT

    @property
    def max_depth_m(self) -> float:
        return max((c.depth_m for c in self.crossings), default=0.0)

    def as_dict(self) -> dict:
        return dict(robots=self.robots, states=self.states, sim_s=round(self.sim_s, 3),
                    states_per_robot_s=round(self.states_per_robot_s, 4), contacts=len(self.contacts),
                    min_separation_m=None if math.isinf(self.min_separation_m) else round(self.min_separation_m, 4),
                    crossings=len(self.crossings), max_depth_m=round(self.max_depth_m, 4), dt=self.dt)

    def line(self) -> str:
        sep = "-" if math.isinf(self.min_separation_m) else f"{self.min_separation_m:.2f} m"
        depth = f" (up to {self.max_depth_m:.2f} m deep)" if self.crossings else ""
        return (f"straight-line reader: {self.states_per_robot_s:.2f} states/robot/s, {len(self.contacts)} contacts "
                f"(min sep {sep}), {len(self.crossings)} segments through obstacles{depth}")


def polyline(robot: int, t, x, y) -> Polyline:
    """States in any order; of states with the same time the last one given counts."""
    t = np.asarray(t, dtype=float)
    order = np.argsort(t, kind="stable")
    t = t[order]
    xy = np.stack([np.asarray(x, dtype=float)[order], np.asarray(y, dtype=float)[order]], axis=1).reshape(-1, 2)
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = t[1:] > t[:-1]
    return Polyline(int(robot), t[keep], xy[keep])


def positions(lines: list[Polyline], clock: np.ndarray) -> np.ndarray:
    """(T, N, 2): every robot on ``clock`` by straight lines between its states (before its first and
    after its last state, where it was then)."""
    out = np.empty((len(clock), len(lines), 2))
    for i, pl in enumerate(lines):
        out[:, i, 0] = np.interp(clock, pl.t, pl.xy[:, 0])
        out[:, i, 1] = np.interp(clock, pl.t, pl.xy[:, 1])
    return out


def contacts(lines: list[Polyline], contact_m: float, dt: float = DEFAULT_DT,
             block: int = 256) -> tuple[list[tuple[int, int, float, float]], float]:
    """Contact episodes (a, b, t start, closest m) and the minimum separation, judged every ``dt`` s."""
    from scipy.spatial import cKDTree

    lines = [pl for pl in lines if len(pl.t)]
    if len(lines) < 2:
        return [], math.inf
    t0 = min(float(pl.t[0]) for pl in lines)
    t1 = max(float(pl.t[-1]) for pl in lines)
    clock = t0 + dt * np.arange(int(math.floor((t1 - t0) / dt + 1e-9)) + 1)
    if clock[-1] < t1:
        clock = np.append(clock, t1)
    robots = [pl.robot for pl in lines]
    limit = contact_m - 1e-9
    min_sep = math.inf
    touching: dict[tuple[int, int], int] = {}       # pair -> episode index, while in contact
    episodes: list[list] = []
    for s in range(0, len(clock), block):
        pos = positions(lines, clock[s:s + block])
        for k in range(len(pos)):
            tree = cKDTree(pos[k])
            d, _ = tree.query(pos[k], k=2)
            min_sep = min(min_sep, float(d[:, 1].min()))
            now = {}
            for i, j in tree.query_pairs(limit, output_type="ndarray"):
                a, b = sorted((robots[i], robots[j]))
                dist = float(np.hypot(*(pos[k, i] - pos[k, j])))
                if dist >= limit:
                    continue
                e = touching.get((a, b))
                if e is None:
                    e = len(episodes)
                    episodes.append([a, b, float(clock[s + k]), dist])
                else:
                    episodes[e][3] = min(episodes[e][3], dist)
                now[(a, b)] = e
            touching = now
    return [tuple(e) for e in episodes], min_sep


def crossings(lines: list[Polyline], grid: Grid, sample_m: float = SAMPLE_M) -> list[Crossing]:
    """Segments between consecutive states that pass through the open interior of a blocked cell."""
    blocked, res = np.asarray(grid.blocked, dtype=bool), float(grid.resolution)
    ny, nx = blocked.shape
    out = []
    for pl in lines:
        for k in range(len(pl.t) - 1):
            a, b = pl.xy[k], pl.xy[k + 1]
            n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / sample_m)) + 1)
            f = np.linspace(0.0, 1.0, n)[:, None]
            pts = a + f * (b - a)
            gx, gy = pts[:, 0] / res, pts[:, 1] / res
            ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
            inside = (np.minimum(gx - ix, ix + 1 - gx) * res > _EDGE) & (np.minimum(gy - iy, iy + 1 - gy) * res > _EDGE)
            on_map = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
            hit = inside & on_map
            hit[hit] = blocked[iy[hit], ix[hit]]
            if hit.any():
                depth = max(_depth(blocked, res, p) for p in pts[hit])
                out.append(Crossing(pl.robot, float(pl.t[k]), float(pl.t[k + 1]), depth))
    return out


def _depth(blocked: np.ndarray, res: float, p, window: int = 4) -> float:
    """Distance (m) from point ``p`` in a blocked cell to the nearest free cell (capped by the window)."""
    ny, nx = blocked.shape
    ix, iy = int(p[0] // res), int(p[1] // res)
    best = window * res
    for jy in range(max(iy - window, 0), min(iy + window + 1, ny)):
        for jx in range(max(ix - window, 0), min(ix + window + 1, nx)):
            if not blocked[jy, jx]:
                dx = max(jx * res - p[0], 0.0, p[0] - (jx + 1) * res)
                dy = max(jy * res - p[1], 0.0, p[1] - (jy + 1) * res)
                best = min(best, math.hypot(dx, dy))
    return best


def judge(lines: list[Polyline], radius: float, grid: Grid | None, dt: float = DEFAULT_DT) -> Verdict:
    """What straight lines between the states say: rate, contacts, minimum separation, obstacle crossings."""
    lines = [pl for pl in lines if len(pl.t)]
    states = sum(len(pl.t) for pl in lines)
    t0 = min((float(pl.t[0]) for pl in lines), default=0.0)
    t1 = max((float(pl.t[-1]) for pl in lines), default=0.0)
    span = t1 - min(t0, 0.0)
    found, min_sep = contacts(lines, 2.0 * radius, dt)
    return Verdict(robots=len(lines), states=states, sim_s=span,
                   states_per_robot_s=states / (len(lines) * span) if lines and span > 0 else 0.0,
                   contacts=found, min_separation_m=min_sep,
                   crossings=crossings(lines, grid) if grid is not None else [], dt=dt)


def _grid(setup: dict) -> Grid:
    size = (float(setup["size"][0]), float(setup["size"][1]))
    res = float(setup["resolution"])
    blocked = decode_blocked(list(setup.get("blocked_rle") or []), size, res)
    if blocked is not None:
        return Grid(blocked=blocked, resolution=res)
    return build_grid(size, res, np.asarray(setup.get("obstacles") or [], dtype=float).reshape(-1, 4),
                      float(setup["robot_radius"]))


def read(stream, dt: float = DEFAULT_DT) -> Verdict:
    """Judge the recording in ``stream`` (an MCAP file opened for reading in binary)."""
    from mcap.reader import make_reader

    states: dict[int, list[tuple[float, float, float]]] = {}
    setup = None
    for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
        m = _STATE_TOPIC.match(channel.topic)
        if m:
            st = json.loads(message.data)
            states.setdefault(int(m[1]), []).append((float(st["t"]), float(st["x"]), float(st["y"])))
        elif setup is None and _SETUP_TOPIC.match(channel.topic):
            setup = json.loads(message.data)
    lines = [polyline(r, *np.asarray(v, dtype=float).reshape(-1, 3).T) for r, v in sorted(states.items())]
    radius = float(setup["robot_radius"]) if setup is not None else 0.5
    return judge(lines, radius, _grid(setup) if setup is not None else None, dt)


def read_file(path, dt: float = DEFAULT_DT) -> Verdict:
    with open(path, "rb") as f:
        return read(f, dt)


if __name__ == "__main__":          # python -m reformation.analysis.straight_lines RUN.mcap ...
    import sys

    for arg in sys.argv[1:]:
        v = read_file(arg)
        print(f"{arg}: {v.line()}")
        print(json.dumps(v.as_dict()))
