"""The robot table: one row per robot, sortable; the cursor row is highlighted on the map."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import DataTable

from protocol.kinds import RobotMode
from tui.messages import RobotSelected
from tui.model import Model, RobotView
from tui.widgets.map import MODE_COLOURS

COLUMNS = (("robot", "id"), ("mode", "mode"), ("target", "tgt"), ("progress", "progress"),
           ("done", "done m"), ("left", "left m"), ("yields", "yields"), ("heard", "heard"))
SORTS = ("robot", "mode", "progress", "left", "yields", "heard")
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
    """Robots with mode, target, progress, distances, yields and seconds since last heard."""

    DEFAULT_CSS = """
    RobotTable { border: round $primary-darken-2; height: 1fr; }
    RobotTable:focus { border: round $accent; }
    """

    def __init__(self, **kw):
        super().__init__(cursor_type="row", zebra_stripes=True, **kw)
        self.sort_by = "robot"
        self.sort_reverse = False
        self._order: list[int] = []
        self._cells: dict[int, tuple] = {}
        self.border_title = "robots"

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
        if k in ("progress", "left", "yields", "done"):
            value = {"progress": r.progress, "left": r.distance_left, "yields": r.yields,
                     "done": r.distance_done}[k]
            return (value, r.robot)
        if k == "heard":
            age = model.age_s(r.robot, now_ns)
            return (age if age is not None else float("inf"), r.robot)
        if k == "target":
            return (r.target if r.target is not None else 1 << 30, r.robot)
        return (r.robot,)

    def update_from(self, model: Model, now_ns: int) -> None:
        """Bring rows up to date; only changed cells are touched unless the order changed."""
        robots = sorted(model.robots.values(), key=lambda r: self._sort_key(r, model, now_ns),
                        reverse=self.sort_reverse)
        order = [r.robot for r in robots]
        rows = {r.robot: self._row(r, model, now_ns) for r in robots}
        arrow = "▼" if self.sort_reverse else "▲"
        self.border_title = f"robots ({len(order)}) · sorted by {self.sort_by} {arrow} · s: sort"
        if order != self._order:
            selected = self._selected_robot()
            self.clear()
            for robot in order:
                self.add_row(*rows[robot][1], key=str(robot))
            self._order = order
            self._cells = {robot: rows[robot][0] for robot in order}
            if selected in order:
                self.move_cursor(row=order.index(selected), animate=False)
            return
        for robot in order:
            plain, cells = rows[robot]
            old = self._cells.get(robot)
            if old == plain:
                continue
            for i, (key, _) in enumerate(COLUMNS):
                if old is None or old[i] != plain[i]:
                    self.update_cell(str(robot), key, cells[i])
            self._cells[robot] = plain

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
    def _row(r: RobotView, model: Model, now_ns: int) -> tuple[tuple, list]:
        colour = MODE_COLOURS.get(r.mode, "#d0d0d0")
        age = model.age_s(r.robot, now_ns)
        heard = "-" if age is None else f"{age:.1f}"
        target = "-" if r.target is None else str(r.target)
        pct = int(round(r.progress * 100))
        plain = (r.robot, r.mode.value, target, pct, f"{r.distance_done:.1f}", f"{r.distance_left:.1f}",
                 r.yields, heard)
        cells = [Text(str(r.robot), style="bold", justify="right"), Text(r.mode.value, style=colour),
                 Text(target, justify="right"), progress_bar(r.progress, colour),
                 Text(plain[4], justify="right"), Text(plain[5], justify="right"),
                 Text(str(r.yields), justify="right"), Text(heard, justify="right")]
        return plain, cells
