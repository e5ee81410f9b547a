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
    bucket: int = 0           # the file's first field: queries of similar length share a bucket
    line: int = 0             # 1-based line number in the file (0: not from a file)

    def __iter__(self):  # unpack like the tuple (map_name, w, h, sx, sy, gx, gy, optimal_length)
        return iter((self.map_name, self.width, self.height, self.sx, self.sy,
                     self.gx, self.gy, self.optimal_length))


def grid_rows(source: str, field: str, rows: list[str]) -> np.ndarray:
    """Text rows of terrain characters -> ``blocked[row, col]`` (bool), rows as given.

    Every row must have the first row's width; ``field`` names a row in errors, with ``{}``
    for its index (``"map.rows[{}]"``).
    """
    if not rows:
        raise ScenarioError(source, field.format("").rstrip(" []"), "no map rows")
    width = len(rows[0])
    if width == 0:
        raise ScenarioError(source, field.format(0), "empty map row")
    blocked_codes = np.frombuffer("".join(sorted(BLOCKED)).encode(), dtype=np.uint8)
    out = np.zeros((len(rows), width), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ScenarioError(source, field.format(r), f"{len(row)} characters, the first row has {width}")
        unknown = set(row) - PASSABLE - BLOCKED
        if unknown:
            raise ScenarioError(source, field.format(r), f"unknown terrain {''.join(sorted(unknown))!r}: "
                                "use . G S (passable) or @ O T W (blocked)")
        out[r] = np.isin(np.frombuffer(row.encode("ascii"), dtype=np.uint8), blocked_codes)
    return out


def parse_map(text: str, source: str = "<map>") -> np.ndarray:
    """``blocked[y, x]`` (bool, rows as in the file) from a MovingAI ``.map`` text.

    The one MovingAI parser: the scenario loader flips its result to put y = 0 at the bottom.
    """
    lines = text.splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        elif parts:
            raise ScenarioError(source, f"line {i + 1}", f"unexpected header line {lines[i].strip()!r}")
        i += 1
    if i == len(lines):
        raise ScenarioError(source, "map", "not a MovingAI map: no 'map' line before the grid")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise ScenarioError(source, "height/width", "the header needs integer 'height' and 'width'") from None
    rows = [row.rstrip("\r\n") for row in lines[i + 1 : i + 1 + height]]
    if len(rows) != height:
        raise ScenarioError(source, "map", f"{len(rows)} grid rows, header says height {height}")
    blocked = grid_rows(source, "map row {}", rows)
    if blocked.shape[1] != width:
        raise ScenarioError(source, "map row 0", f"{blocked.shape[1]} characters, header says width {width}")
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
            bucket, name, w, h, sx, sy, gx, gy, length = parts[:9]
            out.append(ScenLine(name, int(w), int(h), int(sx), int(sy), int(gx), int(gy), float(length),
                                bucket=int(bucket), line=n))
        except ValueError as exc:
            raise ScenarioError(source, f"line {n}", str(exc)) from None
    return out


def check_lengths(map_text: str, scen_text: str, *, rtol: float = 1e-6, atol: float = 1e-5,
                  map_source: str = "<map>", scen_source: str = "<scen>", stride: int = 1):
    """(lines checked, mismatches [(line, ours)]) for a map and its scenario (every ``stride``-th line)."""
    from reformation.coordinator.planning.geodesic import Searcher

    blocked = parse_map(map_text, map_source)
    lines = parse_scen(scen_text, scen_source)[::stride]
    h, w = blocked.shape
    for n, ln in enumerate(lines):
        if (ln.width, ln.height) != (w, h):
            raise ScenarioError(scen_source, f"query {n}", f"map is {ln.width}x{ln.height}, {map_source} is {w}x{h}")
        for x, y in ((ln.sx, ln.sy), (ln.gx, ln.gy)):
            if not (0 <= x < w and 0 <= y < h):
                raise ScenarioError(scen_source, f"query {n}", f"cell ({x}, {y}) off the map")
    by_start: dict[tuple[int, int], list[int]] = {}
    for n, ln in enumerate(lines):
        by_start.setdefault((ln.sx, ln.sy), []).append(n)
    searcher = Searcher(blocked)
    mismatches = []
    for start, idx in by_start.items():
        goals = np.array([(lines[i].gx, lines[i].gy) for i in idx], dtype=np.int64)
        values, _, _ = searcher.rows(np.array([start]), goals, -2, 0.0)
        for i, ours in zip(idx, values[0].tolist()):
            ref = lines[i].optimal_length
            if not abs(ours - ref) <= atol + rtol * abs(ref):
                mismatches.append((lines[i], ours))
    return len(lines), mismatches
