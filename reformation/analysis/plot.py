"""Figures of a run: the map with planned paths and executed tracks; progress over time per robot.

Every figure colours a robot with :func:`robot_color`, so robot 3 is the same
colour on the map and in the progress plot. The map numbers each robot at its
start and each target (``T<n>``); planned paths are thin dashed lines, executed
tracks (its recorded states, corners put back in: :mod:`reformation.analysis.tracks`)
solid lines; legends stand outside the axes, so they cover nothing.

matplotlib is the optional extra ``reformation[plot]``; it is imported only
here, when a figure is asked for, with a clear message when it is missing.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reformation.protocol.errors import ReformError
from reformation.protocol.map import decode_blocked
from reformation.protocol.messages import RobotState, RunSetup

# matplotlib's tab20, dark shades first: 10 well-separated colours, then their light partners.
_TAB20 = ["#1f77b4", "#aec7e8", "#ff7f0e", "#ffbb78", "#2ca02c", "#98df8a", "#d62728", "#ff9896",
          "#9467bd", "#c5b0d5", "#8c564b", "#c49c94", "#e377c2", "#f7b6d2", "#7f7f7f", "#c7c7c7",
          "#bcbd22", "#dbdb8d", "#17becf", "#9edae5"]
PALETTE = _TAB20[0::2] + _TAB20[1::2]
TARGET_COLOR = "#b00000"
MAX_LABELS = 200          # robots or targets above this are not numbered (the numbers would be a blot)
MAX_LEGEND_ROBOTS = 20    # above this the legends name no robots one by one


def robot_color(robot: int) -> str:
    """The one colour of robot ``robot`` in every figure (20 colours, then they repeat)."""
    return PALETTE[int(robot) % len(PALETTE)]


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ReformError("--plot needs matplotlib: pip install 'reformation[plot]'") from None
    return plt


def blocked_from_rle(setup: RunSetup) -> np.ndarray | None:
    """The blocked grid [iy, ix] of a map given as run lengths (None for rectangle maps)."""
    return decode_blocked(list(setup.blocked_rle), tuple(setup.size), float(setup.resolution))


@dataclass(frozen=True)
class Line:
    """One robot's polyline on the map: its planned path or its executed track."""

    robot: int
    kind: str              # "planned" or "executed"
    xy: np.ndarray         # (K, 2) metres
    color: str


def map_lines(setup: RunSetup, tracks: dict | None = None) -> list[Line]:
    """Planned paths of the first plan, then executed tracks, each in its robot's colour."""
    out = []
    for pa in sorted(setup.assignment, key=lambda a: a.robot):
        pts = np.asarray(pa.path, dtype=float).reshape(-1, 2)
        if len(pts) >= 2:
            out.append(Line(pa.robot, "planned", pts, robot_color(pa.robot)))
    for robot, tr in sorted((tracks or {}).items()):
        xy = np.asarray(tr.xy, dtype=float).reshape(-1, 2)
        if len(xy):
            out.append(Line(robot, "executed", xy, robot_color(robot)))
    return out


def _legend_outside(ax, fig, **kw):
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7,
                     frameon=False, **kw)


def draw_map(setup: RunSetup, tracks: dict | None = None, title: str = ""):
    """The map figure (a matplotlib Figure): obstacles, numbered starts and targets, paths and tracks."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    w, h = float(setup.size[0]), float(setup.size[1])
    width = max(6.0, min(15.0, 4.5 * w / max(h, 1e-9)))
    fig, ax = plt.subplots(figsize=(width + 2.2, 5.0))
    blocked = blocked_from_rle(setup)
    if blocked is not None:
        ax.imshow(blocked, origin="lower", extent=(0, w, 0, h), cmap="Greys", vmin=0, vmax=1.5,
                  interpolation="nearest")
    for x0, y0, x1, y1 in setup.obstacles:
        ax.add_patch(Rectangle((min(x0, x1), min(y0, y1)), abs(x1 - x0), abs(y1 - y0),
                               facecolor="0.55", edgecolor="0.25", linewidth=0.6))
    lines = map_lines(setup, tracks)
    for ln in lines:
        if ln.kind == "planned":
            ax.plot(ln.xy[:, 0], ln.xy[:, 1], color=ln.color, linewidth=0.8, linestyle=(0, (4, 2)), alpha=0.9)
    for ln in lines:
        if ln.kind == "executed":
            ax.plot(ln.xy[:, 0], ln.xy[:, 1], color=ln.color, linewidth=1.6, solid_capstyle="round")
            ax.plot(ln.xy[-1, 0], ln.xy[-1, 1], "o", color=ln.color, markersize=3.5)
    label = len(setup.robots) <= MAX_LABELS
    for t, (x, y) in enumerate(setup.targets):
        ax.plot(x, y, "o", markerfacecolor="none", markeredgecolor=TARGET_COLOR, markersize=7, markeredgewidth=1.2)
        if len(setup.targets) <= MAX_LABELS:
            ax.annotate(f"T{t}", (x, y), xytext=(4, -9), textcoords="offset points", fontsize=6.5,
                        color=TARGET_COLOR)
    for r, (x, y) in enumerate(setup.robots):
        ax.plot(x, y, "+", color=robot_color(r), markersize=8, markeredgewidth=1.6)
        if label:
            ax.annotate(str(r), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7, fontweight="bold",
                        color=robot_color(r))
    handles = [
        Line2D([], [], marker="+", linestyle="none", color="0.2", markersize=8, markeredgewidth=1.6,
               label="robot start (number)"),
        Line2D([], [], marker="o", linestyle="none", markerfacecolor="none", markeredgecolor=TARGET_COLOR,
               markersize=7, label="target (T number)"),
        Line2D([], [], color="0.2", linewidth=0.8, linestyle=(0, (4, 2)), label="planned path"),
        Line2D([], [], color="0.2", linewidth=1.6, label="executed track"),
    ]
    robots = sorted({ln.robot for ln in lines} | set(range(len(setup.robots))))
    if len(robots) <= MAX_LEGEND_ROBOTS:
        handles += [Line2D([], [], color=robot_color(r), linewidth=3, label=f"robot {r}") for r in robots]
    _legend_outside(ax, fig, handles=handles)
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{setup.scenario_name}: {setup.method}, planned total {setup.total_length:.1f} m",
                 fontsize=10)
    fig.tight_layout()
    return fig


def plot_map(setup: RunSetup, out: str | Path, title: str = "", tracks: dict | None = None) -> Path:
    """Write :func:`draw_map` to ``out``."""
    plt = _pyplot()
    fig = draw_map(setup, tracks, title)
    try:
        fig.savefig(out, dpi=150, bbox_inches="tight")
    finally:
        plt.close(fig)
    return Path(out)


def remaining_along(path, xy) -> np.ndarray:
    """Metres from each point of ``xy`` (K, 2) to the end of polyline ``path``, along it from the nearest point on
    it."""
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        end = pts[-1] if len(pts) else np.zeros(2)
        return np.hypot(xy[:, 0] - end[0], xy[:, 1] - end[1])
    a, b = pts[:-1], pts[1:]
    d = b - a
    seg = np.hypot(d[:, 0], d[:, 1])
    after = np.concatenate([np.cumsum(seg[::-1])[::-1][1:], [0.0]])     # metres after each segment's end
    n2 = np.where(seg > 0, seg * seg, 1.0)
    u = np.clip(((xy[:, None, 0] - a[None, :, 0]) * d[None, :, 0]
                 + (xy[:, None, 1] - a[None, :, 1]) * d[None, :, 1]) / n2[None, :], 0.0, 1.0)
    px = a[None, :, 0] + u * d[None, :, 0]
    py = a[None, :, 1] + u * d[None, :, 1]
    off = np.hypot(px - xy[:, None, 0], py - xy[:, None, 1])
    k = np.argmin(off, axis=1)
    rows = np.arange(len(xy))
    return (1.0 - u[rows, k]) * seg[k] + after[k] + off[rows, k]


def progress_series(messages, setup: RunSetup | None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """robot -> (t simulated s, metres still to go to its current target).

    Metres to go are measured along the path of the plan that sent it to that target
    (the robot plan or run setup last heard), from the point of it nearest the robot,
    plus how far off it the robot is; without such a path, straight to the target.
    """
    from reformation.protocol.messages import RobotPlan

    targets = np.asarray(setup.targets, dtype=float).reshape(-1, 2) if setup else np.zeros((0, 2))
    paths: dict[tuple[int, int], list] = {}
    states: dict[int, list[tuple[float, float, float, object]]] = defaultdict(list)
    for m in messages:
        if isinstance(m, RunSetup):
            for pa in m.assignment:
                paths[(pa.robot, pa.target)] = pa.path
        elif isinstance(m, RobotPlan) and m.target is not None and len(m.path) >= 2:
            paths[(m.robot, m.target)] = m.path
        elif isinstance(m, RobotState) and m.target is not None:
            path = paths.get((m.robot, m.target))
            if path is None and m.target < len(targets):
                path = [tuple(targets[m.target])]
            if path is not None:
                states[m.robot].append((m.t, m.x, m.y, path))
    out = {}
    for robot, sts in sorted(states.items()):
        sts.sort(key=lambda s: s[0])
        t = np.array([s[0] for s in sts])
        left = np.empty(len(sts))
        k = 0
        while k < len(sts):                      # runs of states sharing one path, vectorised
            j = k
            while j < len(sts) and sts[j][3] is sts[k][3]:
                j += 1
            left[k:j] = remaining_along(sts[k][3], [(s[1], s[2]) for s in sts[k:j]])
            k = j
        out[robot] = (t, left)
    return out


def draw_progress(messages, setup: RunSetup | None, yields=(), title: str = ""):
    """Metres to go over simulated time, one line per assigned robot in its colour; yields marked with x."""
    plt = _pyplot()
    series = progress_series(messages, setup)
    fig, ax = plt.subplots(figsize=(9.5, 4.5))
    for robot, (t, left) in series.items():
        color = robot_color(robot)
        ax.plot(t, left, linewidth=1.0, color=color, label=f"robot {robot}")
        ty = [y.t for y in yields if y.robot == robot]
        if ty:
            ax.plot(ty, np.interp(ty, t, left), "x", color=color, markersize=6)
    ax.set_xlabel("simulated time since the common start (s)")
    ax.set_ylabel("distance to target (m)")
    ax.set_title(title or "progress per robot (x: gave way)", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    if 0 < len(series) <= MAX_LEGEND_ROBOTS:
        _legend_outside(ax, fig, ncol=1 if len(series) <= 12 else 2)
    fig.tight_layout()
    return fig


def plot_progress(messages, setup: RunSetup | None, out: str | Path, yields=(), title: str = "") -> Path:
    """Write :func:`draw_progress` to ``out``."""
    plt = _pyplot()
    fig = draw_progress(messages, setup, yields, title)
    try:
        fig.savefig(out, dpi=150, bbox_inches="tight")
    finally:
        plt.close(fig)
    return Path(out)


def plot_outputs(pairs, out: str) -> list[Path]:
    """Both figures for each (report, recording); several recordings get their file stem appended."""
    base = Path(out)
    written: list[Path] = []
    for report, recording in pairs:
        stem = base.stem if len(pairs) == 1 else f"{base.stem}-{Path(report.source).stem}"
        suffix = base.suffix or ".png"
        map_path = base.with_name(stem + suffix)
        prog_path = base.with_name(stem + "-progress" + suffix)
        setup = report.metrics.setup
        if setup is None:
            report.warnings.append("no run setup recorded: no map figure")
        else:
            written.append(plot_map(setup, map_path, tracks=report.metrics.tracks))
        msgs = [e.msg for e in recording.messages if e.msg is not None]
        written.append(plot_progress(msgs, setup, prog_path, report.metrics.yields))
    return written
