"""`rilnav train ALGO` (any registered algorithm) and `rilnav eval RUN_DIR`."""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import signal
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from rilnav.agents import registry
from rilnav.agents.api import DEFAULT_NUM_DEMOS, load, resolve_device, train
from rilnav.agents.base.needs import check_training, evaluation_needs
from rilnav.agents.dqn.training_checkpoint import CHECKPOINT_FILE, Checkpointer, checkpoint_job, load_checkpoint
from rilnav.agents.ril.ril import DQN_PHASE, VARIANTS
from rilnav.atomic import atomic_write, check_writable, make_folder
from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, hyper_parameters, load_learning_world
from rilnav.demos import load as load_demos
from rilnav.evaluate import evaluate
from rilnav.expert.collect import collect
from rilnav.memory import require_memory
from rilnav.rollout import METRIC_KEYS
from rilnav.seeds import MAX_DATASET_SEED, RANGE_SIZE


def _listed(names: tuple[str, ...]) -> str:
    return ", ".join(names)


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    summaries = "; ".join(f"{name}: {registry.get(name).summary}" for name in registry.names())
    train = subparsers.add_parser("train", help=help_line("train"),
                                  description=f"Train a registered algorithm. {summaries}.")
    train.add_argument("algo", metavar="ALGO", choices=registry.names(),
                       help=f"a registered algorithm: {_listed(registry.names())}")
    train.add_argument("--out", metavar="RUN_DIR", help="run directory to write (required unless --resume)")
    add_world_options(train)
    train.add_argument("--episodes", type=int, help=f"training episodes ({_listed(registry.applies_to('episodes'))})")
    train.add_argument("--iterations", type=int,
                       help=f"gradient updates ({_listed(registry.applies_to('iterations'))}; RIL: its RL part)")
    demos = train.add_mutually_exclusive_group()
    demos.add_argument("--demos", metavar="FILE",
                       help=f"demonstrations file for {_listed(registry.demonstration_algorithms())}")
    demos.add_argument("--num-demos", type=int, help="expert episodes to collect for "
                       f"{_listed(registry.demonstration_algorithms())} (default {DEFAULT_NUM_DEMOS})")
    train.add_argument("--variant", choices=VARIANTS,
                       help=f"{_listed(registry.applies_to('variant'))} only: RL and IL trained apart (paper) or IL "
                            "guiding RL (guided); default: the better measured")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="a hyper-parameter of the algorithm's config (FIELD, or SECTION.FIELD for a part: "
                            "dqn.gamma=0.99, bc.hidden=[64,64]); repeatable; docs/cli.md, \"Hyper-parameters\"")
    train.add_argument("--seed", type=int, default=0, help="training seed (also picks the training maps)")
    train.add_argument("--device", default="cpu", choices=("auto", "cpu", "cuda"))
    train.add_argument("--tensorboard", metavar="DIR", help="write TensorBoard scalars here (needs tensorboard)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--no-learning-check", action="store_true",
                       help="save the policy even if it learned nothing (BC at the majority action's accuracy, DQN "
                            "no better than random actions; by default that is an error, exit 2)")
    train.add_argument("--checkpoint-every", type=int, metavar="N",
                       help=f"online learners ({_listed(registry.online_algorithms())}): write "
                            "RUN_DIR/checkpoint.safetensors every N training episodes (Ctrl-C always writes one)")
    train.add_argument("--no-checkpoint-replay", action="store_true",
                       help="online learners: leave the replay buffer out of checkpoints (smaller; a resumed run then "
                            "differs)")
    train.add_argument("--resume", metavar="RUN_DIR",
                       help="online learners: continue the run in RUN_DIR from its checkpoint (world, budgets, seed "
                            "from it)")
    train.set_defaults(run=run_train)

    eval_parser = subparsers.add_parser("eval", help=help_line("eval"))
    eval_parser.add_argument("run_dir", metavar="RUN_DIR")
    eval_parser.add_argument("--test-maps", type=int, default=500, help="number of test maps (default 500)")
    eval_parser.add_argument("--json", metavar="OUT", help="also write the metrics as JSON")
    eval_parser.set_defaults(run=run_eval)


def _flag(name: str) -> str:
    return f"--{name.replace('_', '-')}"


def _check_counts(args: argparse.Namespace) -> None:
    registry.get(args.algo)  # an unknown name: one line listing the registered ones
    for name in ("episodes", "iterations", "num_demos"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value} must be >= 1")
    if not 0 <= args.seed <= MAX_DATASET_SEED:
        raise ValueError(f"--seed {args.seed} is out of range: allowed 0..{MAX_DATASET_SEED}")
    registry.check_applicable(args.algo, {
        name: getattr(args, name) not in (None, False)
        for name in ("episodes", "iterations", "demos", "num_demos", "variant", "tensorboard", "checkpoint_every",
                     "no_checkpoint_replay", "resume")}, spell=_flag)
    if args.tensorboard is not None and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard")
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every {args.checkpoint_every} must be >= 1")
    if args.resume is None and args.out is None:
        raise ValueError("give --out RUN_DIR (or --resume RUN_DIR)")
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise ValueError("--resume writes into its own RUN_DIR: drop --out")
        given = [f"--{name.replace('_', '-')}" for name in ("config", "layout", "env", "episodes", "iterations",
                                                            "tensorboard", "demos", "num_demos", "variant")
                 if getattr(args, name) is not None] + ["--seed"] * (args.seed != 0) + ["--set"] * bool(args.set)
        if given:
            raise ValueError(f"--resume takes the world, budgets and seed from the checkpoint: drop {', '.join(given)}")


def _check_demos_world(args: argparse.Namespace, demos, world) -> None:
    if demos is not None and demos.world != world:
        raise ValueError(f"{args.demos} was recorded in another world ({demos.world.describe()}) than the one given "
                         f"({world.describe()}; see --config/--layout/--env and docs/cli.md)")


def _tensorboard(directory: str | None):
    if directory is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter  # optional dependency: tensorboard
    except ImportError:
        raise ValueError("--tensorboard needs the tensorboard package: pip install tensorboard") from None
    make_folder(directory, "--tensorboard")
    try:
        return SummaryWriter(directory)
    except OSError as error:
        raise ValueError(f"--tensorboard {directory}: cannot write there ({error.strerror})") from None


def _checked_run_dir(out: Path) -> Path:
    """`--out`: a folder (or a new one) whose run files can be written, checked before any training."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    check_writable(out / "config.json" if out.is_dir() else out)
    return out


def run_train(args: argparse.Namespace) -> int:
    _check_counts(args)
    if registry.get(args.algo).online:
        return _run_checkpointed(args)
    world = load_learning_world(args)  # offline learners: seconds, no progress bar, no checkpoints
    config = hyper_parameters(args, args.algo).apply(args.algo, registry.get(args.algo).config_type())
    out = _checked_run_dir(Path(args.out))
    torch.set_num_threads(1)
    resolve_device(args.device)
    demos = load_demos(args.demos) if args.demos else None
    _check_demos_world(args, demos, world)
    policy = train(args.algo, world, episodes=args.episodes, iterations=args.iterations, demos=demos,
                   num_demos=args.num_demos, seed=args.seed, device=args.device,
                   algo_config=_learning_check(config, args))
    policy.save(out)
    _print_trained(args.algo, policy, out)
    return 0


def _learning_check(config, args: argparse.Namespace):
    """`config`, with its learning checks off under `--no-learning-check` (refused for an algorithm without one)."""
    if not args.no_learning_check:
        return config
    if not config.has_learning_check():
        raise ValueError(f"--no-learning-check does not apply to {args.algo} (it has no learning check)")
    return config.unchecked()


def _progress_bar(args: argparse.Namespace, total: int | None, shown: bool, initial: int = 0):
    return tqdm(total=total, initial=initial, unit="episode", disable=args.no_progress or not shown, file=sys.stderr)


def _progress(bar, writer, stop=None):
    """The training callback: progress bar, TensorBoard scalars, and False (stop) once `stop()` says so."""
    def progress(log) -> bool:
        bar.set_postfix(success=f"{log.successes / max(log.episodes, 1):.2f}", loss=f"{log.last_loss:.4f}",
                        updates=log.updates, refresh=False)
        bar.update(min(log.episodes, bar.total or log.episodes) - bar.n)
        if writer is not None:
            writer.add_scalar("charts/success_rate", log.successes / max(log.episodes, 1), log.transitions)
            writer.add_scalar("losses/td_loss", log.last_loss, log.transitions)
        return not (stop is not None and stop())

    return progress


def _print_trained(algo: str, policy, out: Path) -> None:
    summary = ", ".join(f"{key} {value:.4g}" if isinstance(value, float) else f"{key} {value}"
                        for key, value in policy.metrics.items() if not isinstance(value, (dict, list)))
    print(f"trained {algo} ({summary}); saved to {out}")


class _Stop(Exception):
    """Raised by the training callback at the end of a step after Ctrl-C: the run's state is consistent there."""


def _interrupted(algo: str, out: Path, checkpointer, whole: bool) -> int:
    """After Ctrl-C: save the DQN state if it is whole, say where things stand, exit status 130."""
    path = checkpointer.save() if whole else None
    resume = f"resume with: rilnav train {algo} --resume {out}"
    if path is not None:
        message = f"interrupted at episode {checkpointer.run.log.episodes}; checkpoint saved to {path}; {resume}"
    elif (out / CHECKPOINT_FILE).is_file():
        message = f"interrupted; the last checkpoint stays in {out / CHECKPOINT_FILE}; {resume}"
    else:
        message = "interrupted before the first checkpoint"
    sys.stderr.write(f"rilnav: {message}\n")
    return 130


def _demos_job(args: argparse.Namespace, world, seed: int) -> tuple[object, dict]:
    """RIL's demonstrations and how to get them again on resume (the file and its SHA-256, or a collection)."""
    if args.demos:
        path = Path(args.demos).resolve()
        demos = load_demos(path)
        _check_demos_world(args, demos, world)
        return demos, {"demos_file": str(path), "demos_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    num_demos = args.num_demos or DEFAULT_NUM_DEMOS
    return collect(world, num_demos, seed=seed), {"num_demos": num_demos}


def _demos_again(job: dict, world, seed: int):
    if "demos_file" not in job:
        return collect(world, int(job["num_demos"]), seed=seed)
    path = Path(job["demos_file"])
    if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != job.get("demos_sha256"):
        raise ValueError(f"the run's demonstrations {path} are missing or changed since the checkpoint")
    return load_demos(path)


def _run_checkpointed(args: argparse.Namespace) -> int:
    """Online learners (the registry's `online` entries) with checkpoints of their DQN training: every
    --checkpoint-every episodes, and on Ctrl-C (then exit 130); --resume goes on. What comes before the DQN's first
    step (DQfD's pre-training, JSRL's guide) or after its last (RIL's later phases) is redone on resume, from the
    same demonstrations."""
    torch.set_num_threads(1)
    device = resolve_device(args.device)
    entry = registry.get(args.algo)
    out = Path(args.resume or args.out)
    demos = None
    if args.resume is not None:
        if not out.is_dir():
            raise ValueError(f"--resume {out} is a file, not a run directory" if out.exists()
                             else f"--resume {out} does not exist: no training checkpoint to resume from")
        if not (out / CHECKPOINT_FILE).is_file() and (out / "model.safetensors").is_file():
            raise ValueError(f"{out} is a finished run: it has no checkpoint left to resume from")
        world, dqn, seed, run = load_checkpoint(out / CHECKPOINT_FILE, device)
        job = checkpoint_job(out / CHECKPOINT_FILE, registry.online_algorithms())
        if job["algo"] != args.algo:
            raise ValueError(f"{out} holds a {job['algo']} training: resume it with rilnav train {job['algo']}")
        config = dqn
        if entry.demonstrations:
            config = entry.config_type.from_dict(job["config"] if "config" in job else job[job["algo"]])
            demos = _demos_again(job, world, seed)
        print(f"resuming {out} at episode {run.log.episodes} ({run.log.updates} updates)", file=sys.stderr)
    else:
        world, seed, run = load_learning_world(args), args.seed, None
        _checked_run_dir(out)
        job = {"algo": args.algo}
        config = entry.config_type(**({"variant": args.variant} if args.variant else {}))
        config = hyper_parameters(args, args.algo).apply(args.algo, config)
        config = _learning_check(config.with_budgets(args.episodes, args.iterations), args)
        if entry.demonstrations:
            if not args.demos:  # an estimate before collecting, the exact need once the demonstrations exist
                check_training(entry, world, config, num_demos=args.num_demos)
            demos, source = _demos_job(args, world, seed)
            job.update(config=config.to_dict(), **source)
        dqn = config.run_dqn
        check_training(entry, world, config, demos)
    writer = _tensorboard(args.tensorboard)
    make_folder(out, "--out")
    checkpointer = Checkpointer(out / CHECKPOINT_FILE, world, dqn, seed, args.checkpoint_every,
                                replay=not args.no_checkpoint_replay, start_episodes=run.log.episodes if run else 0,
                                job=job)
    state = {"phase": DQN_PHASE, "stop": False}  # (RIL names its phases as they start: `on_phase`)

    def on_interrupt(signum, frame) -> None:
        if state["phase"] == DQN_PHASE and not state["stop"]:
            state["stop"] = True  # DQN: stop at the end of this step, where the state is whole
        else:
            raise KeyboardInterrupt  # any other phase, or a second Ctrl-C: now

    def stop_requested() -> bool:
        if state["stop"]:
            raise _Stop
        return False

    def on_phase(name: str) -> None:
        state["phase"] = name

    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        total = dqn.episodes if dqn.episodes is not None else None
        with _progress_bar(args, total, True, run.log.episodes if run else 0) as bar:
            extra = {"demos": demos, "on_phase": on_phase} if entry.demonstrations else {}
            policy = train(args.algo, world, seed=seed, device=str(device), run=run, on_step=checkpointer,
                           callback=_progress(bar, writer, stop=stop_requested), algo_config=config, **extra)
    except _Stop:  # raised at the end of a DQN step: the state is whole
        return _interrupted(args.algo, out, checkpointer, whole=True)
    except KeyboardInterrupt:  # whole unless it came in the middle of a DQN step (a second Ctrl-C)
        return _interrupted(args.algo, out, checkpointer, whole=state["phase"] != DQN_PHASE)
    finally:
        signal.signal(signal.SIGINT, previous)
        if writer is not None:
            writer.close()
    policy.save(out)
    (out / CHECKPOINT_FILE).unlink(missing_ok=True)  # the run is complete: its run directory replaces it
    _print_trained(args.algo, policy, out)
    return 0


def run_eval(args: argparse.Namespace) -> int:
    if not 1 <= args.test_maps <= RANGE_SIZE:
        raise ValueError(f"--test-maps {args.test_maps} is out of range: allowed 1..{RANGE_SIZE}")
    if args.json:
        check_writable(args.json)
    torch.set_num_threads(1)
    policy = load(args.run_dir)
    require_memory(evaluation_needs(policy, policy.world, args.test_maps, "--test-maps"),
                   f"evaluating on {args.test_maps} test maps")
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
