"""Figures in the paper's style: the map with starts, targets and paths; progress over time per robot.

matplotlib is the optional extra ``reformation[plot]``; it is imported only
here, when a figure is asked for, with a clear message when it is missing.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from reformation.protocol.errors import ReformError
from reformation.protocol.grid import decode_blocked
from reformation.protocol.messages import RobotState, RunSetup

STRAIGHT = "magenta"     # paper: straight paths
CURVED = "blue"          # paper: curved (obstacle-avoiding) paths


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


def plot_map(setup: RunSetup, out: str | Path, title: str = "") -> Path:
    """Map and obstacles, starts as green plus signs, targets as red circles, paths magenta/blue."""
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    w, h = float(setup.size[0]), float(setup.size[1])
    fig, ax = plt.subplots(figsize=(max(6.0, min(16.0, 4.0 * w / max(h, 1e-9))), 5.0))
    try:
        blocked = blocked_from_rle(setup)
        if blocked is not None:
            ax.imshow(blocked, origin="lower", extent=(0, w, 0, h), cmap="Greys", vmin=0, vmax=1.5,
                      interpolation="nearest")
        for x0, y0, x1, y1 in setup.obstacles:
            ax.add_patch(Rectangle((min(x0, x1), min(y0, y1)), abs(x1 - x0), abs(y1 - y0),
                                   facecolor="0.35", edgecolor="black", linewidth=0.6))
        for pa in setup.assignment:
            pts = np.asarray(pa.path, dtype=float).reshape(-1, 2)
            if len(pts) >= 2:
                ax.plot(pts[:, 0], pts[:, 1], color=CURVED if len(pts) > 2 else STRAIGHT, linewidth=1.0)
        if setup.robots:
            r = np.asarray(setup.robots, dtype=float)
            ax.plot(r[:, 0], r[:, 1], "+", color="green", markersize=7, label="robot start")
        if setup.targets:
            t = np.asarray(setup.targets, dtype=float)
            ax.plot(t[:, 0], t[:, 1], "o", markerfacecolor="none", markeredgecolor="red", markersize=6,
                    label="target")
        ax.plot([], [], color=STRAIGHT, label="straight path")
        ax.plot([], [], color=CURVED, label="curved path")
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(title or f"{setup.scenario_name}: {setup.method}, total length {setup.total_length:.1f} m")
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        fig.tight_layout()
        fig.savefig(out, dpi=150)
    finally:
        plt.close(fig)
    return Path(out)


def progress_series(messages, setup: RunSetup | None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """robot -> (t simulated s, metres still to go): its reported distance_left, else straight to target."""
    states: dict[int, list[RobotState]] = defaultdict(list)
    for m in messages:
        if isinstance(m, RobotState) and m.target is not None:
            states[m.robot].append(m)
    targets = np.asarray(setup.targets, dtype=float).reshape(-1, 2) if setup else np.zeros((0, 2))
    out = {}
    for robot, sts in sorted(states.items()):
        sts.sort(key=lambda s: s.t)
        t = np.array([s.t for s in sts])
        if any(s.distance_left > 0 for s in sts):
            left = np.array([s.distance_left for s in sts])
        elif len(targets):
            left = np.array([math.dist((s.x, s.y), targets[s.target]) if s.target < len(targets) else np.nan
                             for s in sts])
        else:
            continue
        out[robot] = (t, left)
    return out


def plot_progress(messages, setup: RunSetup | None, out: str | Path, yields=(), title: str = "") -> Path:
    """Metres to go over simulated time, one line per assigned robot; yields marked with x."""
    plt = _pyplot()
    series = progress_series(messages, setup)
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    try:
        for robot, (t, left) in series.items():
            (line,) = ax.plot(t, left, linewidth=0.9, label=f"robot {robot}")
            ty = [y.t for y in yields if y.robot == robot]
            if ty:
                ax.plot(ty, np.interp(ty, t, left), "x", color=line.get_color(), markersize=6)
        ax.set_xlabel("simulated time (s)")
        ax.set_ylabel("distance to target (m)")
        ax.set_title(title or "progress per robot (x: gave way)")
        ax.set_ylim(bottom=0)
        if 0 < len(series) <= 12:
            ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out, dpi=150)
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
            written.append(plot_map(setup, map_path))
        msgs = [e.msg for e in recording.messages if e.msg is not None]
        written.append(plot_progress(msgs, setup, prog_path, report.metrics.yields))
    return written
