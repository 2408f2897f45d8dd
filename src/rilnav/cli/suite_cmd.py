"""`rilnav worlds` (the named worlds) and `rilnav suite` (every learner on every named world, into a results
database; `rilnav report` on it writes the leaderboard)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from rilnav.atomic import check_writable, make_folder
from rilnav.cli.main import help_line
from rilnav.experiments.backends import backend_session, check_backend
from rilnav.experiments.compare import check_memory
from rilnav.experiments.suite import SuiteConfig, load_worlds, run_suite
from rilnav.worlds import catalog

DEFAULT_DB = "out/suite.db"


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    worlds = subparsers.add_parser("worlds", help=help_line("worlds"))
    worlds.set_defaults(run=run_worlds_command)

    suite = subparsers.add_parser("suite", help=help_line("suite"))
    suite.add_argument("--worlds", nargs="+", metavar="WORLD",
                       help="named worlds or world files (default: all; --quick: default crowded rooms-blind "
                            "transfer)")
    suite.add_argument("--algos", nargs="+", metavar="ALGO",
                       help="learners (default: the registry's default learners, those rilnav compare runs)")
    suite.add_argument("--seeds", type=int, help="training seeds per world (default 5; --quick: 1)")
    suite.add_argument("--test-maps", type=int, help="fixed test maps per world (default 500; --quick: 200)")
    suite.add_argument("--episodes", type=int,
                       help="DQN training episodes in worlds without a [budget] (default 1000; --quick: 150)")
    suite.add_argument("--updates", type=int,
                       help="in worlds without a [budget]: a cap on every DQN's gradient updates, whichever of it "
                            "and --episodes comes first (default 8000; --quick: none)")
    suite.add_argument("--num-demos", type=int, help="demonstrations per seed (default 2000; --quick: 300)")
    suite.add_argument("--ignore-world-budgets", action="store_true",
                       help="--episodes, --updates and --num-demos in every world, not the env steps a world's "
                            "[budget] sets (every shipped world has one)")
    suite.add_argument("--quick", action="store_true",
                       help="1 seed, 200 test maps, compare --quick's budgets, 4 worlds (a smoke run)")
    suite.add_argument("--db", default=DEFAULT_DB, metavar="FILE", help=f"results database (default {DEFAULT_DB})")
    suite.add_argument("--backend", default="process", choices=("process", "ray"),
                       help="process: a local process pool (default); ray: Ray tasks")
    suite.add_argument("--workers", type=int, default=0, help="processes or Ray CPUs (default: one per core)")
    suite.add_argument("--address", help="Ray cluster to use (auto, or host:port); default: a local Ray")
    suite.set_defaults(run=run_suite_command)


def run_worlds_command(args: argparse.Namespace) -> int:
    print(f"{'world':16s} {'expert':>6s}  description")
    for name in catalog.names():
        named = catalog.get(name)
        expert = "-" if named.expert_success is None else f"{named.expert_success:.3f}"
        print(f"{name:16s} {expert:>6s}  {named.description}")
    return 0


def run_suite_command(args: argparse.Namespace) -> int:
    given = {name: getattr(args, name) for name in ("seeds", "test_maps", "episodes", "updates", "num_demos")
             if getattr(args, name) is not None}
    for name, value in given.items():
        if value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value} must be >= 1")
    extra = {"worlds": tuple(args.worlds or ()), "algos": tuple(args.algos or ()), **given,
             "world_budgets": not args.ignore_world_budgets}
    config = SuiteConfig.for_quick(**extra) if args.quick else SuiteConfig(**extra)
    check_backend(args.backend, args.address)
    worlds = load_worlds(config)
    for named in worlds:  # a world too large for this machine is refused before anything is written
        check_memory(named.world, config.compare_config(named, config.trained), group=config.seeds,
                     processes=args.workers or None)
    db = Path(args.db)
    make_folder(db.parent, "--db's folder")
    check_writable(db)

    torch.set_num_threads(1)
    start = time.perf_counter()
    print(f"rilnav suite: {len(worlds)} world(s) ({', '.join(w.name for w in worlds)}), "
          f"{', '.join(config.trained)}, {config.seeds} seed(s), {config.test_maps} test maps, backend "
          f"{args.backend}, results in {db}", file=sys.stderr)

    def progress(finished: int, total: int, rows: list[dict]) -> None:
        shown = ", ".join(f"{row['sweep'].removeprefix('suite:')}/{row['algo']}/{row['seed']} "
                          f"{row['success_rate']:.3f}" for row in rows)
        print(f"  [{finished}/{total} {time.perf_counter() - start:.0f} s] {shown}", file=sys.stderr, flush=True)

    with backend_session(args.backend, args.workers, args.address):
        written = run_suite(config, db, args.backend, args.workers, args.address, progress)
    print(f"wrote {written} row(s) to {db} in {time.perf_counter() - start:.0f} s; the leaderboard: "
          f"rilnav report {db} --out DIR", file=sys.stderr)
    return 0
