"""CLI options shared by every command that takes a world: `--world NAME` (a named world of the suite, or a world
file), `--config FILE`, `--layout FILE` (GridNav) and `--env ID` (any registered Gymnasium env, MiniGrid's
included).

One rule for learning (docs/cli.md): the commands that train or collect demonstrations (`train`, `demos
collect`, `compare`, `sweep`) see GridNav with egocentric observations unless a `--config` file sets
`obs_mode`: the mode the learners are measured and tuned in (docs/algorithms.md)."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

from rilnav.agents import registry
from rilnav.agents.base.overrides import Overrides
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import file_demonstrations
from rilnav.worlds import World, as_world, catalog, make

LEARNING_OBS_MODE = "egocentric"


def add_world_options(parser: argparse.ArgumentParser, env: bool = True) -> None:
    parser.add_argument("--world", metavar="NAME", help="a named world (`rilnav worlds` lists them) or a world file; "
                                                       "learners train in it with its demonstrator")
    parser.add_argument("--config", metavar="FILE", help="world config as TOML (GridNavConfig fields)")
    parser.add_argument("--layout", metavar="FILE", help="a text map (A G X o .) to use instead of random maps")
    if env:
        parser.add_argument("--env", metavar="ID", help="a registered Gymnasium env id instead of GridNav (e.g. "
                                                        "MiniGrid-Dynamic-Obstacles-8x8-v0)")


def load_world(args: argparse.Namespace) -> GridNavConfig:
    """The GridNav world the options describe (defaults when none is given); raises ValueError on bad input."""
    if getattr(args, "world", None) is not None:
        world = _named_world(args)
        if not hasattr(world, "config"):
            raise ValueError(f"--world {args.world} is not a GridNav world: this command takes GridNav worlds")
        return world.config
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
    core.reset(config, [0])  # a world that cannot make a map is refused here, before any output exists
    return config


def load_learning_world(args: argparse.Namespace) -> World:
    """The world for commands that train learners or collect demonstrations: `--env`, or GridNav by the one
    rule above. Refused with a `ValueError` before any output exists."""
    if getattr(args, "world", None) is not None:
        return _named_world(args)
    env_id = getattr(args, "env", None)
    if env_id is not None:
        if args.config or args.layout:
            raise ValueError("--env takes a Gymnasium env as it is: drop --config and --layout")
        world = make(env_id)
        world.check()
        return world
    world = load_world(args)
    if not _sets_obs_mode(args.config):
        world = world.replace(obs_mode=LEARNING_OBS_MODE)
    return as_world(world)


def _named_world(args: argparse.Namespace) -> World:
    """The training world of `--world` (for a transfer world, the one its learners train in)."""
    if args.config or args.layout or getattr(args, "env", None):
        raise ValueError("--world names the whole world: drop --config, --layout and --env")
    world = catalog.get(args.world).world
    world.check()
    if world.demonstrations is not None:
        file_demonstrations(world)  # a changed, malformed or foreign file is refused before any output exists
    return world


def hyper_parameters(args: argparse.Namespace, algo: str | None) -> Overrides:
    """The learners' hyper-parameters the command line and the world give: a named world's `[algorithm]` table,
    then `--set` over it, each checked against the registry's configs (`--set` with a bare FIELD against `algo`'s)
    before any output exists."""
    every = {name: registry.get(name).config_type for name in registry.names()}
    given = Overrides(source="--set")
    if getattr(args, "world", None) is not None:
        named = catalog.get(args.world)
        given = Overrides.from_table(named.algorithm, f"world {named.name} [algorithm]")
        given.check(every)
    settings = Overrides.from_settings(getattr(args, "set", None) or (), algo)
    settings.check(every if algo is None else {algo: every[algo]})
    return given.merged(settings) if settings else given


def _sets_obs_mode(path: str | None) -> bool:
    """Whether the config file names `obs_mode` (at the top level or under [world]); it was read already."""
    if path is None:
        return False
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    return "obs_mode" in data or "obs_mode" in (data.get("world") or {})
