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
