"""`rilnav env show`: print a map and play one episode of a random policy, optionally as a GIF."""

from __future__ import annotations

import argparse

import numpy as np

from rilnav.atomic import check_writable
from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, load_world
from rilnav.env import core, render
from rilnav.env.config import GridNavConfig
from rilnav.env.gym_env import GridNavEnv
from rilnav.memory import Need, require_memory


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    env = subparsers.add_parser("env", help=help_line("env"))
    env_commands = env.add_subparsers(title="env commands", metavar="COMMAND", required=True)
    parser = env_commands.add_parser("show", help="print a map and play an episode of a random policy")
    add_world_options(parser, env=False)
    parser.add_argument("--seed", type=int, default=0, help="map seed (the random policy uses it too)")
    parser.add_argument("--gif", metavar="OUT.gif", help="also save the episode as an animated GIF")
    parser.set_defaults(run=run)


def _check_gif_memory(config: GridNavConfig) -> None:
    """A GIF keeps every frame of the episode (up to max_steps + 1) as RGB and as an image: refuse, in one line,
    one that cannot fit before the episode is played."""
    frame = 3 * (render.CELL_PIXELS * config.height) * (render.CELL_PIXELS * config.width)
    require_memory([Need("GIF frames", 2 * frame * (config.max_steps + 1), "max_steps, height, width")],
                   "--gif")


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed} must be >= 0")
    config = load_world(args)
    if args.gif:
        check_writable(args.gif)
        _check_gif_memory(config)
    env = GridNavEnv(config=config, render_mode="ansi")
    policy = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    frames = [render.rgb_frame(env.state)] if args.gif else []
    kind = "fixed layout" if config.layout else f"random map, seed {args.seed}"
    print(f"{config.height}x{config.width} world, {config.n_obstacles} obstacles, {config.n_agents} moving agents "
          f"({kind}); A agent, G goal, X obstacle, o moving agent")
    print(env.render())
    episode_return, moves = 0.0, []
    while True:
        action = int(policy.integers(0, 4))
        _, reward, terminated, truncated, info = env.step(action)
        episode_return += reward
        moves.append(core.ACTIONS[action])
        if args.gif:
            frames.append(render.rgb_frame(env.state))
        if terminated or truncated:
            break
    outcome = "reached the goal" if info["success"] else (
        f"collided ({info['collision_cause']})" if info["collision"] else "ran out of steps")
    print(f"\nrandom policy: {' '.join(moves)}\n")
    print(env.render())
    print(f"\n{outcome} after {info['steps']} steps, return {episode_return:+.2f}")
    if args.gif:
        path = render.save_gif(frames, args.gif, fps=env.metadata["render_fps"])
        print(f"saved {len(frames)} frames to {path}")
    return 0
