"""The header line (run, phase, time, arrivals, distance, rate) and the replay timeline."""

from __future__ import annotations

import bisect

from rich.text import Text
from textual import events
from textual.widget import Widget

from reformation.protocol.kinds import Phase, RightOfWayKind
from reformation.protocol.messages import (
    Arrival,
    DeadlockResolution,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RunSetup,
    Shutdown,
    StartCommand,
)
from reformation.tui.messages import SeekRequested
from reformation.tui.model import NOTABLE, EventKind, Model
from reformation.tui.widgets.events import KIND_COLOURS

STEP_BACK_COLOUR = KIND_COLOURS[EventKind.STEP_BACK]

PHASE_COLOURS = {
    Phase.DISCOVERING: "#9aa5b1",
    Phase.PLANNING: "#7aa2f7",
    Phase.DISPATCHING: "#7dcfff",
    Phase.EXECUTING: "#3ddc84",
    Phase.COMPLETE: "#4cc9f0",
    Phase.FAILED: "#ef476f",
}


def header_text(model: Model, source, now_ns: int, width: int = 120) -> Text:
    """``run demo │ executing │ t 23.4 s │ arrived 3/4 │ 123.4 m │ 44 msg/s │ ▶ x4``, fitted to ``width``."""
    parts: list[tuple[str, str]] = []
    phase = model.phase
    parts.append((phase.value if phase else "no status", f"bold {PHASE_COLOURS.get(phase, '#9aa5b1')}"))
    parts.append((f"t {model.t:.1f} s", "bold"))
    parts.append((f"arrived {model.arrived}/{model.total}", "bold"))
    parts.append((f"{model.total_distance:.1f} m travelled", ""))
    parts.append((f"{model.rate(now_ns):.0f} msg/s", ""))
    if model.step_backs:
        parts.append((f"{model.step_backs} step-back{'s' if model.step_backs != 1 else ''}", "#ff9e64"))
    if model.real_time_factor < 1.0:
        parts.append((f"pace x{model.real_time_factor:.2f}", "bold #ffd166"))
    if model.lost:
        parts.append((f"lost {','.join(map(str, sorted(model.lost)))}", "bold #ef476f"))
    if source.replay:
        parts.append((("▶ " if source.playing else "‖ ") + f"x{source.speed:g}", "bold #ffd166"))
    elif model.shutdown:
        parts.append(("run ended", "#ef476f"))
    rest = sum(len(p) + 3 for p, _ in parts)
    run = model.run or "?"
    room = max(8, width - rest - 6)
    if len(run) > room:                          # keep both ends of a long run id
        run = run[: room // 2 - 1] + "…" + run[-(room - room // 2):]
    t = Text()
    t.append(" run ", style="#9aa5b1")
    t.append(run, style="bold #7aa2f7")
    for text, style in parts:
        t.append(" │ ", style="#4a5060")
        t.append(text, style=style)
    return t


class HeaderBar(Widget):
    """One line of run figures, repainted (no layout pass) when its text changes."""

    DEFAULT_CSS = "HeaderBar { height: 1; background: $panel; }"

    def __init__(self, **kw):
        super().__init__(**kw)
        self._text = Text()

    def update_from(self, model: Model, source, now_ns: int) -> None:
        text = header_text(model, source, now_ns, self.size.width or 120)
        if text.plain != self._text.plain:
            self._text = text
            self.refresh()

    def render(self) -> Text:
        return self._text


def _mark_class(msg) -> tuple[int, str]:
    """Timeline mark priority and colour of a notable message."""
    if isinstance(msg, (Reassignment, DeadlockResolution)):
        return 4, "#ef476f"
    if isinstance(msg, RightOfWay):
        return 3, STEP_BACK_COLOUR if msg.event is RightOfWayKind.STEP_BACK else "#ffd166"
    if isinstance(msg, Arrival):
        return 2, "#4cc9f0"
    if isinstance(msg, (StartCommand, RunSetup, Shutdown)):
        return 1, "#bb9af7"
    if isinstance(msg, RobotPlan):
        return 1, "#7aa2f7"
    return 0, "#6b7394"


class Timeline(Widget):
    """Replay position over the whole recording, with event marks; click to seek."""

    DEFAULT_CSS = "Timeline { height: 2; background: $panel; padding: 0 1; }"

    def __init__(self, source, **kw):
        super().__init__(**kw)
        self.source = source
        self._marks = [(ns, *_mark_class(m)) for m, ns in source.items if isinstance(m, NOTABLE)]
        self._mark_times = [ns for ns, _, _ in self._marks]
        self._step_backs = any(colour == STEP_BACK_COLOUR for _, _, colour in self._marks)
        self._plain = None

    def _bar_width(self) -> int:
        return max(10, self.content_size.width)

    def state(self) -> tuple:
        s = self.source
        return (self._bar_width(), s.cursor_ns, s.playing, s.speed)

    def update_from(self) -> None:
        key = self.state()
        if key != self._plain:
            self._plain = key
            self.refresh()

    def render(self) -> Text:
        s = self.source
        width = self._bar_width()
        span = max(1, s.t1_ns - s.t0_ns)
        cells: list[tuple[int, str] | None] = [None] * width
        for ns, prio, colour in self._marks:
            c = min(width - 1, (ns - s.t0_ns) * width // span)
            if cells[c] is None or cells[c][0] < prio:
                cells[c] = (prio, colour)
        cur = min(width - 1, (s.cursor_ns - s.t0_ns) * width // span)
        bar = Text()
        for c in range(width):
            played = c <= cur
            if c == cur:
                bar.append("◆", style="bold #ffffff")
            elif cells[c] is not None:
                bar.append("┃" if cells[c][0] >= 2 else "│", style=cells[c][1] if played else f"{cells[c][1]} dim")
            else:
                bar.append("━" if played else "─", style="#7aa2f7" if played else "#3a3f4b")
        n = bisect.bisect_right(self._mark_times, s.cursor_ns)
        state = "▶ playing" if s.playing else ("■ end" if s.at_end else "‖ paused")
        info = Text()
        info.append(f"{state}  x{s.speed:g}  ", style="bold #ffd166")
        info.append(f"{s.position_s:6.1f} / {s.duration_s:.1f} s  ", style="bold")
        info.append(f"event {n}/{len(self._marks)}  ", style="#9aa5b1")
        if s.truncated:
            info.append("truncated recording  ", style="bold #ef476f")
        info.append("marks: ", style="#6b7394")
        info.append("┃yield ", style="#ffd166")
        if self._step_backs:            # negotiated runs only: the legend of other recordings stays as it was
            info.append("┃step back ", style=STEP_BACK_COLOUR)
        info.append("┃arrival ", style="#4cc9f0")
        info.append("┃fault/reassign ", style="#ef476f")
        info.append("│plan/start", style="#7aa2f7")
        bar.append("\n")
        bar.append_text(info)
        return bar

    def on_click(self, event: events.Click) -> None:
        width = self._bar_width()
        x = event.x - 1  # padding
        if 0 <= x < width and event.y == 0:
            self.post_message(SeekRequested(self.source.duration_s * x / max(1, width - 1)))
