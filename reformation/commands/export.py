"""``reform export REC.mcap --format foxglove|mapf-visualizer|csv --out DIR``: a recording in another tool's format.

- ``foxglove``: ``DIR/<rec>-foxglove.mcap`` (the recording plus Foxglove's typed channels) and
  ``DIR/<rec>-foxglove-layout.json``, a layout for the run's map (docs/foxglove.md);
- ``mapf-visualizer``: ``DIR/<rec>.map`` and ``DIR/<rec>.txt`` in Kei18's MAPF format (docs/analysis.md),
  checked by the format's rules, with its vertex and swap conflicts counted;
- ``csv``: the tables of ``reform analyze --csv`` (totals, robots, channels, yields, collisions).

``<rec>`` is the recording's file name without ``.mcap``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

FORMATS = ("foxglove", "mapf-visualizer", "csv")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC.mcap", help="a recording of a run")
    parser.add_argument("--format", choices=FORMATS, required=True,
                        help="foxglove: .mcap with Foxglove channels + layout; mapf-visualizer: Kei18's .map + "
                             ".txt; csv: the analysis tables")
    parser.add_argument("--out-dir", "--out", dest="out", metavar="DIR", required=True,
                        help="directory to write into (created if missing; --out is the same)")


def run(args: argparse.Namespace) -> int:
    from reformation.protocol.errors import RecordingError

    stem = Path(args.recording).name.removesuffix(".mcap")
    try:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        return {"foxglove": _foxglove, "mapf-visualizer": _mapf, "csv": _csv}[args.format](args, stem)
    except OSError as exc:
        raise RecordingError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None


def _foxglove(args, stem: str) -> int:
    import os

    from reformation.analysis import foxglove_layout
    from reformation.analysis.export import FOXGLOVE_TOPICS, export
    from reformation.protocol.errors import RecordingError
    from reformation.protocol.messages import RunSetup
    from reformation.protocol.recording import read_recording_file

    out = Path(args.out) / f"{stem}-foxglove.mcap"       # never the recording itself: its name gains -foxglove
    recording = read_recording_file(args.recording)
    if not any(e.topic.startswith("reform/") for e in recording.messages):
        raise RecordingError(f"{args.recording}: holds no reform channels")
    tmp = out.with_name(out.name + ".partial")
    try:
        with open(tmp, "wb") as f:
            counts = export(recording, f)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    for w in recording.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out}: {counts['reform']} reform messages copied, {counts['foxglove']} Foxglove "
          f"messages on {', '.join(FOXGLOVE_TOPICS)}")
    setup = next((e.msg for e in recording.messages if isinstance(e.msg, RunSetup)), None)
    if setup is None:
        print(f"warning: {args.recording}: no run setup recorded, so no map to build a layout for", file=sys.stderr)
        return 0
    layout = Path(args.out) / f"{stem}-foxglove-layout.json"
    layout.write_text(foxglove_layout.text(foxglove_layout.layout_for_setup(setup)), encoding="utf-8")
    print(f"wrote {layout}: the layout for this run's map (Foxglove or Lichtblick: Layout -> Import from file)")
    return 0


def _mapf(args, stem: str) -> int:
    from reformation.analysis import mapf
    from reformation.protocol.errors import RecordingError, ValidationError
    from reformation.protocol.keys import ROOT
    from reformation.protocol.recording import read_recording_file

    recording = read_recording_file(args.recording)
    msgs = [e.msg for e in recording.messages if e.msg is not None and e.topic.startswith(ROOT + "/")]
    try:
        sol, grid = mapf.run_solution(msgs, map_file=f"{stem}.map")
    except ValidationError as exc:
        raise RecordingError(f"{args.recording}: {exc}") from None
    map_path, txt_path = mapf.write_files(args.out, stem, sol, grid)
    mapf.validate(sol, grid.blocked[::-1])
    print(f"wrote {map_path} and {txt_path}: {sol.agents} agents, makespan {sol.makespan} steps, soc {sol.soc}; "
          f"{mapf.summary(mapf.conflicts(sol.configs))}")
    return 0


def _csv(args, stem: str) -> int:
    from reformation.analysis.report import analyze_file
    from reformation.analysis.tables import write_csv_dir

    report, _ = analyze_file(args.recording)
    paths = write_csv_dir([report], args.out)
    print(f"wrote {', '.join(p.name for p in paths)} in {args.out}")
    return 0
