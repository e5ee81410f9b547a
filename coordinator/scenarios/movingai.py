"""MovingAI ``.map`` files and inline ``rows`` -> raw blocked cells ``[iy, ix]``.

One map cell is ``resolution`` metres. The file's first text row is the top
of the map (highest y), so the picture keeps its orientation with our origin
at the lower-left corner: MovingAI cell (x, y) is our cell (x, height - 1 - y).
Passable: ``.`` ``G`` ``S``; blocked: ``@`` ``O`` ``T`` ``W``.
"""

from __future__ import annotations

import numpy as np

from reformation.protocol.errors import ScenarioError

FREE = frozenset(".GS")
BLOCKED = frozenset("@OTW")


def rows_to_blocked(source: str, field: str, rows: list[str]) -> np.ndarray:
    """Text rows, top row first -> blocked[iy, ix] with iy = 0 at the bottom."""
    if not rows:
        raise ScenarioError(source, field, "no map rows")
    width = len(rows[0])
    if width == 0:
        raise ScenarioError(source, f"{field}[0]", "empty map row")
    out = np.zeros((len(rows), width), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ScenarioError(source, f"{field}[{r}]", f"row has {len(row)} cells, the first row has {width}")
        bad = set(row) - FREE - BLOCKED
        if bad:
            raise ScenarioError(source, f"{field}[{r}]",
                                f"unknown map character(s) {''.join(sorted(bad))!r}: use . G S (free) or @ O T W")
        out[r] = [c in BLOCKED for c in row]
    return out[::-1].copy()


def read_map(path: str, source: str | None = None) -> np.ndarray:
    """Parse a MovingAI ``.map`` file (``type``, ``height``, ``width``, ``map``, rows)."""
    src = source or path
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise ScenarioError(src, "map.movingai", f"cannot read {path}: {exc.strerror or exc}") from None
    header: dict[str, str] = {}
    body_at = None
    for n, line in enumerate(lines):
        word = line.strip()
        if word == "map":
            body_at = n + 1
            break
        parts = word.split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        elif word:
            raise ScenarioError(src, f"{path} line {n + 1}", f"unexpected header line {word!r}")
    if body_at is None:
        raise ScenarioError(src, path, "not a MovingAI map: no 'map' line")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise ScenarioError(src, path, "MovingAI header needs integer 'height' and 'width'") from None
    rows = [line.rstrip("\r\n") for line in lines[body_at:body_at + height]]
    if len(rows) != height:
        raise ScenarioError(src, path, f"header says height {height}, file has {len(rows)} map rows")
    blocked = rows_to_blocked(src, f"{path} row", rows)
    if blocked.shape[1] != width:
        raise ScenarioError(src, path, f"header says width {width}, rows have {blocked.shape[1]} cells")
    return blocked
