"""Every option of every ``reform`` command (and every benchmark) says what it does, and its default."""

from __future__ import annotations

import argparse

from reformation.cli import HelpWithDefaults, build_parser


def _options(parser: argparse.ArgumentParser, path: str):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f"{path} {name}")
        elif (not isinstance(action, (argparse._HelpAction, argparse._VersionAction))
              and action.help != argparse.SUPPRESS):
            yield path, parser, action


def test_every_option_has_help_and_shows_its_default():
    missing, hidden = [], []
    options = list(_options(build_parser([]), "reform"))
    assert len(options) > 150
    for path, parser, action in options:
        name = "/".join(action.option_strings) or action.dest
        if not action.help:
            missing.append(f"{path} {name}")
            continue
        assert parser.formatter_class is HelpWithDefaults, path
        shown = HelpWithDefaults("reform")._get_help_string(action) % {**vars(action), "default": action.default}
        if action.option_strings and action.default not in (None, False, [], ()) \
                and not isinstance(action, argparse._StoreConstAction) and "default" not in shown.lower():
            hidden.append(f"{path} {name}")
    assert missing == [] and hidden == []


def test_an_option_name_means_one_thing_in_every_command():
    """``--json`` prints JSON (a flag), ``--json-out``/``--csv-out``/``--out`` name a file, ``--out-dir`` and
    ``--csv`` a directory; ``reform run --out DIR`` and ``reform export --out DIR`` stay as the design contract
    gives them (= ``--out-dir``)."""
    kinds: dict[str, set] = {}
    for _path, _, action in _options(build_parser([]), "reform"):
        for opt in action.option_strings:
            if opt == "--out" and "--out-dir" in action.option_strings:
                continue                               # reform run's and reform export's contract alias
            takes = "flag" if action.nargs == 0 else (action.metavar or action.dest.upper())
            kinds.setdefault(opt, set()).add(takes)
    assert kinds["--json"] == {"flag"}
    assert all("FILE" in m for m in kinds["--json-out"] | kinds["--csv-out"] | kinds["--out"]), kinds["--out"]
    assert kinds["--out-dir"] == {"DIR"} and kinds["--csv"] == {"DIR"}
