"""The built-in scenarios ``paper-1``, ``paper-2``, ``paper-3`` after the paper's Figure 12.

All three are 400 m x 100 m at 1 m cells with robot radius 0.5 m. Layout 1 has
ten medium obstacles; layout 2 fewer, larger ones; layout 3 more, smaller
ones (paper section 6.1). Robots follow a seeded 2-D normal around the map's
centre, targets a uniform formation over the whole map (paper 3.1.2, 5.1).
``paper-K:TxR`` is T targets and R robots; Table 1's sizes are 26x29, 36x39
and 46x50, and a bare ``paper-K`` means ``paper-K:26x29``. Seeds are fixed
per (layout, T, R), so a name always means the same scenario.
"""

from __future__ import annotations

import re

import numpy as np

from reformation.coordinator.scenarios import generators
from reformation.coordinator.scenarios.model import expanded_grid
from reformation.coordinator.scenarios.regions import largest_free_region
from reformation.protocol.errors import ScenarioError

SIZE_M = (400.0, 100.0)
RESOLUTION_M = 1.0
ROBOT_RADIUS_M = 0.5
TABLE1_SIZES = ((26, 29), (36, 39), (46, 50))
DEFAULT_SIZE = TABLE1_SIZES[0]
ROBOT_MEAN_M = (200.0, 50.0)
ROBOT_STD_M = (75.0, 22.0)
TARGET_REGION_M = (10.0, 8.0, 390.0, 92.0)

# [x0, y0, x1, y1] metres
LAYOUTS: dict[int, tuple[tuple[float, float, float, float], ...]] = {
    # ten medium obstacles, 25 m x 20 m give or take
    1: (
        (28, 58, 55, 80), (66, 18, 92, 40), (108, 52, 134, 76), (148, 12, 170, 36),
        (186, 44, 216, 64), (228, 70, 254, 92), (240, 14, 266, 34), (284, 44, 310, 66),
        (324, 12, 350, 34), (344, 62, 372, 86),
    ),
    # five large obstacles
    2: (
        (40, 28, 92, 72), (132, 56, 186, 96), (150, 4, 194, 38), (236, 30, 288, 70),
        (318, 8, 366, 52),
    ),
    # thirty small obstacles, about 10 m x 8 m
    3: (
        (16, 14, 26, 22), (22, 48, 32, 56), (18, 78, 28, 86), (46, 30, 56, 38),
        (50, 64, 60, 72), (74, 10, 84, 18), (78, 44, 88, 52), (72, 80, 82, 88),
        (102, 26, 112, 34), (104, 60, 114, 68), (128, 8, 138, 16), (132, 42, 142, 50),
        (126, 76, 136, 84), (156, 24, 166, 32), (160, 58, 170, 66), (184, 6, 194, 14),
        (186, 40, 196, 48), (182, 78, 192, 86), (212, 22, 222, 30), (214, 58, 224, 66),
        (240, 8, 250, 16), (242, 42, 252, 50), (238, 76, 248, 84), (268, 26, 278, 34),
        (270, 60, 280, 68), (296, 10, 306, 18), (298, 44, 308, 52), (294, 80, 304, 88),
        (326, 28, 336, 36), (330, 62, 340, 70),
    ),
}

_NAME = re.compile(r"^paper-(\d+)(?::(\d+)x(\d+))?$")


def is_builtin(spec: str) -> bool:
    return bool(_NAME.match(spec.strip()))


def builtin_names() -> list[str]:
    """Every Table 1 name (the bare names mean the first size)."""
    return [f"paper-{k}:{t}x{r}" for k in sorted(LAYOUTS) for t, r in TABLE1_SIZES]


def builtin_seed(layout: int, targets: int, robots: int) -> int:
    """Fixed seed per built-in; different sizes scatter their robots independently."""
    return 1_000_000 * layout + 1_000 * robots + targets


def load_builtin(spec: str):
    """``paper-K[:TxR]`` -> validated Scenario."""
    from reformation.coordinator.scenarios.parse import build_checked

    source = spec.strip()
    match = _NAME.match(source)
    if not match:
        raise ScenarioError(source, "scenario", "not a built-in: use paper-1, paper-2 or paper-3, optionally :TxR")
    layout = int(match.group(1))
    if layout not in LAYOUTS:
        raise ScenarioError(source, "scenario", f"no layout {layout}: built-ins are paper-1, paper-2, paper-3")
    n_targets, n_robots = (int(match.group(2)), int(match.group(3))) if match.group(2) else DEFAULT_SIZE
    if n_targets < 1:
        raise ScenarioError(source, "targets", "need at least one target")
    if n_robots < n_targets:
        raise ScenarioError(source, "robots", f"{n_robots} robots for {n_targets} targets: "
                            "need at least as many robots as targets (TxR: T targets, R robots)")
    obstacles = np.array(LAYOUTS[layout], dtype=float)
    grid = expanded_grid(SIZE_M, RESOLUTION_M, ROBOT_RADIUS_M, obstacles, None)
    allowed = largest_free_region(grid.blocked)
    if n_robots > int(allowed.sum()) // 2:
        raise ScenarioError(source, "robots", f"{n_robots} robots do not fit on this map")
    rng = np.random.default_rng(builtin_seed(layout, n_targets, n_robots))
    try:
        robots = generators.normal_points(rng, n_robots, ROBOT_MEAN_M, ROBOT_STD_M, SIZE_M, grid,
                                          allowed, ROBOT_RADIUS_M)
        targets = generators.lattice_points(n_targets, TARGET_REGION_M, SIZE_M, grid, allowed,
                                            ROBOT_RADIUS_M)
    except generators.PlacementFailed as exc:
        raise ScenarioError(source, "scenario",
                            f"cannot place {n_robots} robots / {n_targets} targets: {exc}") from None
    name = f"paper-{layout}:{n_targets}x{n_robots}"
    return build_checked(source, name, SIZE_M, RESOLUTION_M, ROBOT_RADIUS_M,
                         obstacles, None, grid, robots, targets, "robots", "targets")
