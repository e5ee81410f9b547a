"""The map: obstacles, targets, planned paths, trails and numbered robots in half-block cells.

Each terminal cell shows two square "pixels" (upper half block, foreground =
top pixel, background = bottom pixel), so a 400 m x 100 m map at 118 columns
is about 3.4 m per pixel. Layers are rasterised with numpy; the static map is
cached per viewport. Robot numbers and target marks are drawn as text on top.

Each frame is compared with the last one row by row: only the rows whose
pixels or marks differ are rebuilt and repainted (a robot crossing a pixel
costs a row or two, not the whole map).
"""

from __future__ import annotations

import math

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual import events
from textual.geometry import Region
from textual.strip import Strip
from textual.widget import Widget

from reformation.protocol.kinds import RobotMode
from reformation.tui.messages import RobotSelected
from reformation.tui.model import Model
from reformation.tui.widgets.trails import TrailRaster

# Pixel palette (indices < 16).
OUTSIDE, FREE, OBSTACLE, PATH, TRAIL, SELECTED, SELECTED_TRAIL = range(7)
PALETTE = {
    OUTSIDE: "#0b0d10",
    FREE: "#1b2029",
    OBSTACLE: "#7c8491",
    PATH: "#2f4b6e",
    TRAIL: "#2f7a55",
    SELECTED: "#f4f4f4",
    SELECTED_TRAIL: "#b3f5c8",
}
MODE_COLOURS = {
    RobotMode.MOVING: "#3ddc84",
    RobotMode.YIELDING: "#ffd166",
    RobotMode.WAITING: "#ff8c42",
    RobotMode.ARRIVED: "#4cc9f0",
    RobotMode.IDLE: "#9aa5b1",
    RobotMode.LOST: "#ef476f",
    RobotMode.STARTING: "#d0d0d0",
    RobotMode.READY: "#d0d0d0",
}
TARGET_COLOUR = "#ffd60a"
LEGEND_MODES = (RobotMode.MOVING, RobotMode.YIELDING, RobotMode.WAITING, RobotMode.ARRIVED,
                RobotMode.IDLE, RobotMode.LOST)
ZOOM_STEP = 1.5
MAX_ZOOM = 64.0


_TARGET_STYLE = Style(color=TARGET_COLOUR, bgcolor=PALETTE[FREE], bold=True)
_SELECTED_STYLE = Style(color="#000000", bgcolor="#ffffff", bold=True, underline=True)
_DOT_STYLES: dict[str, Style] = {}


def _dot_style(colour: str) -> Style:
    """A robot's cell in its mode colour (one Style per colour, built once)."""
    style = _DOT_STYLES.get(colour)
    if style is None:
        style = _DOT_STYLES[colour] = Style(color="#000000", bgcolor=colour, bold=True)
    return style


def legend_markup() -> str:
    """Mode colours as Textual markup, for the map's border."""
    return " ".join(f"[{MODE_COLOURS[m]}]■[/] {m.value}" for m in LEGEND_MODES) + f" [{TARGET_COLOUR}]+[/] target"


class Viewport:
    """World (metres, y up) to pixel (column, row from the top) mapping for one frame."""

    def __init__(self, extent: tuple[float, float, float, float], cols: int, px_rows: int,
                 zoom: float, center: tuple[float, float] | None):
        x0, y0, x1, y1 = extent
        w, h = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)
        self.fit_scale = max(w / cols, h / px_rows)          # metres per pixel, whole map visible
        self.scale = self.fit_scale / zoom
        cx, cy = center if center is not None else ((x0 + x1) / 2, (y0 + y1) / 2)
        self.cx, self.cy = cx, cy
        self.left = cx - cols * self.scale / 2
        self.top = cy + px_rows * self.scale / 2
        self.cols, self.px_rows = cols, px_rows

    def key(self) -> tuple:
        return (self.cols, self.px_rows, round(self.scale, 9), round(self.left, 6), round(self.top, 6))

    def px(self, x):
        return np.floor((np.asarray(x, dtype=float) - self.left) / self.scale).astype(np.int64)

    def py(self, y):
        return np.floor((self.top - np.asarray(y, dtype=float)) / self.scale).astype(np.int64)

    def col(self, x: float) -> int:
        """:meth:`px` of one coordinate (the same arithmetic, without numpy's per-call cost)."""
        return math.floor((float(x) - self.left) / self.scale)

    def row(self, y: float) -> int:
        """:meth:`py` of one coordinate."""
        return math.floor((self.top - float(y)) / self.scale)

    def fill_rect(self, pix: np.ndarray, x0: float, y0: float, x1: float, y1: float, value: int) -> None:
        """Every pixel that overlaps the rectangle (at least one pixel, however small)."""
        c0 = int(math.floor((min(x0, x1) - self.left) / self.scale))
        c1 = int(math.ceil((max(x0, x1) - self.left) / self.scale))
        r0 = int(math.floor((self.top - max(y0, y1)) / self.scale))
        r1 = int(math.ceil((self.top - min(y0, y1)) / self.scale))
        c1, r1 = max(c1, c0 + 1), max(r1, r0 + 1)
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, self.cols), min(r1, self.px_rows)
        if c0 < c1 and r0 < r1:
            pix[r0:r1, c0:c1] = value

    def polyline(self, pix: np.ndarray, points, value: int) -> None:
        self.polylines(pix, [points], value)

    def polylines(self, pix: np.ndarray, paths, value: int) -> None:
        """Rasterise many polylines at once (vectorised: about two samples per pixel of length)."""
        starts, ends = [], []
        for p in paths:
            pts = np.asarray(p, dtype=float).reshape(-1, 2)
            if len(pts) == 1:
                pts = np.vstack([pts, pts])
            starts.append(pts[:-1])
            ends.append(pts[1:])
        if not starts:
            return
        a, b = np.concatenate(starts), np.concatenate(ends)
        if len(a) == 0:
            return
        _, c, r = self.samples(a, b)
        ok = (c >= 0) & (c < self.cols) & (r >= 0) & (r < self.px_rows)
        pix[r[ok], c[ok]] = value

    def samples(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points along each segment a[i] -> b[i], about two per pixel of length: each segment's first sample
        index, and the samples' pixel columns and rows (may lie outside the view)."""
        n = np.ceil(np.hypot(*(b - a).T) / self.scale * 2).astype(np.int64) + 1
        n = np.minimum(n, 4 * (self.cols + self.px_rows))
        seg = np.repeat(np.arange(len(a)), n)
        offsets = np.concatenate([[0], np.cumsum(n)[:-1]])
        f = (np.arange(seg.size) - offsets[seg]) / np.maximum(n - 1, 1)[seg]
        xs = a[seg, 0] + f * (b[seg, 0] - a[seg, 0])
        ys = a[seg, 1] + f * (b[seg, 1] - a[seg, 1])
        return offsets, self.px(xs), self.py(ys)


class MapView(Widget, can_focus=True):
    """The map of the run; zoom with +/-, pan with arrows or hjkl, fit with 0."""

    DEFAULT_CSS = """
    MapView { border: round $primary-darken-2; height: 1fr; min-height: 8; }
    MapView:focus { border: round $accent; }
    """

    def __init__(self, model: Model, **kw):
        super().__init__(**kw)
        self.model = model
        self.zoom = 1.0
        self.center: tuple[float, float] | None = None
        self.selected: int | None = None
        self.show_trails = True
        self._strips: list[Strip] = []
        self._rows: list[tuple] | None = None       # per row: (pixel codes, marks) as last drawn
        self._drawn: tuple | None = None
        self._static_key: tuple | None = None
        self._static: np.ndarray | None = None
        self._paths_key: tuple | None = None
        self._paths: np.ndarray | None = None
        self._trails = TrailRaster()
        self._styles: dict[tuple[int, int], Style] = {}
        self._width = 0
        self.frames = 0
        self.border_subtitle = legend_markup()

    # -- controls ----------------------------------------------------------
    def changed(self) -> None:
        """The model or the view moved on: draw now, repaint only the rows that differ."""
        if not self.is_mounted or not self.size.width or not self.size.height:
            self._drawn = None
            self.refresh()
            return
        dirty = self._redraw()
        if dirty is None:
            self.refresh()
        elif dirty:
            width = self.size.width
            self.refresh(*(Region(0, y, width, 1) for y in dirty))

    def zoom_by(self, steps: int) -> None:
        self.zoom = min(MAX_ZOOM, max(1.0, self.zoom * ZOOM_STEP ** steps))
        if self.zoom == 1.0:
            self.center = None
        self.changed()

    def pan(self, dx: float, dy: float) -> None:
        """Move the view by a fraction of its width/height (dy > 0 is north)."""
        extent = self.extent()
        if extent is None:
            return
        vp = self._viewport(extent)
        x0, y0, x1, y1 = extent
        cx = min(max(vp.cx + dx * vp.cols * vp.scale / 4, x0), x1)
        cy = min(max(vp.cy + dy * vp.px_rows * vp.scale / 4, y0), y1)
        self.center = (cx, cy)
        self.changed()

    def center_on(self, robot: int | None) -> bool:
        """Centre the view on a robot (zooming in once if at full view); False if unknown."""
        r = self.model.robots.get(robot) if robot is not None else None
        if r is None or not r.known:
            return False
        if self.zoom == 1.0:
            self.zoom = ZOOM_STEP ** 2
        self.center = (r.x, r.y)
        self.changed()
        return True

    def reset_view(self) -> None:
        self.zoom, self.center = 1.0, None
        self.changed()

    def select(self, robot: int | None) -> None:
        if robot != self.selected:
            self.selected = robot
            self.changed()

    def robot_at(self, col: int, row: int, reach: int = 2) -> int | None:
        """The robot drawn nearest to a content cell (within ``reach`` cells), for mouse picks."""
        extent = self.extent()
        if extent is None:
            return None
        vp = self._viewport(extent)
        best, best_d = None, None
        for r in self.model.robots.values():
            if not r.known:
                continue
            dc = vp.col(r.x) - col
            dr = vp.row(r.y) // 2 - row
            d = dc * dc + 4 * dr * dr
            if abs(dc) <= reach and abs(dr) <= reach // 2 + 1 and (best_d is None or d < best_d):
                best, best_d = r.robot, d
        return best

    def on_click(self, event: events.Click) -> None:
        offset = event.get_content_offset(self)
        if offset is None:
            return
        robot = self.robot_at(offset.x, offset.y)
        if robot is not None:
            self.post_message(RobotSelected(robot, from_map=True))

    # -- drawing -----------------------------------------------------------
    def extent(self) -> tuple[float, float, float, float] | None:
        """The world rectangle to fit: the map, or the bounding box of what is known."""
        m = self.model
        if m.size is not None:
            return (0.0, 0.0, m.size[0], m.size[1])
        pts = [(r.x, r.y) for r in m.robots.values() if r.known] + list(m.targets)
        if not pts:
            return None
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        pad = max(2.0, 0.05 * max(max(xs) - min(xs), max(ys) - min(ys)))
        return (min(xs) - pad, min(ys) - pad, max(xs) + pad, max(ys) + pad)

    def _viewport(self, extent) -> Viewport:
        w, h = max(1, self.size.width), max(1, self.size.height)
        return Viewport(extent, w, 2 * h, self.zoom, self.center)

    def _frame_key(self) -> tuple:
        return (self.model.version, self.size.width, self.size.height, self.zoom, self.center, self.selected,
                self.show_trails)

    def render_line(self, y: int) -> Strip:
        # Draw here only for a first paint or a new size: the model is drawn once per frame, by changed()
        if self._drawn is None or self._drawn[1:] != self._frame_key()[1:]:
            dirty = self._redraw()
            if dirty:
                self.refresh(*(Region(0, row, self.size.width, 1) for row in dirty))
        if y < len(self._strips):
            return self._strips[y]
        return Strip.blank(self.size.width)

    def _redraw(self) -> list[int] | None:
        """Draw the current frame into the row strips; the rows that changed (None: all of them)."""
        key = self._frame_key()
        if key == self._drawn:
            return []
        self._drawn = key
        self.frames += 1
        width, height = self.size.width, self.size.height
        drawn = self._draw()
        if drawn is None:
            self._strips = self._placeholder(width, height)
            self._rows = None
            return None
        codes, overlays = drawn
        old = self._rows if self._rows is not None and len(self._rows) == height and \
            len(self._strips) == height and self._width == width else None
        rows, strips, dirty = [], self._strips if old is not None else [None] * height, []
        for y in range(height):
            overlay = overlays.get(y, {})
            row = (codes[y].tobytes(), overlay)
            rows.append(row)
            if old is None or old[y] != row:
                strips[y] = self._row(codes[y], overlay)
                dirty.append(y)
        self._rows, self._strips, self._width = rows, strips, width
        return None if old is None else dirty

    def _style(self, top: int, bottom: int) -> Style:
        s = self._styles.get((top, bottom))
        if s is None:
            # a cell of one colour is a space on that background; two colours are an upper half block
            s = self._styles[(top, bottom)] = Style(bgcolor=PALETTE[bottom]) if top == bottom else \
                Style(color=PALETTE[top], bgcolor=PALETTE[bottom])
        return s

    def _static_layer(self, vp: Viewport) -> np.ndarray:
        m = self.model
        key = vp.key() + (m.map_version,)
        if key != self._static_key:
            pix = np.full((vp.px_rows, vp.cols), OUTSIDE, dtype=np.uint8)
            if m.size is not None:
                vp.fill_rect(pix, 0.0, 0.0, m.size[0], m.size[1], FREE)
                if m.blocked is not None:
                    self._blocked(pix, vp, m.blocked, m.resolution)
                for x0, y0, x1, y1 in m.obstacles:
                    vp.fill_rect(pix, x0, y0, x1, y1, OBSTACLE)
            else:
                pix[:] = FREE
            self._static, self._static_key = pix, key
        return self._static

    def _paths_layer(self, vp: Viewport) -> np.ndarray:
        """Static map plus planned paths (the selected one bright), cached until a plan changes."""
        m = self.model
        key = vp.key() + (m.map_version, m.paths_version, self.selected)
        if key != self._paths_key:
            pix = self._static_layer(vp).copy()
            others = [r.path for r in m.robots.values()
                      if len(r.path) > 1 and r.mode is not RobotMode.LOST and r.robot != self.selected]
            vp.polylines(pix, others, PATH)
            sel = m.robots.get(self.selected) if self.selected is not None else None
            if sel is not None and len(sel.path) > 1:
                vp.polyline(pix, sel.path, SELECTED)
            self._paths, self._paths_key = pix, key
        return self._paths

    @staticmethod
    def _blocked(pix: np.ndarray, vp: Viewport, blocked: np.ndarray, res: float) -> None:
        """Sample a blocked grid at 3 x 3 points per pixel (thin walls stay visible)."""
        ny, nx = blocked.shape
        hit = np.zeros(pix.shape, dtype=bool)
        cols = np.arange(vp.cols)
        rows = np.arange(vp.px_rows)
        for f in (0.17, 0.5, 0.83):
            xs = vp.left + (cols + f) * vp.scale
            ix = np.floor(xs / res).astype(np.int64)
            for g in (0.17, 0.5, 0.83):
                ys = vp.top - (rows + g) * vp.scale
                iy = np.floor(ys / res).astype(np.int64)
                okx, oky = (ix >= 0) & (ix < nx), (iy >= 0) & (iy < ny)
                sub = np.zeros(pix.shape, dtype=bool)
                sub[np.ix_(oky, okx)] = blocked[np.ix_(iy[oky], ix[okx])]
                hit |= sub
        pix[hit] = OBSTACLE

    def _draw(self) -> tuple[np.ndarray, dict] | None:
        """Pixel codes (top * 16 + bottom, one row per terminal row) and text marks; None: no map yet."""
        width, height = self.size.width, self.size.height
        extent = self.extent()
        if extent is None or width < 2 or height < 1:
            return None
        m = self.model
        vp = self._viewport(extent)
        pix = self._paths_layer(vp).copy()
        robots = sorted(m.robots.values(), key=lambda r: (r.robot == self.selected, r.robot))
        if self.show_trails:
            # every trail, the selected one too: its own colour is drawn over it just below
            pix[self._trails.mask(vp, m)] = TRAIL
            sel = m.robots.get(self.selected) if self.selected is not None else None
            if sel is not None and len(sel.trail) > 1:
                vp.polyline(pix, list(sel.trail), SELECTED_TRAIL)
        self._update_title(vp)
        overlays = self._overlays(vp, robots)
        top, bottom = pix[0::2], pix[1::2]
        if bottom.shape[0] < top.shape[0]:
            bottom = np.vstack([bottom, np.full((1, width), OUTSIDE, dtype=np.uint8)])
        return top.astype(np.int32) * 16 + bottom, overlays

    def _overlays(self, vp: Viewport, robots) -> dict[int, dict[int, tuple[str, Style]]]:
        """Target marks, then robot numbers (selected last, so on top): row -> col -> (char, style)."""
        out: dict[int, dict[int, tuple[str, Style]]] = {}
        m = self.model
        target_style = _TARGET_STYLE
        for x, y in m.targets:
            c, r = vp.col(x), vp.row(y) // 2
            if 0 <= c < vp.cols and 0 <= r < vp.px_rows // 2:
                out.setdefault(r, {})[c] = ("+", target_style)
        # Robots: a coloured cell at the exact position; the number beside it where there is room
        # (selected first, so its label always shows), nothing more where robots crowd together.
        # A cell (row, col) is the number row * stride + col + 1 (col -1 and cols stay distinct).
        cols, rows = vp.cols, vp.px_rows // 2
        stride = cols + 2
        placed: set[int] = set()      # cells taken by a dot or a number
        text: set[int] = set()        # cells taken by a number
        cells: list[tuple[int, int, Style, str]] = []
        labels: list[tuple[int, int, str, Style]] = []
        order = sorted((r for r in robots if r.known), key=lambda r: (r.robot != self.selected, r.robot))
        for rob in order:
            c, r = vp.col(rob.x), vp.row(rob.y) // 2
            if not (0 <= r < rows and 0 <= c < cols):
                continue
            if rob.robot == self.selected:
                style = _SELECTED_STYLE
            else:
                style = _dot_style(MODE_COLOURS.get(rob.mode, "#d0d0d0"))
            cells.append((r, c, style, str(rob.robot)))
            placed.add(r * stride + c + 1)
        for r, c, style, label in cells:
            n = len(label)
            own = r * stride + c + 1
            for dc, dr in ((0, 0), (1, 0), (-n, 0), (0, -1), (0, 1)):
                rr, c0 = r + dr, c + dc
                if c0 < 0 or c0 + n > cols or not 0 <= rr < rows:
                    continue
                first = rr * stride + c0 + 1
                # a free span (its own dot aside), with a gap to any other number so two never run together
                if first - 1 in text or first + n in text:
                    continue
                span = range(first, first + n)
                if any(cell in placed for cell in span if cell != own):
                    continue
                placed.update(span)
                text.update(span)
                labels.append((rr, c0, label, style))
                break
        for r, c, style, _ in cells:
            out.setdefault(r, {})[c] = (" ", style)
        for r, c, label, style in labels:
            for k, ch in enumerate(label):
                out.setdefault(r, {})[c + k] = (ch, style)
        return out

    def _row(self, codes: np.ndarray, overlay: dict[int, tuple[str, Style]]) -> Strip:
        n = len(codes)
        cuts = set((np.flatnonzero(np.diff(codes)) + 1).tolist())
        for c in overlay:
            cuts.add(c)
            cuts.add(c + 1)
        bounds = [0] + sorted(b for b in cuts if 0 < b < n) + [n]
        segs = []
        for a, b in zip(bounds, bounds[1:]):
            if a in overlay and b == a + 1:
                ch, style = overlay[a]
                segs.append(Segment(ch, style))
                continue
            code = int(codes[a])
            top, bottom = code >> 4, code & 15
            if top == bottom:
                segs.append(Segment(" " * (b - a), self._style(bottom, bottom)))
            else:
                segs.append(Segment("▀" * (b - a), self._style(top, bottom)))
        return Strip(segs, n)

    def _placeholder(self, width: int, height: int) -> list[Strip]:
        text = "waiting for the run's setup (map, plan) ..."
        style = Style(color="#9aa5b1")
        strips = [Strip.blank(width) for _ in range(height)]
        if height:
            pad = max(0, (width - len(text)) // 2)
            strips[height // 2] = Strip([Segment(" " * pad), Segment(text[:width], style)]).adjust_cell_length(width)
        return strips

    def _update_title(self, vp: Viewport) -> None:
        m = self.model
        size = f"{m.size[0]:g} x {m.size[1]:g} m" if m.size else "map unknown"
        title = f"map {size} · {vp.scale:.2f} m/px"
        if self.zoom > 1.0:
            title += f" · zoom {self.zoom:.2g}x"
        if self.selected is not None:
            title += f" · robot {self.selected} highlighted"
        if title != self.border_title:
            self.border_title = title
