"""PURE planning core: numpy/scipy (and optional numba) only; no I/O, no printing."""
