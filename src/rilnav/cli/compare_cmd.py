"""`rilnav compare`: the main job (RL vs IL vs RIL, with the expert and a random policy, over seeds)."""

from __future__ import annotations

import argparse
import sys
from contextlib import nullcontext
from pathlib import Path

import torch

from rilnav.agents import registry
from rilnav.agents.registry import RIL
from rilnav.agents.ril.ril import VARIANTS
from rilnav.atomic import check_writable, make_folder
from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, hyper_parameters, load_learning_world
from rilnav.experiments.compare import CompareConfig, check_memory, run_compare, write_outputs
from rilnav.experiments.compare_report import format_table, paired_lines
from rilnav.experiments.progress import Board


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    compare = subparsers.add_parser("compare", help=help_line("compare"))
    add_world_options(compare)
    compare.add_argument("--quick", action="store_true", help="1 seed, small budgets (a smoke run, about 30 s)")
    compare.add_argument("--seeds", type=int, help="training seeds (default 5; --quick: 1)")
    compare.add_argument("--episodes", type=int, help="RL training episodes (default 1000; --quick: 150)")
    compare.add_argument("--updates", type=int,
                         help="cap on every DQN's gradient updates (training stops at whichever of it and --episodes "
                              "comes first; default: none)")
    compare.add_argument("--env-steps", type=int,
                         help="every DQN's env transitions, the same for every online learner (without --episodes "
                              "it is the budget; with it, whichever comes first)")
    compare.add_argument("--num-demos", type=int, help="expert demonstrations for IL (default 2000; --quick: 300)")
    compare.add_argument("--test-maps", type=int, default=500, help="fixed test maps (default 500)")
    compare.add_argument("--variant", choices=VARIANTS, help="RIL variant (default: the better measured)")
    compare.add_argument("--small-validation", action="store_true",
                         help="RIL's validation-map work (fine-tuning, DAgger, gate) at --quick's sizes, for slow "
                              "worlds (docs/cli.md)")
    compare.add_argument("--gate-study", action="store_true",
                         help="also play the oracle gate between RIL's parts and the parts with a gate fitted by the "
                              "other method (CEM) on the test maps (analysis; costly: docs/algorithms.md)")
    compare.add_argument("--no-learning-check", action="store_true",
                         help="keep a DQN or BC that learned nothing as a row (by default an error, exit 2)")
    compare.add_argument("--algos", nargs="+", metavar="ALGO",
                         help=f"the learners to train, of {' '.join(registry.learners())} (default: "
                         f"{' '.join(registry.default_learners())})")
    compare.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                         help="a hyper-parameter of every learner that has that part (dqn.hidden=[64,64], "
                              "bc.hidden=[64,64]) or of one learner (ril.dagger_rounds=1); repeatable; over a world "
                              "file's [algorithm] (docs/cli.md, \"Hyper-parameters\")")
    compare.add_argument("--workers", type=int, default=0, help="processes for the seeds (default: one per core)")
    compare.add_argument("--out", default="out/compare", metavar="DIR", help="output folder (default out/compare)")
    compare.add_argument("--json", metavar="FILE", help="also write the JSON results here")
    compare.add_argument("--no-progress", action="store_true",
                         help="no live progress lines (by default one per worker: its seeds, learner, episodes and "
                              "time left)")
    compare.set_defaults(run=run_compare_command)


def run_compare_command(args: argparse.Namespace) -> int:
    given = {name: getattr(args, name) for name in ("seeds", "episodes", "updates", "env_steps", "num_demos")
             if getattr(args, name) is not None}
    for name, value in given.items():
        if value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value} must be >= 1")
    if args.env_steps is not None and args.episodes is None:
        given["episodes"] = None
    extra = {"test_maps": args.test_maps, "variant": args.variant, "workers": args.workers,
             "small_validation": args.small_validation, "check_learning": not args.no_learning_check,
             "gate_study": args.gate_study,
             "algos": tuple(args.algos or ()), "hyper_parameters": hyper_parameters(args, None).tables, **given}
    config = CompareConfig.for_quick(**extra) if args.quick else CompareConfig(**extra)
    world = load_learning_world(args)
    check_memory(world, config)
    out = Path(args.out)
    if args.json:
        check_writable(args.json)
    make_folder(out, "--out")
    check_writable(out / "compare.json")

    torch.set_num_threads(1)
    budget = ", ".join(f"{value} {name}" for name, value in (("episodes", config.episodes), ("updates", config.updates),
                                                             ("env steps", config.env_steps)) if value is not None)
    print(f"rilnav compare: {config.seeds} seed(s), RL {budget}, IL {config.num_demos} "
          f"demonstrations, {config.test_maps} test maps", file=sys.stderr)

    with Board(sys.stderr) if not args.no_progress else nullcontext() as board:
        def progress(row: dict) -> None:
            shown = ", ".join(f"{name} {metrics['success_rate']:.3f}" for name, metrics in row["metrics"].items())
            line = f"  seed {row['seed']} done in {row['seconds']['total']:.0f} s: success {shown}"
            board.say(line) if board is not None else print(line, file=sys.stderr)

        document = run_compare(world, config, out, progress=progress, board=board)
    paths = write_outputs(document, out, args.json)
    print(format_table(document["results"]))
    print("\n".join(paired_lines([pair for pair in document["paired"] if pair["subject"] == RIL])))
    print(f"wrote {', '.join(str(p) for p in paths.values())} in {document['seconds']:.0f} s")
    return 0
