"""`rilnav` entry point: parse the command, run it, turn bad input into one line and exit status 2.

The one place where the CLI is lazy: a command's module (which brings in torch, Numba, the learners) is imported
only when that command runs; `rilnav --help` and the top-level parser know each command by its name and help
line alone (`COMMANDS`), so they answer at once."""

from __future__ import annotations

import importlib
import os
import sys

from rilnav._version import __version__
from rilnav.cli.errors import EXIT_BAD_INPUT, ArgumentParser, UsageError

COMMANDS: dict[str, tuple[str, str]] = {
    "env": ("rilnav.cli.env_show", "look at the grid world"),
    "demos": ("rilnav.cli.demos_cmd", "expert demonstrations: collect them, inspect a file"),
    "play": ("rilnav.cli.play_cmd", "play in a window (arrows move, R restarts, Esc quits)"),
    "train": ("rilnav.cli.train_cmd", "train a registered algorithm (`rilnav train --help` lists them)"),
    "eval": ("rilnav.cli.train_cmd", "evaluate a run directory on the fixed test maps"),
    "compare": ("rilnav.cli.compare_cmd", "train RIL and every other learner of the registry over seeds and "
                "compare them (the main job)"),
    "sweep": ("rilnav.cli.sweep_cmd", "run one of the paper's sweeps into a results database (resumable)"),
    "results": ("rilnav.cli.sweep_cmd", "work with a results database"),
    "report": ("rilnav.cli.sweep_cmd", "figures and REPORT.md from a sweep database, LEADERBOARD.md from a suite "
               "database"),
    "reproduce": ("rilnav.cli.sweep_cmd", "the three sweeps and the report in one command"),
    "worlds": ("rilnav.cli.suite_cmd", "list the named worlds of the suite"),
    "suite": ("rilnav.cli.suite_cmd", "every learner on every named world into a results database (resumable); "
              "`rilnav report` makes the leaderboard"),
}
"""Each command's module (its `add_parsers(subparsers)` adds every command it owns, with the help line here)
and its help line."""


def help_line(command: str) -> str:
    return COMMANDS[command][1]


def _chosen(argv: list[str]) -> str | None:
    """The command named on the command line (the first word that is not an option), if it is a known one."""
    word = next((arg for arg in argv if not arg.startswith("-")), None)
    return word if word in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> ArgumentParser:
    """The parser, with the full arguments of the chosen command in `argv` (all commands if None) and only the
    name and help line of the others."""
    parser = ArgumentParser(prog="rilnav", description="Reinforcement Imitation Learning in dynamic grid worlds.")
    parser.add_argument("--version", action="version", version=f"rilnav {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    chosen = None if argv is None else _chosen(argv)
    loaded: set[str] = set()
    for command, (module, help_text) in COMMANDS.items():
        if module in loaded:
            continue
        if argv is None or (chosen is not None and COMMANDS[chosen][0] == module):
            importlib.import_module(module).add_parsers(commands)
            loaded.add(module)
        else:
            commands.add_parser(command, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:  # the reader went away (`rilnav ... | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except (UsageError, ValueError, OSError) as error:
        sys.stderr.write(f"rilnav: error: {error}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("rilnav: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
