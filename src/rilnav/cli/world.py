"""CLI options shared by every command that takes a world: `--config FILE` and `--layout FILE`."""

from __future__ import annotations

import argparse
from pathlib import Path

from rilnav.env.config import GridNavConfig


def add_world_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="world config as TOML (GridNavConfig fields)")
    parser.add_argument("--layout", metavar="FILE", help="a text map (A G X o .) to use instead of random maps")


def load_world(args: argparse.Namespace) -> GridNavConfig:
    """The world the options describe (defaults when neither is given); raises ValueError on bad input."""
    config = GridNavConfig.from_toml(args.config) if args.config else GridNavConfig()
    if args.layout:
        path = Path(args.layout)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ValueError(f"layout file {path} does not exist") from None
        except (OSError, UnicodeDecodeError) as error:
            raise ValueError(f"layout file {path} cannot be read: {error}") from None
        try:
            config = config.replace(layout=text)
        except ValueError as error:
            raise ValueError(f"layout file {path}: {error}") from None
    from rilnav.env import core

    core.reset(config, [0])  # a world that cannot make a map is refused here, before any output exists
    return config


def load_learning_world(args: argparse.Namespace) -> GridNavConfig:
    """The world for commands that train learners: as `load_world`, but without --config the default world with
    egocentric observations, the mode the learners are measured and tuned in (docs/algorithms.md)."""
    world = load_world(args)
    if args.config is None:
        world = world.replace(obs_mode="egocentric")
    return world
