"""MovingAI ``.map`` files and inline ``rows`` -> raw blocked cells ``[iy, ix]``.

One map cell is ``resolution`` metres. The file's first text row is the top
of the map (highest y), so the picture keeps its orientation with our origin
at the lower-left corner: MovingAI cell (x, y) is our cell (x, height - 1 - y).
The parsing itself is ``coordinator/planning/movingai.py``'s, the only one.
"""

from __future__ import annotations

import numpy as np

from reformation.coordinator.planning.movingai import grid_rows, parse_map
from reformation.protocol.errors import ScenarioError


def rows_to_blocked(source: str, field: str, rows: list[str]) -> np.ndarray:
    """Text rows, top row first -> blocked[iy, ix] with iy = 0 at the bottom."""
    return grid_rows(source, field + "[{}]", rows)[::-1].copy()


def read_map(path: str, source: str | None = None) -> np.ndarray:
    """A MovingAI ``.map`` file -> blocked[iy, ix] with iy = 0 at the bottom."""
    src = source or path
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise ScenarioError(src, "map.movingai", f"cannot read {path}: {exc.strerror or exc}") from None
    return parse_map(text, f"{src}: {path}" if source else src)[::-1].copy()


def cell_centre(x: int, y: int, height: int, resolution: float = 1.0) -> tuple[float, float]:
    """The centre, in metres, of MovingAI cell (x, y) (row y counted from the file's top row)."""
    return ((x + 0.5) * resolution, (height - 1 - y + 0.5) * resolution)


def scen_points(map_blocked: np.ndarray, scen_path: str, agents: int, bucket: int | None = None,
                resolution: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(robots, targets) in metres: the first ``agents`` starts and goals of a MovingAI ``.scen`` file.

    ``map_blocked`` is the map as ``read_map`` gives it (``[iy, ix]``, iy = 0 at the bottom). With
    ``bucket`` only that bucket's lines count. A line whose map size differs from the map's, or whose
    start or goal is off the map or blocked, is a ScenarioError naming the file and the line.
    """
    from reformation.coordinator.planning.movingai import parse_scen

    try:
        with open(scen_path, encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise ScenarioError(scen_path, "--scen", f"cannot read: {exc.strerror or exc}") from None
    if agents < 1:
        raise ScenarioError(scen_path, "--agents", f"{agents}: give at least 1")
    lines = [ln for ln in parse_scen(text, scen_path) if bucket is None or ln.bucket == bucket]
    if len(lines) < agents:
        which = f" in bucket {bucket}" if bucket is not None else ""
        raise ScenarioError(scen_path, "--agents", f"{agents} agents asked, the file has {len(lines)} lines{which}")
    height, width = map_blocked.shape
    robots, targets = [], []
    seen: dict[tuple[str, int, int], int] = {}       # (start|goal, x, y) -> the line that has it
    for ln in lines[:agents]:
        where = f"line {ln.line}"
        if (ln.width, ln.height) != (width, height):
            raise ScenarioError(scen_path, where, f"map size {ln.width}x{ln.height}, the map is {width}x{height}")
        for noun, x, y, out in (("start", ln.sx, ln.sy, robots), ("goal", ln.gx, ln.gy, targets)):
            if not (0 <= x < width and 0 <= y < height):
                raise ScenarioError(scen_path, where, f"{noun} ({x}, {y}) is off the {width}x{height} map")
            if map_blocked[height - 1 - y, x]:
                raise ScenarioError(scen_path, where, f"{noun} ({x}, {y}) is a blocked cell of the map")
            other = seen.setdefault((noun, x, y), ln.line)
            if other != ln.line:
                raise ScenarioError(scen_path, where, f"{noun} ({x}, {y}) is also the {noun} of line {other}")
            out.append(cell_centre(x, y, height, resolution))
    return np.array(robots, dtype=float), np.array(targets, dtype=float)
