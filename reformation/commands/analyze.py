"""``reform analyze REC.mcap [REC2.mcap ...] [--json | --md] [--csv DIR] [--plot OUT.png]``."""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="REC.mcap", help="MCAP recording(s) of runs")
    form = parser.add_mutually_exclusive_group()
    form.add_argument("--json", dest="form", action="store_const", const="json", help="JSON on stdout")
    form.add_argument("--md", dest="form", action="store_const", const="md", help="Markdown on stdout")
    parser.set_defaults(form="text")
    parser.add_argument("--csv", metavar="DIR", default=None,
                        help="also write totals.csv, robots.csv, channels.csv, yields.csv and collisions.csv "
                             "into DIR (created if missing; one row per recording, robot, channel, ...)")
    parser.add_argument("--plot", metavar="OUT.png", default=None,
                        help="write the map (numbered robots and targets, planned paths dashed, executed "
                             "tracks solid, one colour per robot) to OUT.png and metres to go over time to "
                             "OUT-progress.png (needs matplotlib: pip install 'reformation[plot]')")
    parser.add_argument("--dt", type=float, default=0.05, metavar="S",
                        help="simulated seconds between the instants collisions are judged at (default and max 0.05)")


def run(args: argparse.Namespace) -> int:
    from reformation.analysis.render import render
    from reformation.analysis.report import analyze_file
    from reformation.protocol.errors import ReformError

    if not 0 < args.dt <= 0.05:
        raise ReformError(f"--dt {args.dt}: must be in (0, 0.05] simulated seconds")
    pairs = [analyze_file(path, dt=args.dt) for path in args.recordings]
    reports = [rep for rep, _ in pairs]
    sys.stdout.write(render(reports, args.form))
    if args.csv:
        from reformation.analysis.tables import write_csv_dir

        try:
            paths = write_csv_dir(reports, args.csv)
        except OSError as exc:
            raise ReformError(f"--csv {args.csv}: cannot write: {exc.strerror or exc}") from None
        print(f"wrote {', '.join(p.name for p in paths)} in {args.csv}", file=sys.stderr)
    if args.plot:
        from reformation.analysis.plot import plot_outputs

        for path in plot_outputs([(rep, rec) for rep, rec in pairs], args.plot):
            print(f"wrote {path}", file=sys.stderr)
    return 0
