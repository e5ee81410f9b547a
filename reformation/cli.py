"""The ``reform`` command: a thin dispatcher over ``reformation.commands.*``.

Each command module exposes ``configure(parser)`` and ``run(args) -> int`` and
keeps heavy imports (zenoh, textual, numba, scipy) inside ``run`` so that
``reform --help`` and a cold ``reform plan`` start fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from reformation.protocol.errors import ReformError, ScenarioError, SigningError

# command name -> (module under reformation.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("plan", "plan a scenario and print the assignment and paths"),
    "movingai": ("movingai", "check the grid planner against a MovingAI .map/.scen pair"),
    "bench": ("bench", "benchmarks that print figures (`reform bench` lists them)"),
    "run": ("run", "run a whole formation change: recorder, coordinator and one process per robot"),
    "coordinator": ("coordinator", "the coordinator process alone"),
    "agent": ("agent", "one robot process"),
    "fleet": ("fleet", "start and supervise a block of robot processes on this host (one per host)"),
    "record": ("record", "the MCAP recorder process alone"),
    "router": ("router", "a Zenoh router on this machine for robots on other machines"),
    "credentials": ("credentials",
                    "a credential set (passwords, access rules) for a multi-host run's router and processes"),
    "tui": ("tui", "the dashboard: a live run or an MCAP recording"),
    "analyze": ("analyze", "report on one or more MCAP recordings"),
    "replay": ("replay", "re-publish a recording onto the bus under a new run id"),
    "export": ("export", "a recording in another tool's format: Foxglove, mapf-visualizer or CSV"),
    "foxglove": ("foxglove", "serve a live run over Foxglove's WebSocket protocol"),
}


def package_version(dist: str = "reformation") -> str:
    """The installed distribution's version; "unknown" when it is not installed (e.g. run from a checkout)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


def _load(name: str):
    module, _ = COMMANDS[name]
    return importlib.import_module(f"reformation.commands.{module}")


class HelpWithDefaults(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        quiet = (action.default in (None, False, [], (), argparse.SUPPRESS) or not action.option_strings
                 or isinstance(action, argparse._StoreConstAction))
        if quiet or "default" in text.lower() or isinstance(action, argparse._VersionAction):
            return text
        return f"{text} (default: %(default)s)"


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="reform", description="Re-form a group of robots.",
                                     formatter_class=HelpWithDefaults)
    parser.add_argument("--version", action="version", version=f"reformation {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    # Only import the module of the command being run (plus all for --help).
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpWithDefaults)
        if wanted is None or wanted == name:
            _load(name).configure(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(_load(args.command).run(args) or 0)
    except (ScenarioError, SigningError) as exc:
        print(f"reform: error: {exc}", file=sys.stderr)
        return 2
    except ReformError as exc:
        print(f"reform: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
