"""Pure parsers for the MovingAI grid benchmark formats (``.map`` and ``.scen``).

Rows are stored as read: ``blocked[y, x]`` with y = 0 the FILE's top row, which is
exactly MovingAI's (x, y) indexing. Our own grids put y = 0 at the bottom; since
the 8-connected no-corner-cutting distance is invariant under a vertical flip, a
map can be searched in either orientation as long as cells are indexed consistently
(``cell = (x, y)`` of the file, looked up as ``blocked[y, x]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reformation.protocol.errors import ScenarioError

PASSABLE = frozenset(".GS")      # ground, ground, swamp (passable in the MovingAI definition)
BLOCKED = frozenset("@OTW")      # out of bounds, out of bounds, trees, water


@dataclass(frozen=True)
class ScenLine:
    """One benchmark query: start and goal cells (file x, y) and the known optimal length (cells)."""

    map_name: str
    width: int
    height: int
    sx: int
    sy: int
    gx: int
    gy: int
    optimal_length: float

    def __iter__(self):  # unpack like the tuple (map_name, w, h, sx, sy, gx, gy, optimal_length)
        return iter((self.map_name, self.width, self.height, self.sx, self.sy,
                     self.gx, self.gy, self.optimal_length))


def parse_map(text: str, source: str = "<map>") -> np.ndarray:
    """``blocked[y, x]`` (bool, rows as in the file) from a MovingAI ``.map`` text."""
    lines = text.splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if parts:
            header[parts[0].lower()] = " ".join(parts[1:])
        i += 1
    if i == len(lines):
        raise ScenarioError(source, "map", "no 'map' line before the grid")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError) as exc:
        raise ScenarioError(source, "height/width", f"missing or not an integer ({exc})") from None
    rows = lines[i + 1 : i + 1 + height]
    if len(rows) != height:
        raise ScenarioError(source, "map", f"{len(rows)} grid rows, header says height {height}")
    blocked = np.zeros((height, width), dtype=bool)
    for y, row in enumerate(rows):
        row = row.rstrip("\r\n")
        if len(row) < width:
            raise ScenarioError(source, f"map row {y}", f"{len(row)} characters, header says width {width}")
        chars = np.frombuffer(row[:width].encode("ascii", "replace"), dtype=np.uint8)
        unknown = set(row[:width]) - PASSABLE - BLOCKED
        if unknown:
            raise ScenarioError(source, f"map row {y}", f"unknown terrain {sorted(unknown)!r}")
        blocked[y] = np.isin(chars, np.frombuffer("".join(sorted(BLOCKED)).encode(), dtype=np.uint8))
    return blocked


def parse_scen(text: str, source: str = "<scen>") -> list[ScenLine]:
    """Every query of a MovingAI ``.scen`` text (``version 1``, tab-separated lines)."""
    out: list[ScenLine] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lower().startswith("version"):
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) < 9:
            raise ScenarioError(source, f"line {n}", f"expected 9 fields, got {len(parts)}")
        try:
            _, name, w, h, sx, sy, gx, gy, length = parts[:9]
            out.append(ScenLine(name, int(w), int(h), int(sx), int(sy), int(gx), int(gy), float(length)))
        except ValueError as exc:
            raise ScenarioError(source, f"line {n}", str(exc)) from None
    return out
