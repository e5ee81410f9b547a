"""``reform export-foxglove REC.mcap OUT.mcap``: the recording plus Foxglove channels (docs/foxglove.md)."""

from __future__ import annotations

import argparse
import os
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC.mcap", help="a recording of a run")
    parser.add_argument("out", metavar="OUT.mcap", help="where to write the copy with Foxglove channels")


def run(args: argparse.Namespace) -> int:
    from reformation.analysis.export import FOXGLOVE_TOPICS, export
    from reformation.protocol.errors import RecordingError
    from reformation.protocol.recording import read_recording_file

    if os.path.abspath(args.recording) == os.path.abspath(args.out):
        raise RecordingError(f"{args.out}: the output must not be the recording itself")
    recording = read_recording_file(args.recording)
    if not any(e.topic.startswith("reform/") for e in recording.messages):
        raise RecordingError(f"{args.recording}: holds no reform channels")
    tmp = f"{args.out}.partial"
    try:
        with open(tmp, "wb") as f:
            counts = export(recording, f)
        os.replace(tmp, args.out)
    except OSError as exc:
        raise RecordingError(f"{args.out}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    for w in recording.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {args.out}: {counts['reform']} reform messages copied, {counts['foxglove']} Foxglove "
          f"messages on {', '.join(FOXGLOVE_TOPICS)}")
    return 0
