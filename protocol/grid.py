"""Kept until service/simulate move to ``protocol.map``: the old name of the shared map module."""

from reformation.protocol.map import (  # noqa: F401
    ARRIVAL_TOLERANCE_M,
    decode_blocked,
    encode_blocked,
    grid_shape,
    polyline_length,
)
