"""Every option of every ``reform`` command (and every benchmark) says what it does, and its default."""

from __future__ import annotations

import argparse

from reformation.cli import HelpWithDefaults, build_parser


def _options(parser: argparse.ArgumentParser, path: str):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f"{path} {name}")
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)) and action.help != argparse.SUPPRESS:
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
