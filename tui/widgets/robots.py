"""The robot table: one row per robot, sortable; the cursor row is highlighted on the map.

An update touches only the cells that changed in the rows on screen (and a
few beyond); rows out of view are brought up to date when scrolled into view,
since every cell update makes the table render its visible rows again.
"""

from __future__ import annotations

from rich.text import Text
from textual.widgets import DataTable

from reformation.protocol.kinds import RobotMode
from reformation.tui.messages import RobotSelected
from reformation.tui.model import Model, RobotView
from reformation.tui.widgets.map import MODE_COLOURS

COLUMNS = (("robot", "id"), ("mode", "mode"), ("target", "tgt"), ("progress", "progress"),
           ("done", "done m"), ("left", "left m"), ("yields", "yields"), ("backs", "back"), ("heard", "heard"))
SORTS = ("robot", "mode", "progress", "left", "yields", "backs", "heard")
BAR = 8
_MODE_ORDER = {m: i for i, m in enumerate(
    (RobotMode.LOST, RobotMode.YIELDING, RobotMode.WAITING, RobotMode.MOVING, RobotMode.READY,
     RobotMode.STARTING, RobotMode.IDLE, RobotMode.ARRIVED))}


def progress_bar(fraction: float, colour: str) -> Text:
    """``███████░░░  70%`` in the robot's mode colour."""
    fraction = min(1.0, max(0.0, fraction))
    full = int(round(fraction * BAR))
    text = Text()
    text.append("█" * full, style=colour)
    text.append("░" * (BAR - full), style="#3a3f4b")
    text.append(f" {fraction * 100:3.0f}%")
    return text


class RobotTable(DataTable):
    """Robots with mode, target, progress, distances, yields, step-backs and seconds since last heard."""

    DEFAULT_CSS = """
    RobotTable { border: round $primary-darken-2; height: 1fr; }
    RobotTable:focus { border: round $accent; }
    """

    def __init__(self, **kw):
        super().__init__(cursor_type="row", zebra_stripes=True, **kw)
        self.sort_by = "robot"
        self.sort_reverse = False
        self._order: list[int] = []
        self._cells: dict[int, tuple] = {}      # robot -> what its row shows (row key)
        self._latest: dict[int, tuple] = {}     # robot -> what it should show (row key, cell inputs)
        self._title = "robots"
        self.border_title = self._title

    def on_mount(self) -> None:
        for key, label in COLUMNS:
            self.add_column(label, key=key)

    def cycle_sort(self) -> None:
        """Next sort key (s); the same column twice flips the order."""
        self.sort_by = SORTS[(SORTS.index(self.sort_by) + 1) % len(SORTS)] if self.sort_by in SORTS else "robot"
        self.sort_reverse = False
        self._order = []

    def on_data_table_header_selected(self, event: DataTable.HeaderSelected) -> None:
        key = event.column_key.value
        if key == self.sort_by:
            self.sort_reverse = not self.sort_reverse
        else:
            self.sort_by, self.sort_reverse = key, False
        self._order = []
        event.stop()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key is not None and event.row_key.value is not None:
            self.post_message(RobotSelected(int(event.row_key.value)))

    def _sort_key(self, r: RobotView, model: Model, now_ns: int):
        k = self.sort_by
        if k == "mode":
            return (_MODE_ORDER.get(r.mode, 99), r.robot)
        if k in ("progress", "left", "yields", "backs", "done"):
            value = {"progress": r.progress, "left": r.distance_left, "yields": r.yields, "backs": r.step_backs,
                     "done": r.distance_done}[k]
            return (value, r.robot)
        if k == "heard":
            age = model.age_s(r.robot, now_ns)
            return (age if age is not None else float("inf"), r.robot)
        if k == "target":
            return (r.target if r.target is not None else 1 << 30, r.robot)
        return (r.robot,)

    def update_from(self, model: Model, now_ns: int) -> None:
        """Bring rows up to date; only changed cells of rows in view are touched unless the order changed."""
        robots = sorted(model.robots.values(), key=lambda r: self._sort_key(r, model, now_ns),
                        reverse=self.sort_reverse)
        order = [r.robot for r in robots]
        self._latest = latest = {r.robot: self._row_input(r, model, now_ns) for r in robots}
        arrow = "▼" if self.sort_reverse else "▲"
        title = f"robots ({len(order)}) · sorted by {self.sort_by} {arrow} · s: sort"
        if title != self._title:              # setting a border title repaints the whole table
            self._title = self.border_title = title
        if order != self._order:
            selected = self._selected_robot()
            if len(order) == len(self._order) and set(order) == set(self._order):
                # the same robots in a new order: move the rows, then update the cells in view
                position = {robot: i for i, robot in enumerate(order)}
                self.sort("robot", key=lambda cell: position[int(cell.plain)])
                self._order = order
                self._catch_up()
            else:
                self.clear()
                for robot in order:
                    self.add_row(*_cells(latest[robot]), key=str(robot))
                self._order = order
                self._cells = {robot: latest[robot][0] for robot in order}
            if selected in order and self.cursor_row != order.index(selected):
                self.move_cursor(row=order.index(selected), animate=False)
            return
        self._catch_up()

    def _rows_in_view(self) -> range:
        """Indices of the rows on screen, with a margin of a few rows either side."""
        first = int(self.scroll_y)
        return range(max(0, first - 2), min(len(self._order), first + self.size.height + 2))

    def _catch_up(self) -> None:
        """Update the cells of rows in view whose content differs from what they show."""
        order, latest, shown = self._order, self._latest, self._cells
        for i in self._rows_in_view():
            robot = order[i]
            new = latest.get(robot)
            if new is None:
                continue
            key, _ = new
            old = shown.get(robot)
            if old == key:
                continue
            cells = _cells(new)
            for c, (column, _) in enumerate(COLUMNS):
                if old is None or old[c] != key[c]:
                    self.update_cell(str(robot), column, cells[c])
            shown[robot] = key

    def watch_scroll_y(self, old_value: float, new_value: float) -> None:
        super().watch_scroll_y(old_value, new_value)
        if self._order:
            self._catch_up()

    def on_resize(self) -> None:
        if self._order:
            self._catch_up()

    def show_robot(self, robot: int) -> None:
        """Move the cursor to ``robot``'s row (a pick on the map)."""
        if robot in self._order:
            self.move_cursor(row=self._order.index(robot), animate=False)

    def _selected_robot(self) -> int | None:
        if not self._order or self.row_count == 0:
            return None
        row = self.cursor_row
        return self._order[row] if 0 <= row < len(self._order) else None

    @staticmethod
    def _row_input(r: RobotView, model: Model, now_ns: int) -> tuple[tuple, tuple]:
        """What ``r``'s row shows: a key to compare (plain values) and what its cells are drawn from."""
        colour = MODE_COLOURS.get(r.mode, "#d0d0d0")
        age = model.age_s(r.robot, now_ns)
        heard = "-" if age is None else f"{age:.1f}"
        target = "-" if r.target is None else str(r.target)
        progress = r.progress
        fraction = min(1.0, max(0.0, progress))
        bar = (int(round(progress * 100)), int(round(fraction * BAR)))      # the figure and the filled blocks
        key = (r.robot, r.mode.value, target, bar, f"{r.distance_done:.1f}", f"{r.distance_left:.1f}",
               r.yields, r.step_backs, heard)
        return key, (colour, progress)


def _cells(row_input: tuple[tuple, tuple]) -> list[Text]:
    """The cells of one row, from :meth:`RobotTable._row_input`."""
    key, (colour, progress) = row_input
    robot, mode, target, _, done, left, yields, backs, heard = key
    return [Text(str(robot), style="bold", justify="right"), Text(mode, style=colour),
            Text(target, justify="right"), progress_bar(progress, colour),
            Text(done, justify="right"), Text(left, justify="right"),
            Text(str(yields), justify="right"), Text(str(backs), justify="right"), Text(heard, justify="right")]
