"""PURE the robot's side of negotiated execution: cell tokens handed robot to robot, TSWAP's goal swaps
and rotations, and the paper's step back; no bus, no clock (``docs/execution.md``)."""

from reformation.agents.negotiation.negotiator import Negotiator
from reformation.agents.negotiation.world import World

__all__ = ["Negotiator", "World"]
