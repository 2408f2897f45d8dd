"""`rilnav play`: be the expert in a pygame window, optionally recording demonstrations."""

from __future__ import annotations

import argparse

from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, load_world
from rilnav.play import play


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("play", help=help_line("play"))
    add_world_options(parser, env=False)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first map; each episode takes the next")
    parser.add_argument("--record", metavar="FILE", help="append every finished episode to this demonstrations file")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed} must be >= 0")
    player = play(load_world(args), seed=args.seed, record=args.record)
    recorded = f", {player.recorded} recorded to {args.record}" if args.record else ""
    print(f"played {player.finished} episodes{recorded}")
    return 0
