"""`rilnav demos collect` and `rilnav demos info`."""

from __future__ import annotations

import argparse
import json
import math
import sys

from tqdm import tqdm

from rilnav import demos
from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, load_learning_world
from rilnav.demos_minari import export_minari, import_minari
from rilnav.expert.collect import collect
from rilnav.seeds import DATASET_STRIDE, MAX_DATASET_SEED


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demos", help=help_line("demos"))
    commands = parser.add_subparsers(title="demos commands", metavar="COMMAND", required=True)

    collect = commands.add_parser("collect", help="record the expert planner on training maps")
    add_world_options(collect)
    collect.add_argument("--episodes", type=int, required=True, help="episodes to keep")
    collect.add_argument("--out", required=True, metavar="FILE", help="demonstrations file to write (.npz)")
    collect.add_argument("--seed", type=int, default=0,
                         help=f"dataset seed 0..{MAX_DATASET_SEED} (which training maps)")
    collect.add_argument("--include-failures", action="store_true", help="keep failed episodes too")
    collect.add_argument("--no-progress", action="store_true", help="no progress bar")
    collect.set_defaults(run=run_collect)

    info = commands.add_parser("info", help="summarise a demonstrations file")
    info.add_argument("file", help="demonstrations file (.npz)")
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    info.set_defaults(run=run_info)

    export = commands.add_parser("export", help="write a demonstrations file as a Minari dataset (Farama format)")
    export.add_argument("file", help="demonstrations file (.npz)")
    export.add_argument("--minari", required=True, metavar="DATASET_ID",
                        help="Minari dataset id to create, e.g. rilnav/gridnav-expert-v0 (in MINARI_DATASETS_PATH)")
    export.add_argument("--author", help="dataset author")
    export.add_argument("--description", help="dataset description")
    export.set_defaults(run=run_export)

    import_ = commands.add_parser("import", help="read a Minari dataset of rilnav's env into a demonstrations file")
    import_.add_argument("dataset", metavar="DATASET_ID", help="Minari dataset id (or the dataset's folder)")
    import_.add_argument("--out", required=True, metavar="FILE", help="demonstrations file to write (.npz)")
    import_.set_defaults(run=run_import)


def run_collect(args: argparse.Namespace) -> int:
    if not 1 <= args.episodes <= DATASET_STRIDE:
        raise ValueError(f"--episodes {args.episodes} is out of range: allowed 1..{DATASET_STRIDE} (the training "
                         "maps of one dataset seed)")
    if not 0 <= args.seed <= MAX_DATASET_SEED:
        raise ValueError(f"--seed {args.seed} is out of range: allowed 0..{MAX_DATASET_SEED}")
    config = load_learning_world(args)
    if config.demonstrations is not None:
        raise ValueError(f"--world {args.world} takes its demonstrations from {config.demonstrations.path}: there "
                         "is nothing to collect (`rilnav demos info` summarises that file)")
    config.require_expert("collecting demonstrations")
    who = "expert" if getattr(config, "demonstrator", "expert") == "expert" else f"{config.demonstrator} demonstrator"
    demos.check_writable(args.out)
    with tqdm(total=args.episodes, unit="episode", disable=args.no_progress, file=sys.stderr) as bar:
        def progress(kept: int, attempted: int, successes: int) -> None:
            bar.set_postfix(attempted=attempted, success=f"{successes / attempted:.3f}", refresh=False)
            bar.update(kept - bar.n)

        data = collect(config, args.episodes, seed=args.seed,
                       include_failures=args.include_failures, progress=progress)
    path = demos.save(data, args.out)
    summary = data.summary()
    print(f"wrote {summary['episodes']} episodes, {summary['transitions']} transitions to {path} "
          f"({who} success {summary['success_rate']:.3f} over {summary['attempts']} attempts)")
    return 0


def _json_ready(value: object) -> object:
    return None if isinstance(value, float) and math.isnan(value) else value


def run_info(args: argparse.Namespace) -> int:
    summary = demos.load(args.file).summary()
    if args.json:
        print(json.dumps({key: _json_ready(value) for key, value in summary.items()}, indent=2))
        return 0
    print(f"file            {args.file}")
    for key in ("episodes", "transitions", "attempts"):
        print(f"{key:15s} {summary[key]}")
    for key in ("success_rate", "collision_rate", "mean_length"):
        print(f"{key:15s} {summary[key]:.4f}")
    print(f"obs_mode        {summary['obs_mode']}")
    config = {key: value for key, value in summary["config"].items() if key != "layout"}  # (a world's fields)
    print("config          " + ", ".join(f"{key}={value}" for key, value in config.items()))
    if summary["config"].get("layout"):
        print("layout\n" + summary["config"]["layout"].strip())
    return 0


def run_export(args: argparse.Namespace) -> int:
    data = demos.load(args.file)
    dataset = export_minari(data, args.minari, author=args.author, description=args.description)
    print(f"wrote Minari dataset {args.minari} ({data.n_episodes} episodes, {data.n_transitions} steps) "
          f"to {getattr(dataset.spec, 'data_path', 'the Minari datasets folder')}")
    return 0


def run_import(args: argparse.Namespace) -> int:
    demos.check_writable(args.out)
    data = import_minari(args.dataset)
    path = demos.save(data, args.out)
    print(f"wrote {data.n_episodes} episodes, {data.n_transitions} transitions from {args.dataset} to {path}")
    return 0
