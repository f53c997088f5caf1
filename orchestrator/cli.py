"""The `biped` command line.

Every command lives in its own module that exposes ``configure(parser)`` (adds its
arguments) and ``main(args) -> int`` (runs it, returns the exit code). This file
only maps command names to those modules, imported lazily so that ``biped --help``
stays fast and a command's heavy dependencies (dartpy, matplotlib) load only
when it runs. Adding a command is one line in ``COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from orchestrator.arguments import UsageError

#: command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "router": ("orchestrator.commands.router", "run a Zenoh router on the configured endpoint"),
    "secrets": ("orchestrator.commands.secrets", "make per-stack bus credentials (docker: dictionary + env files)"),
    "up": ("orchestrator.commands.up", "start the router and a robot's services as local processes"),
    "down": ("orchestrator.commands.down", "stop what `biped up` started"),
    "status": ("orchestrator.commands.status", "list the alive services of a robot with their health"),
    "health": ("orchestrator.commands.health", "exit 0 if a service answers its health and is not stalled"),
    "service": ("orchestrator.commands.service", "run one service in the foreground"),
    "robot-emulator": ("orchestrator.commands.robot_emulator", "the simulated robot behind the gateway's UDP protocol"),
    "walk": ("orchestrator.commands.walk", "set a running robot's controller mode and step size"),
    "push": ("orchestrator.commands.push", "push a running robot and wait for the plant to apply it"),
    "reset": ("orchestrator.commands.reset", "reset a running robot to a new episode"),
    "demo": ("orchestrator.commands.demo", "the main job: a short push campaign and its figures"),
    "bench": ("bench.cli", "benchmarks that print JSON"),
    "trial": ("orchestrator.trial", "one lockstep trial of the full stack, result as JSON"),
    "replay": ("orchestrator.commands.replay", "render recordings (.rrd) to a GIF or MP4, side by side"),
    "view": ("orchestrator.commands.view", "follow a running robot in the Rerun viewer, or save it as a recording"),
    "campaign": ("orchestrator.campaign_cli", "run and report push campaigns"),
    "params": ("orchestrator.commands.params", "print the resolved parameter tree with every default"),
    "fmu": ("orchestrator.commands.fmu", "build, check and co-simulate the pendulum-cart FMU"),
    "learning": ("services.learning.cli", "reset, export or import the learned models"),
}


def add_lazy_subcommands(sub: argparse._SubParsersAction, table: dict[str, tuple[str, str]],
                         module_attr: str) -> dict[str, argparse.ArgumentParser]:
    """One sub-parser per ``table`` entry (name -> (module, help)), configured by ``module.configure``.

    The module's name is stored in ``args.<module_attr>``; a module missing from this build
    leaves ``args._missing`` set instead of failing the whole command line."""
    parsers = {}
    for name, (module, help_text) in table.items():
        p = parsers[name] = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(**{module_attr: module})
        try:
            importlib.import_module(module).configure(p)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise
            p.set_defaults(_missing=f"{name!r} is not available in this build ({module} missing)")
    return parsers


def states_a_default(action: argparse.Action) -> bool:
    """Whether ``action`` is an option with a value default worth stating: not a flag, and not None, False,
    suppressed or empty (0 and 0.0 are defaults)."""
    default = action.default
    no_default = (default is None or default is False or default is argparse.SUPPRESS
                  or (isinstance(default, (str, list, tuple)) and len(default) == 0))
    return bool(action.option_strings) and not no_default and not isinstance(action, argparse._StoreConstAction)


def complete_help(parser: argparse.ArgumentParser) -> None:
    """Complete the help of ``parser`` and of its sub-commands: a sub-command without a description gets its
    one-line help as one; an option that states a default its help does not mention gets " (default ...)"."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                sub = action.choices[choice.dest]
                if sub.description is None:
                    sub.description = choice.help
                complete_help(sub)
        elif (states_a_default(action) and action.help and action.help != argparse.SUPPRESS
              and "default" not in action.help):
            action.help += " (default %(default)s)"


def print_result(result: dict, as_json: bool) -> None:
    """A command's result: one JSON object, or ``key: value`` lines."""
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


def usage_line(prog: str, message: str) -> str:
    """The one line of a usage error: what, where, and where to read more."""
    return f"{prog}: {message} (see {prog} --help)"


class OneLineErrors(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (``usage_line``), exit code 2."""

    def error(self, message: str):
        self.exit(2, usage_line(self.prog, message) + "\n")


def name_commands(parser: argparse.ArgumentParser) -> None:
    """Make ``args._prog`` the prog of the innermost (sub-)command parsed, e.g. "biped bench lwpr": the name
    its messages start with."""
    parser.set_defaults(_prog=parser.prog)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                name_commands(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrors(prog="biped", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    add_lazy_subcommands(sub, COMMANDS, "_module")
    complete_help(parser)
    name_commands(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args, unrecognized = build_parser().parse_known_args(argv)
    if unrecognized:  # named here, not by parse_args: that names `biped`, not the sub-command they follow
        print(usage_line(args._prog, f"unrecognized arguments: {' '.join(unrecognized)}"), file=sys.stderr)
        return 2
    missing = getattr(args, "_missing", None)
    if missing:
        print(f"{args._prog}: {missing}", file=sys.stderr)
        return 2
    try:
        return int(importlib.import_module(args._module).main(args) or 0)
    except UsageError as exc:
        print(f"{args._prog}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
