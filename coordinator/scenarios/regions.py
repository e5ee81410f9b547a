"""Connected free regions of a grid, 4-connected (= 8-connected without corner cutting).

A numpy run-length labeller rather than ``scipy.ndimage.label``: importing
ndimage costs about 0.25 s, a sixth of the cold ``reform plan`` budget, and
the maps here have few runs per row. Large, fragmented maps (many runs) fall
back to ndimage, where its speed outweighs the import.
"""

from __future__ import annotations

import numpy as np

MAX_RUNS = 50_000


def _runs(free: np.ndarray):
    """Row-major runs of free cells: (row, start, stop) arrays, stop exclusive."""
    ny, nx = free.shape
    padded = np.zeros((ny, nx + 2), dtype=np.int8)
    padded[:, 1:-1] = free
    step = np.diff(padded, axis=1)                  # +1 at a run start, -1 one past its end
    rows, starts = np.nonzero(step == 1)
    _, stops = np.nonzero(step == -1)
    return rows, starts, stops


def _edges(rows, starts, stops, nx: int):
    """Pairs of runs in adjacent rows that share at least one column."""
    width = nx + 1
    key_start = rows * width + starts                # sorted: runs are row-major
    key_stop = rows * width + stops
    below = rows + 1
    lo = np.searchsorted(key_stop, below * width + starts, side="right")
    hi = np.searchsorted(key_start, below * width + stops, side="left")
    count = np.maximum(hi - lo, 0)
    a = np.repeat(np.arange(rows.size), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    b = np.repeat(lo, count) + offset
    return a, b


def _union_find(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    parent = list(range(n))

    def find(x: int) -> int:
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    for u, v in zip(a.tolist(), b.tolist()):
        ru, rv = find(u), find(v)
        if ru != rv:
            parent[max(ru, rv)] = min(ru, rv)
    return np.array([find(i) for i in range(n)], dtype=np.int64)


def label_free(blocked: np.ndarray) -> tuple[np.ndarray, int]:
    """Label free cells by 4-connected region: (labels[iy, ix] int, 0 = blocked; region count)."""
    free = ~np.asarray(blocked, dtype=bool)
    rows, starts, stops = _runs(free)
    if rows.size > MAX_RUNS:
        from scipy import ndimage

        labels, n = ndimage.label(free)
        return labels, int(n)
    a, b = _edges(rows, starts, stops, free.shape[1])
    roots = _union_find(rows.size, a, b)
    uniq, run_label = np.unique(roots, return_inverse=True)
    labels = np.zeros(free.size, dtype=np.int64)
    labels[free.ravel()] = np.repeat(run_label + 1, stops - starts)
    return labels.reshape(free.shape), int(uniq.size)


def largest_free_region(blocked: np.ndarray) -> np.ndarray:
    """Mask of the largest free region (the first one on ties)."""
    labels, n = label_free(blocked)
    if n == 0:
        return np.zeros(np.shape(blocked), dtype=bool)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))
