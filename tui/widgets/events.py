"""The event log: plans, acks, start, yields, step-backs, arrivals, dropouts, reassignments, deadlocks; filterable.

The filter is a list of words, all of which must match: a number matches
events naming that robot, any other word matches the kind or the text
(``yield``, ``arrival 7``, ``lost``).
"""

from __future__ import annotations

from rich.table import Table
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import Input, RichLog

from reformation.tui.model import Event, EventKind, Model

KIND_COLOURS = {
    EventKind.PLAN: "#7aa2f7",
    EventKind.ACK: "#6b7394",
    EventKind.START: "#7dcfff",
    EventKind.YIELD: "#ffd166",
    EventKind.RESUME: "#c0a060",
    EventKind.STEP_BACK: "#ff9e64",
    EventKind.ARRIVAL: "#4cc9f0",
    EventKind.DROPOUT: "#ef476f",
    EventKind.REASSIGN: "#ff7eb6",
    EventKind.DEADLOCK: "#ff5d5d",
    EventKind.PHASE: "#bb9af7",
    EventKind.PACE: "#ffd166",
    EventKind.SHUTDOWN: "#bb9af7",
}
MAX_LINES = 5000


def matches(event: Event, words: list[str]) -> bool:
    """True if every filter word matches (a number: a robot named; else kind or text)."""
    for w in words:
        if w.isdigit():
            if int(w) not in event.robots:
                return False
        elif w not in event.kind.value and w not in event.text.lower():
            return False
    return True


def event_line(event: Event) -> Table:
    """Time, kind and text in columns, so a long text wraps under itself."""
    grid = Table.grid(padding=(0, 1))
    grid.add_column(width=6, justify="right", style="#6b7394")
    grid.add_column(width=8, style=KIND_COLOURS.get(event.kind, ""))
    grid.add_column(ratio=1)
    grid.add_row(f"{event.t:.1f}s", event.kind.value, event.text)
    return grid


class EventLog(Vertical):
    """A filter box above a scrolling log of the model's events."""

    DEFAULT_CSS = """
    EventLog { border: round $primary-darken-2; height: 1fr; }
    EventLog:focus-within { border: round $accent; }
    EventLog > Input { height: 1; border: none; padding: 0 1; background: $boost; }
    EventLog > RichLog { height: 1fr; background: transparent; }
    """

    def __init__(self, **kw):
        super().__init__(**kw)
        self.words: list[str] = []
        self._epoch = None
        self._written = 0
        self._shown = 0
        self._model: Model | None = None
        self.border_title = "events"

    def compose(self) -> ComposeResult:
        yield Input(placeholder="/ filter: yield, arrival, lost, 7 ...", id="event-filter")
        yield RichLog(max_lines=MAX_LINES, wrap=True, min_width=20, auto_scroll=True, id="event-lines")

    def on_input_changed(self, event: Input.Changed) -> None:
        self.words = event.value.lower().split()
        self._epoch = None
        event.stop()
        if self._model is not None:
            self.update_from(self._model)

    def update_from(self, model: Model) -> None:
        """Write the events not shown yet (all again after a filter change or a rewind); cheap when none."""
        self._model = model
        if self._epoch == model.epoch and self._written == len(model.events):
            return
        log = self.query_one(RichLog)
        if self._epoch != model.epoch or self._written > len(model.events):
            log.clear()
            self._epoch, self._written, self._shown = model.epoch, 0, 0
        for e in model.events[self._written:]:
            if matches(e, self.words):
                log.write(event_line(e))
                self._shown += 1
        self._written = len(model.events)
        what = f"{self._shown} of {self._written}" if self.words else f"{self._written}"
        title = f"events ({what})"
        if title != self.border_title:      # setting a border title repaints the whole widget
            self.border_title = title
