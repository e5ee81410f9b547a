"""The dashboard app, built by :func:`make_app` from a source (live bus, recording or a test fake).

Data flow: the source queues messages and posts one coalesced ``DataPending``;
its handler applies every queued message to the model at once. A frame timer
(<= 20 fps) redraws only views whose inputs changed, and the map repaints only
the rows that differ. The robot table, the costliest view (Textual's DataTable
renders every visible cell again on any change), is refreshed once a second.
"""

from __future__ import annotations

import time

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.widgets import DataTable, Footer, Input

from reformation.tui.messages import DataPending, RobotSelected, SeekRequested
from reformation.tui.model import Model
from reformation.tui.sources import Source
from reformation.tui.widgets.events import EventLog
from reformation.tui.widgets.map import MapView
from reformation.tui.widgets.robots import RobotTable
from reformation.tui.widgets.status import HeaderBar, Timeline

MAX_FPS = 20.0
TABLE_PERIOD_S = 1.0        # wall seconds between robot table refreshes (about 25 ms each here)
REPLAY_ACTIONS = {"toggle_play", "faster", "slower", "seek", "next_event", "prev_event"}


class Dashboard(App):
    """Map, robot table, event log, header and (for replays) a timeline."""

    TITLE = "reform"
    ENABLE_COMMAND_PALETTE = False
    CSS = """
    Screen { layout: vertical; }
    #bottom { height: 1fr; min-height: 8; }
    RobotTable { width: 75; }
    EventLog { width: 1fr; }
    """
    BINDINGS = [
        Binding("q", "quit", "quit"),
        Binding("space", "toggle_play", "play"),
        Binding("greater_than_sign,full_stop", "faster", "faster", key_display=">"),
        Binding("less_than_sign,comma", "slower", "slower", key_display="<"),
        Binding("right_square_bracket", "seek(1)", "seek+", key_display="]"),
        Binding("left_square_bracket", "seek(-1)", "seek-", key_display="["),
        Binding("n", "next_event", "next"),
        Binding("p", "prev_event", "prev"),
        Binding("plus,equals_sign", "zoom(1)", "zoom+", key_display="+"),
        Binding("minus", "zoom(-1)", "zoom-", key_display="-"),
        Binding("0", "reset_view", "fit"),
        Binding("c", "center", "centre", show=False),
        Binding("left,h", "pan(-1, 0)", "pan", key_display="hjkl"),
        Binding("right,l", "pan(1, 0)", "pan", show=False),
        Binding("up,k", "pan(0, 1)", "pan", show=False),
        Binding("down,j", "pan(0, -1)", "pan", show=False),
        Binding("s", "cycle_sort", "sort"),
        Binding("slash", "focus_filter", "filter", key_display="/"),
        Binding("t", "toggle_trails", "trails", show=False),
        Binding("escape", "clear_selection", "clear", show=False),
    ]

    def __init__(self, source: Source, *, fps: float = 10.0):
        super().__init__()
        self.source = source
        self.model = Model()
        self.fps = min(MAX_FPS, max(1.0, fps))
        self.selected: int | None = None
        self._drawn_version = -1
        self._table_at = 0.0
        self._table_version = -1
        self.frames = 0
        self.pumps = 0

    def compose(self) -> ComposeResult:
        yield HeaderBar(id="header")
        yield MapView(self.model, id="map")
        with Horizontal(id="bottom"):
            yield RobotTable(id="robots")
            yield EventLog(id="events")
        if self.source.replay:
            yield Timeline(self.source, id="timeline")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.title = f"reform · {self.source.title}"
        # Views held directly: the frame timer may fire once more while the screen is torn down.
        self._map = self.query_one(MapView)
        self._events = self.query_one(EventLog)
        self._header = self.query_one(HeaderBar)
        self._table = self.query_one(RobotTable)
        self._timeline = self.query_one(Timeline) if self.source.replay else None
        self._map.focus()
        self.source.start(self._notify)
        for text in self.source.notices():
            self.notify(text, title="recording", severity="warning", timeout=20)
        self.set_interval(1.0 / self.fps, self.frame)
        self.frame()

    def on_unmount(self) -> None:
        self.source.stop()

    # -- data in -------------------------------------------------------------
    def _notify(self) -> None:
        """Called by the source from any thread: one coalesced message, no work here."""
        self.post_message(DataPending())

    def on_data_pending(self, _message: DataPending) -> None:
        self.pumps += 1
        self.source.pump(self.model)

    # -- frames --------------------------------------------------------------
    def frame(self, force: bool = False) -> None:
        """Pump the source (replay time moves here) and redraw what changed."""
        source, model = self.source, self.model
        source.pump(model)
        now_ns = source.now_ns()
        changed = force or model.version != self._drawn_version
        if changed:
            self._drawn_version = model.version
            self._map.changed()
            self._events.update_from(model)
            self.frames += 1
        self._header.update_from(model, source, now_ns)
        wall = time.monotonic()
        table_due = wall - self._table_at >= TABLE_PERIOD_S
        if force or (table_due and (model.version != self._table_version or not source.replay)):
            self._table_at, self._table_version = wall, model.version
            self._table.update_from(model, now_ns)
        if self._timeline is not None:
            self._timeline.update_from()

    # -- selection -------------------------------------------------------------
    def on_robot_selected(self, message: RobotSelected) -> None:
        if message.from_map:
            self._select(message.robot)
            self._table.show_robot(message.robot)
        elif self._table.has_focus:
            self._select(message.robot)

    def on_descendant_focus(self, event) -> None:
        if isinstance(event.widget, DataTable):
            table = self._table
            robot = table._selected_robot()
            if robot is not None:
                self._select(robot)

    def _select(self, robot: int | None) -> None:
        self.selected = robot
        self._map.select(robot)

    def on_seek_requested(self, message: SeekRequested) -> None:
        self.source.seek_to(message.position_s)
        self.frame()

    # -- actions -----------------------------------------------------------------
    def check_action(self, action: str, parameters: tuple) -> bool | None:
        if action in REPLAY_ACTIONS and not self.source.replay:
            return False
        return True

    def _replay(self, fn) -> None:
        fn()
        self.frame()

    def action_toggle_play(self) -> None:
        self._replay(self.source.toggle)

    def action_faster(self) -> None:
        self._replay(self.source.faster)

    def action_slower(self) -> None:
        self._replay(self.source.slower)

    def action_seek(self, direction: int) -> None:
        self._replay(lambda: self.source.seek(direction * self.source.seek_step_s))

    def action_next_event(self) -> None:
        self._replay(self.source.next_event)

    def action_prev_event(self) -> None:
        self._replay(self.source.prev_event)

    def action_zoom(self, steps: int) -> None:
        self._map.zoom_by(steps)

    def action_center(self) -> None:
        """Centre the map on the selected robot."""
        if not self._map.center_on(self.selected):
            self.notify("select a robot in the table first", timeout=3)

    def action_reset_view(self) -> None:
        self._map.reset_view()

    def action_pan(self, dx: float, dy: float) -> None:
        self._map.pan(dx, dy)

    def action_cycle_sort(self) -> None:
        table = self._table
        table.cycle_sort()
        table.update_from(self.model, self.source.now_ns())

    def action_focus_filter(self) -> None:
        self.query_one("#event-filter", Input).focus()

    def action_toggle_trails(self) -> None:
        view = self._map
        view.show_trails = not view.show_trails
        view.changed()

    def action_clear_selection(self) -> None:
        self._select(None)
        if isinstance(self.focused, Input):
            self._map.focus()


def make_app(source: Source, *, fps: float = 10.0) -> Dashboard:
    """The dashboard over ``source``; the CLI and the tests build it the same way."""
    return Dashboard(source, fps=fps)
