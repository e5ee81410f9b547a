"""PURE TSWAP decision rules shared by both execution modes (the coordinator's ``Traffic`` and each robot's
``Negotiator``): so far, when two robots on their way are better off trading goals."""

from __future__ import annotations

import math


def better_traded(now: tuple[float, float], then: tuple[float, float]) -> bool:
    """Whether two robots should trade goals: their distances to their goals ``now`` and after the trade
    ``then`` (any unit). True when the trade lowers their total, or keeps it and lowers the longer one (the
    one ahead in a queue takes the deeper goal and goes on, instead of stopping short and being swapped at
    its goal). Every such trade lowers (total, longest) of the pair, so these trades alone cannot go round
    in circles."""
    if not all(math.isfinite(x) for x in (*now, *then)):
        return False
    total_now, total_then = now[0] + now[1], then[0] + then[1]
    return total_then < total_now - 1e-6 or (abs(total_then - total_now) <= 1e-6 and max(then) < max(now) - 1e-6)
