"""`rilnav train {rl,il,qtable}` and `rilnav eval RUN_DIR`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rilnav.atomic import atomic_write, check_writable
from rilnav.cli.world import add_world_options, load_world

METRIC_KEYS = ("success_rate", "collision_rate", "average_reward", "time_to_goal_steps", "time_to_goal_seconds",
               "timeout_rate", "episodes")


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train RL (DQN), IL (behaviour cloning), RIL or tabular Q-learning")
    train.add_argument("algo", choices=("rl", "il", "ril", "qtable"))
    train.add_argument("--out", required=True, metavar="RUN_DIR", help="run directory to write")
    add_world_options(train)
    train.add_argument("--episodes", type=int, help="training episodes (rl, ril, qtable)")
    train.add_argument("--iterations", type=int, help="gradient updates (rl, il; ril: its RL part)")
    demos = train.add_mutually_exclusive_group()
    demos.add_argument("--demos", metavar="FILE", help="demonstrations file for il, ril")
    demos.add_argument("--num-demos", type=int, help="expert episodes to collect for il, ril (default 2000)")
    train.add_argument("--variant", choices=("paper", "guided"),
                       help="ril only: RL and IL trained apart (paper) or IL guiding RL (guided); default: the "
                            "better measured")
    train.add_argument("--seed", type=int, default=0, help="training seed (also picks the training maps)")
    train.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"))
    train.add_argument("--tensorboard", metavar="DIR", help="write TensorBoard scalars here (needs tensorboard)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(run=run_train)

    evaluate = subparsers.add_parser("eval", help="evaluate a run directory on the fixed test maps")
    evaluate.add_argument("run_dir", metavar="RUN_DIR")
    evaluate.add_argument("--test-maps", type=int, default=500, help="number of test maps (default 500)")
    evaluate.add_argument("--json", metavar="OUT", help="also write the metrics as JSON")
    evaluate.set_defaults(run=run_eval)


def _check_counts(args: argparse.Namespace) -> None:
    for name in ("episodes", "iterations", "num_demos"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value} must be >= 1")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed} must be >= 0")
    if args.algo == "qtable" and args.iterations is not None:
        raise ValueError("--iterations does not apply to qtable (use --episodes)")
    if args.algo not in ("il", "ril") and (args.demos or args.num_demos):
        raise ValueError("--demos and --num-demos apply to il and ril only")
    if args.algo != "ril" and args.variant is not None:
        raise ValueError("--variant applies to ril only")
    if args.algo == "il" and args.episodes is not None:
        raise ValueError("--episodes does not apply to il (use --num-demos or --iterations)")


def _tensorboard(directory: str | None):
    if directory is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from None
    return SummaryWriter(directory)


def run_train(args: argparse.Namespace) -> int:
    _check_counts(args)
    world = load_world(args)
    out = Path(args.out)
    check_writable(out / "config.json" if out.is_dir() else out)
    import torch
    from tqdm import tqdm

    from rilnav.agents.api import DEFAULT_NUM_DEMOS, resolve_device, train
    from rilnav.demos import load as load_demos

    torch.set_num_threads(1)
    resolve_device(args.device)
    demos = load_demos(args.demos) if args.demos else None
    if demos is not None and demos.config != world:
        raise ValueError(f"{args.demos} was recorded in another world than the one given (--config/--layout)")
    writer = _tensorboard(args.tensorboard)
    algo_config = None
    if args.algo == "ril" and args.variant is not None:
        from rilnav.agents.ril import RILConfig

        algo_config = RILConfig(variant=args.variant)
    learns_online = args.algo in ("rl", "ril")
    total = args.episodes or (1000 if learns_online and args.iterations is None else None)
    with tqdm(total=total, unit="episode", disable=args.no_progress or not learns_online, file=sys.stderr) as bar:
        def progress(log) -> None:
            bar.set_postfix(success=f"{log.successes / max(log.episodes, 1):.2f}", loss=f"{log.last_loss:.4f}",
                            updates=log.updates, refresh=False)
            bar.update(min(log.episodes, bar.total or log.episodes) - bar.n)
            if writer is not None:
                writer.add_scalar("charts/success_rate", log.successes / max(log.episodes, 1), log.transitions)
                writer.add_scalar("losses/td_loss", log.last_loss, log.transitions)

        policy = train(args.algo, world, episodes=args.episodes, iterations=args.iterations, demos=demos,
                       num_demos=args.num_demos or DEFAULT_NUM_DEMOS, seed=args.seed, device=args.device,
                       algo_config=algo_config, callback=progress)
    if writer is not None:
        writer.close()
    policy.save(out)
    summary = ", ".join(f"{key} {value:.4g}" if isinstance(value, float) else f"{key} {value}"
                        for key, value in policy.metrics.items() if not isinstance(value, (dict, list)))
    print(f"trained {args.algo} ({summary}); saved to {out}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    if args.test_maps < 1:
        raise ValueError(f"--test-maps {args.test_maps} must be >= 1")
    if args.json:
        check_writable(args.json)
    import torch

    from rilnav.agents.policies import load
    from rilnav.evaluate import evaluate

    torch.set_num_threads(1)
    policy = load(args.run_dir)
    result = evaluate(policy, policy.world, n_maps=args.test_maps).to_dict()
    print(f"{policy.algo} run {args.run_dir} on {args.test_maps} test maps")
    for key in METRIC_KEYS:
        value = result[key]
        shown = "-" if value is None else (f"{value:.4f}" if isinstance(value, float) else str(value))
        print(f"  {key:22s} {shown}")
    if args.json:
        with atomic_write(args.json) as file:
            file.write((json.dumps(result, indent=2) + "\n").encode())
    return 0
