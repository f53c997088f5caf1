"""Every option of every `biped` command says what it is, and its default where it has one; every command and
sub-command has a description."""

import argparse

from orchestrator.cli import build_parser


def _parsers(parser: argparse.ArgumentParser, name: str = "biped"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def _no_default(value) -> bool:
    """None, False, suppressed or empty: nothing to state (``0 in (None, False)`` is True, so no ``in`` here)."""
    return (value is None or value is False or value is argparse.SUPPRESS
            or (isinstance(value, (str, list, tuple)) and len(value) == 0))


def test_every_option_has_help_with_its_default():
    problems = []
    for name, parser in _parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            what = f"{name} {'/'.join(action.option_strings) or action.dest}"
            if not action.help or action.help == argparse.SUPPRESS:
                problems.append(f"{what}: no help")
                continue
            has_default = (action.option_strings and not _no_default(action.default)
                           and not isinstance(action, argparse._StoreConstAction))
            if has_default and "default" not in action.help:
                problems.append(f"{what}: default {action.default!r} not in its help")
    assert not problems, "\n".join(problems)


def test_every_command_has_a_description():
    missing = [name for name, parser in _parsers(build_parser()) if not parser.description]
    assert not missing, "no description: " + ", ".join(missing)

