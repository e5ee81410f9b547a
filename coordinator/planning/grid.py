"""Kept until simulate and the traffic tests import ``protocol.map``: the grid lives there now."""

from reformation.protocol.map import Cell, Grid, build_grid  # noqa: F401
