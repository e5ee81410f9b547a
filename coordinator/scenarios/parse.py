"""TOML data -> a validated Scenario. Every rejection is a ScenarioError(source, field, reason).

Schema (every table rejects unknown keys)::

    name = "..."            # optional, default: the file's stem
    description = "..."     # optional
    [map]      size = [W, H], resolution, robot_radius, obstacles = [[x0, y0, x1, y1], ...],
               movingai = "file.map" | rows = ["..@@..", ...]   (cell maps; size then optional)
    [robots]   positions = [[x, y], ...]  |  generate = {kind = "normal" | "lattice", ...}
    [targets]  positions = [[x, y], ...]  |  generate = {...}
"""

from __future__ import annotations

import math
import os

import numpy as np

from reformation.coordinator.scenarios import checks, generators
from reformation.coordinator.scenarios.model import Scenario, expanded_grid
from reformation.coordinator.scenarios.movingai import read_map, rows_to_blocked
from reformation.coordinator.scenarios.regions import largest_free_region
from reformation.protocol.errors import ScenarioError

MAX_CELLS = 25_000_000

TOP_KEYS = {"name", "description", "map", "robots", "targets"}
MAP_KEYS = {"size", "resolution", "robot_radius", "clearance_m", "obstacles", "movingai", "rows"}
POINTS_KEYS = {"positions", "generate"}
GENERATOR_KEYS = {
    "normal": {"kind", "count", "mean", "std", "seed"},
    "lattice": {"kind", "count", "region"},
}


class Fields:
    """Typed access to TOML values; every failure names ``source`` and the dotted field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, reason: str):
        raise ScenarioError(self.source, field, reason)

    def table(self, value, field: str, allowed: set[str], required: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            self.fail(field, f"expected a table, got {_kind(value)}")
        for key in value:
            if key not in allowed:
                self.fail(_join(field, key), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for key in required:
            if key not in value:
                self.fail(_join(field, key), "missing")
        return value

    def number(self, value, field: str, *, minimum: float | None = None, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number, got {_kind(value)}")
        out = float(value)
        if not math.isfinite(out):
            self.fail(field, f"expected a finite number, got {value}")
        if positive and out <= 0:
            self.fail(field, f"must be > 0, got {value}")
        if minimum is not None and out < minimum:
            self.fail(field, f"must be >= {minimum:g}, got {value}")
        return out

    def integer(self, value, field: str, *, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(field, f"expected an integer, got {_kind(value)}")
        if value < minimum:
            self.fail(field, f"must be >= {minimum}, got {value}")
        return int(value)

    def string(self, value, field: str) -> str:
        if not isinstance(value, str):
            self.fail(field, f"expected a string, got {_kind(value)}")
        return value

    def vector(self, value, field: str, width: int, **number_kw) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != width:
            self.fail(field, f"expected an array of {width} numbers, got {_kind(value)}")
        return tuple(self.number(v, f"{field}[{k}]", **number_kw) for k, v in enumerate(value))

    def vectors(self, value, field: str, width: int) -> np.ndarray:
        if not isinstance(value, list):
            self.fail(field, f"expected an array of [{_axes(width)}] arrays, got {_kind(value)}")
        rows = [self.vector(v, f"{field}[{i}]", width) for i, v in enumerate(value)]
        return np.array(rows, dtype=float).reshape(-1, width)


def _join(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


def _axes(width: int) -> str:
    return "x, y" if width == 2 else "x0, y0, x1, y1"


def _kind(value) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, str):
        return f"a string ({value!r})"
    return f"{type(value).__name__} ({value!r})"


def _read_map(f: Fields, data: dict, base_dir: str):
    """-> (size, resolution, robot_radius, obstacles, raw blocked or None)."""
    m = f.table(data, "map", MAP_KEYS, required=("resolution", "robot_radius"))
    resolution = f.number(m["resolution"], "map.resolution", positive=True)
    radius = f.number(m["robot_radius"], "map.robot_radius", minimum=0.0)
    if "movingai" in m and "rows" in m:
        f.fail("map.rows", "give either map.movingai or map.rows, not both")
    blocked = None
    if "movingai" in m:
        path = f.string(m["movingai"], "map.movingai")
        full = path if os.path.isabs(path) else os.path.join(base_dir, path)
        blocked = read_map(full, f.source)
    elif "rows" in m:
        rows = m["rows"]
        if not isinstance(rows, list):
            f.fail("map.rows", f"expected an array of strings, got {_kind(rows)}")
        blocked = rows_to_blocked(f.source, "map.rows",
                                  [f.string(r, f"map.rows[{i}]") for i, r in enumerate(rows)])
    if blocked is not None:
        derived = (blocked.shape[1] * resolution, blocked.shape[0] * resolution)
        if "size" in m:
            size = f.vector(m["size"], "map.size", 2, positive=True)
            if any(abs(a - b) > 1e-9 for a, b in zip(size, derived)):
                f.fail("map.size", f"{list(size)} does not match the map cells: "
                       f"{blocked.shape[1]} x {blocked.shape[0]} cells of {resolution:g} m = {list(derived)}")
        size = derived
    elif "size" in m:
        size = f.vector(m["size"], "map.size", 2, positive=True)
    else:
        f.fail("map.size", "missing")
    cells = math.ceil(size[0] / resolution) * math.ceil(size[1] / resolution)
    if cells > MAX_CELLS:
        f.fail("map.resolution", f"{cells} cells is more than the {MAX_CELLS} this planner accepts")
    obstacles = f.vectors(m.get("obstacles", []), "map.obstacles", 4)
    for k, (x0, y0, x1, y1) in enumerate(obstacles):
        if not (x0 < x1 and y0 < y1):
            f.fail(f"map.obstacles[{k}]", f"[{x0:g}, {y0:g}, {x1:g}, {y1:g}] needs x0 < x1 and y0 < y1")
        if x1 <= 0 or y1 <= 0 or x0 >= size[0] or y0 >= size[1]:
            f.fail(f"map.obstacles[{k}]", f"[{x0:g}, {y0:g}, {x1:g}, {y1:g}] lies outside the map")
    return (float(size[0]), float(size[1])), resolution, radius, obstacles, blocked


def _points(f: Fields, data, table: str, size, grid, radius: float, allowed_cache: dict):
    """-> (points (K, 2), field prefix used in error messages)."""
    t = f.table(data, table, POINTS_KEYS)
    if ("positions" in t) == ("generate" in t):
        f.fail(table, "give exactly one of positions = [[x, y], ...] or generate = {kind = ...}")
    if "positions" in t:
        return f.vectors(t["positions"], f"{table}.positions", 2), f"{table}.positions"
    field = f"{table}.generate"
    g = t["generate"]
    if not isinstance(g, dict):
        f.fail(field, f"expected a table, got {_kind(g)}")
    if "kind" not in g:
        f.fail(f"{field}.kind", "missing")
    kind = f.string(g["kind"], f"{field}.kind")
    if kind not in GENERATOR_KEYS:
        f.fail(f"{field}.kind", f"unknown generator {kind!r} (known: {', '.join(sorted(GENERATOR_KEYS))})")
    f.table(g, field, GENERATOR_KEYS[kind], required=("count",))
    count = f.integer(g["count"], f"{field}.count", minimum=1)
    if "allowed" not in allowed_cache:
        allowed_cache["allowed"] = largest_free_region(grid.blocked)
    allowed = allowed_cache["allowed"]
    try:
        if kind == "normal":
            mean = f.vector(g.get("mean", [size[0] / 2, size[1] / 2]), f"{field}.mean", 2)
            std = f.vector(g.get("std", [size[0] / 6, size[1] / 6]), f"{field}.std", 2, positive=True)
            seed = f.integer(g.get("seed", 0), f"{field}.seed")
            pts = generators.normal_points(np.random.default_rng(seed), count, mean, std,
                                           size, grid, allowed, radius)
        else:
            region = f.vector(g.get("region", [0.0, 0.0, size[0], size[1]]), f"{field}.region", 4)
            if not (region[0] < region[2] and region[1] < region[3]):
                f.fail(f"{field}.region", "needs x0 < x1 and y0 < y1")
            pts = generators.lattice_points(count, region, size, grid, allowed, radius)
    except generators.PlacementFailed as exc:
        f.fail(field, f"cannot place {count} points: {exc}")
    return pts, field


def scenario_from_data(data: dict, source: str, *, base_dir: str = ".", default_name: str = "scenario") -> Scenario:
    """Validate parsed TOML ``data`` and build the Scenario (generators run here)."""
    f = Fields(source)
    top = f.table(data, "", TOP_KEYS, required=("map", "robots", "targets"))
    name = f.string(top.get("name", default_name), "name")
    if "description" in top:
        f.string(top["description"], "description")
    size, resolution, radius, obstacles, blocked = _read_map(f, top["map"], base_dir)
    clearance = f.number(top["map"].get("clearance_m", 0.0), "map.clearance_m", minimum=0.0)
    if clearance > 0 and resolution <= 2 * radius + clearance + 1e-9:
        f.fail("map.clearance_m", f"cells of {resolution:g} m must be wider than 2 * robot_radius + clearance_m = "
                                  f"{2 * radius + clearance:g} m, or robots at neighbouring cell centres break it")
    grid = expanded_grid(size, resolution, radius + clearance, obstacles, blocked)
    cache: dict = {}
    spacing = radius + clearance / 2          # points keep 2 r + clearance apart
    robots, robots_field = _points(f, top["robots"], "robots", size, grid, spacing, cache)
    targets, targets_field = _points(f, top["targets"], "targets", size, grid, spacing, cache)
    return build_checked(source, name, size, resolution, radius, obstacles, blocked, grid,
                         robots, targets, robots_field, targets_field, clearance_m=clearance)


def build_checked(source, name, size, resolution, radius, obstacles, blocked, grid,
                  robots, targets, robots_field="robots.positions", targets_field="targets.positions",
                  clearance_m: float = 0.0) -> Scenario:
    """Run every placement check, then build the Scenario (``grid`` grown by radius + clearance_m)."""
    spacing = radius + clearance_m / 2
    checks.check_points(source, robots_field, robots, size, grid, obstacles, spacing, "robots")
    checks.check_points(source, targets_field, targets, size, grid, obstacles, spacing, "targets")
    checks.check_counts(source, robots_field.split(".")[0], targets_field.split(".")[0],
                        len(robots), len(targets))
    checks.check_reachable(source, targets_field, grid, robots, targets)
    return Scenario(name=name, source=source, size=size, resolution=resolution, robot_radius=radius,
                    obstacles=obstacles, robots=robots, targets=targets, blocked=blocked, clearance_m=clearance_m)
