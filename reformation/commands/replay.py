"""``reform replay REC.mcap [--speed X] [--run NEW_ID] [bus args]``: a recording back onto the bus.

Every decodable message of the recording is published again at its original
pacing (log times, scaled by ``--speed``) under a new run id: the key's run
segment and the message's ``run`` are rewritten, sequence numbers and stamps
are the replayer's own, and the start command is moved to the replay's clock
(its simulated speed scaled too), so the dashboard and any subscriber see an
ordinary run. It ends when the recording does (or at ``--max-seconds``).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections import Counter

from reformation.protocol import keys
from reformation.protocol.errors import RecordingError


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.protocol.bus import add_bus_arguments

    parser.add_argument("recording", metavar="REC.mcap", help="the recording to replay")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X", help="pacing factor (2 = twice as fast)")
    parser.add_argument("--run", dest="new_run", default=None, metavar="NEW_ID",
                        help="run id to replay under (default: <recorded run>-replay)")
    parser.add_argument("--delay", type=float, default=0.5, metavar="S",
                        help="wall seconds to wait after joining the bus so subscribers are matched")
    parser.add_argument("--max-seconds", type=float, default=None, metavar="S",
                        help="stop after this many wall seconds of replay")
    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from reformation.analysis.replay import replay, schedule
    from reformation.protocol.bus import Bus, bus_config_from_args
    from reformation.protocol.recording import read_recording_file

    if not args.speed > 0:
        raise RecordingError(f"--speed {args.speed}: must be > 0")
    recording = read_recording_file(args.recording)
    runs = Counter(e.msg.run for e in recording.messages if e.msg is not None)
    if not runs:
        raise RecordingError(f"{args.recording}: no decodable reform message to replay")
    old_run = runs.most_common(1)[0][0]
    new_run = keys.check_run(args.new_run or f"{old_run}-replay")
    cfg = bus_config_from_args(args)
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())     # a clean close on SIGTERM too
    with Bus(cfg, new_run, "replay") as bus:
        if args.delay > 0 and stop.wait(args.delay):
            return 0
        items, skipped = schedule(recording, new_run, args.speed, time.time_ns())
        if recording.truncated:
            print(f"warning: {args.recording} is truncated: replaying up to its last complete chunk",
                  file=sys.stderr)
        print(f"replaying {len(items)} messages of run {old_run} as run {new_run} at {args.speed:g}x "
              f"({items[-1].offset_s if items else 0:.1f} s)", file=sys.stderr)
        sent, took = replay(items, bus, max_seconds=args.max_seconds, stop=stop)
    extra = ", ".join(f"{n} skipped ({why})" for why, n in skipped.items())
    print(f"replayed {sent} messages as run {new_run} in {took:.2f} s" + (f"; {extra}" if extra else ""))
    return 0
