"""Every message the dashboard posts to itself, as dataclasses in one place.

``DataPending`` is the only one a bus thread posts; it carries no data (the
source queues the samples), so a newer one may replace a queued older one
without losing anything.
"""

from __future__ import annotations

from dataclasses import dataclass

from textual.message import Message


@dataclass
class DataPending(Message):
    """The source has samples waiting for :meth:`Source.pump` (posted from any thread)."""

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, DataPending)


@dataclass
class RobotSelected(Message):
    """The user picked a robot (robot table cursor or a click on the map); None clears the highlight."""

    robot: int | None
    from_map: bool = False


@dataclass
class SeekRequested(Message):
    """The user clicked the timeline at ``position_s`` recording seconds."""

    position_s: float
