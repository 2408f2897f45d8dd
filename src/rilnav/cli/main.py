"""`rilnav` entry point: parse the command, run it, turn bad input into one line and exit status 2."""

from __future__ import annotations

import os
import sys

from rilnav._version import __version__
from rilnav.cli import compare_cmd, demos_cmd, env_show, play_cmd, suite_cmd, sweep_cmd, train_cmd
from rilnav.cli.errors import EXIT_BAD_INPUT, ArgumentParser, UsageError


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="rilnav", description="Reinforcement Imitation Learning in dynamic grid worlds.")
    parser.add_argument("--version", action="version", version=f"rilnav {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    env = commands.add_parser("env", help="look at the grid world")
    env_commands = env.add_subparsers(title="env commands", metavar="COMMAND", required=True)
    env_show.add_parser(env_commands)
    demos_cmd.add_parser(commands)
    play_cmd.add_parser(commands)
    train_cmd.add_parsers(commands)
    compare_cmd.add_parser(commands)
    sweep_cmd.add_parsers(commands)
    suite_cmd.add_parsers(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    args = build_parser().parse_args(argv)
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
