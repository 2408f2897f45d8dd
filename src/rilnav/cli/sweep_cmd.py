"""`rilnav sweep`, `rilnav results export`, `rilnav report` and `rilnav reproduce`: the paper's experiments."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from tqdm import tqdm

from rilnav.agents import registry
from rilnav.atomic import check_writable, make_folder
from rilnav.cli.main import help_line
from rilnav.cli.world import add_world_options, load_learning_world
from rilnav.env.config import GridNavConfig
from rilnav.experiments.backends import check_backend, cores
from rilnav.experiments.leaderboard import build_leaderboard
from rilnav.experiments.report import build_report
from rilnav.experiments.store import ResultsStore
from rilnav.experiments.suite import suite_worlds
from rilnav.experiments.sweep import AXES, SWEEPS, SweepConfig, check_memory, parse_range, run_sweeps

DEFAULT_DB = "out/results.db"


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    sweep = subparsers.add_parser("sweep", help=help_line("sweep"))
    sweep.add_argument("sweep", choices=SWEEPS,
                       help="the x axis: training episodes, gradient updates or demonstrations")
    sweep.add_argument("--range", metavar="START:STOP:STEP", help="x values (default: the paper's axis)")
    sweep.add_argument("--db", default=DEFAULT_DB, metavar="FILE", help=f"results database (default {DEFAULT_DB})")
    _add_run_options(sweep)
    sweep.set_defaults(run=run_sweep_command)

    results = subparsers.add_parser("results", help=help_line("results"))
    results_commands = results.add_subparsers(title="results commands", metavar="COMMAND", required=True)
    export = results_commands.add_parser("export", help="write a results database's rows as CSV")
    export.add_argument("db", metavar="FILE", help="results database")
    export.add_argument("--csv", required=True, metavar="OUT", help="CSV file to write")
    export.set_defaults(run=run_export_command)

    report = subparsers.add_parser("report", help=help_line("report"))
    report.add_argument("db", metavar="FILE", help="results database")
    report.add_argument("--out", required=True, metavar="DIR", help="folder for the figures and REPORT.md")
    report.set_defaults(run=run_report_command)

    reproduce = subparsers.add_parser("reproduce", help=help_line("reproduce"))
    reproduce.add_argument("--out", metavar="DIR",
                           help="folder for results.db and the report (default out/reproduce; --quick: "
                                "out/reproduce-quick)")
    _add_run_options(reproduce)
    reproduce.set_defaults(run=run_reproduce_command)


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    add_world_options(parser, env=False)
    parser.add_argument("--quick", action="store_true",
                        help="2 seeds, 3 points per axis, 200 test maps, small budgets (a smoke run)")
    parser.add_argument("--seeds", type=int, help="training seeds per point (default 5; --quick: 2)")
    parser.add_argument("--test-maps", type=int, help="fixed test maps (default 500; --quick: 200)")
    parser.add_argument("--algos", nargs="+", metavar="ALGO",
                        help="the algorithms to run, each on a sweep its registry entry allows ("
                             + "; ".join(f"{sweep}: {' '.join(_allowed(sweep))}" for sweep in SWEEPS)
                             + "); default: the paper's ("
                             + ", ".join(f"{sweep} {' '.join(AXES[sweep].algos)}" for sweep in SWEEPS) + ")")
    parser.add_argument("--backend", default="process", choices=("process", "ray"),
                        help="process: a local process pool (default); ray: Ray tasks")
    parser.add_argument("--workers", type=int, default=0, help="processes or Ray CPUs (default: one per core)")
    parser.add_argument("--address", help="Ray cluster to use (auto, or ray://host:port); default: a local Ray")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _configs(args: argparse.Namespace, sweeps: tuple[str, ...], xs: tuple[int, ...] = ()) -> list:
    for name in ("seeds", "test_maps"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value} must be >= 1")
    if args.workers < 0:
        raise ValueError(f"--workers {args.workers} must be >= 0")
    given = {name: getattr(args, name) for name in ("seeds", "test_maps") if getattr(args, name) is not None}
    if xs:
        given["xs"] = xs
    make = SweepConfig.for_quick if args.quick else SweepConfig
    return [make(sweep, **given, algos=algos) for sweep, algos in _algos(args.algos, sweeps).items()]


def _allowed(sweep: str) -> tuple[str, ...]:
    """The algorithms whose registry entry allows this sweep."""
    return tuple(name for name in registry.names() if sweep in registry.get(name).sweep_axes)


def _algos(chosen: list[str] | None, sweeps: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """sweep -> the `--algos` it runs: all of them for one sweep (`SweepConfig` refuses one that does not apply);
    for several (`reproduce`), those each sweep allows, refusing a name none allows or a sweep left with none."""
    chosen = tuple(dict.fromkeys(chosen or ()))
    if not chosen or len(sweeps) == 1:
        return {sweep: chosen for sweep in sweeps}

    runnable = [name for name in registry.names() if set(registry.get(name).sweep_axes) & set(sweeps)]
    for name in chosen:
        if name not in runnable:
            known = "runs on none of these sweeps" if name in registry.names() else "is unknown"
            raise ValueError(f"--algos {name} {known}: allowed {', '.join(runnable)}")
    per_sweep = {sweep: tuple(name for name in chosen if name in _allowed(sweep)) for sweep in sweeps}
    for sweep, algos in per_sweep.items():
        if not algos:
            raise ValueError(f"--algos {' '.join(chosen)} leaves the {sweep} sweep with no algorithm (it allows "
                             f"{', '.join(_allowed(sweep))})")
    return per_sweep


def _checked_world(args: argparse.Namespace) -> GridNavConfig:
    """The world, after the backend is checked: everything that can be refused is, before a file is made."""
    world = load_learning_world(args)
    check_backend(args.backend, args.address)
    return world


def _check_memory(args: argparse.Namespace, configs: list, world: GridNavConfig) -> None:
    """The sweeps' memory, with as many tasks at once as there will be workers here, before any file is made."""
    tasks = sum(config.seeds for config in configs)
    local = args.backend == "process" or args.address is None  # (a Ray cluster's workers have their own memory)
    check_memory(world, configs, min(tasks, args.workers or cores()) if local else 1)


def _run(args: argparse.Namespace, configs: list, db: Path, world: GridNavConfig) -> int:
    make_folder(db.parent, "--db's folder")
    check_writable(db)

    torch.set_num_threads(1)
    names = ", ".join(config.sweep for config in configs)
    print(f"rilnav: sweep(s) {names}, {configs[0].seeds} seed(s), {configs[0].test_maps} test maps, "
          f"backend {args.backend}, results in {db}", file=sys.stderr)
    bars = []

    def progress(update) -> None:
        if not bars:  # made on the first report, when the number of cells is known
            bars.append(tqdm(total=update.cells_total, initial=update.cells_done, unit="cell",
                             disable=args.no_progress, file=sys.stderr))
        bar = bars[0]
        bar.n = update.cells_done
        if update.sweep is not None:
            shown = ", ".join(map(str, update.seeds))
            bar.set_postfix_str(f"{update.sweep} seed{'s' if len(update.seeds) > 1 else ''} {shown} done",
                                refresh=False)
        bar.refresh()

    try:
        written = run_sweeps(world, configs, db, args.backend, args.workers, args.address, progress)
    finally:
        for bar in bars:
            bar.close()
    print(f"wrote {written} row(s) to {db}", file=sys.stderr)
    return 0


def run_sweep_command(args: argparse.Namespace) -> int:
    xs = parse_range(args.range) if args.range is not None else ()
    configs = _configs(args, (args.sweep,), xs)
    world = _checked_world(args)
    _check_memory(args, configs, world)
    return _run(args, configs, Path(args.db), world)


def run_export_command(args: argparse.Namespace) -> int:
    count = ResultsStore(args.db, create=False).export_csv(args.csv)
    print(f"wrote {count} row(s) to {args.csv}", file=sys.stderr)
    return 0


def run_report_command(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    store = ResultsStore(args.db, create=False)
    suite = bool(suite_worlds(store))
    paths = []
    if not suite or any(not sweep.startswith("suite:") for sweep in store.sweep_configs()):
        paths += build_report(args.db, out)  # the paper's sweeps
    if suite:  # the suite's worlds: the leaderboard
        paths += build_leaderboard(args.db, out, command=f"rilnav report {args.db} --out {args.out}")
    print(f"wrote {len(paths)} file(s) to {out}: {paths[-1]}", file=sys.stderr)
    return 0


def run_reproduce_command(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    out = Path(args.out or ("out/reproduce-quick" if args.quick else "out/reproduce"))
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    configs = _configs(args, SWEEPS)
    world = _checked_world(args)
    _check_memory(args, configs, world)
    make_folder(out, "--out")
    _run(args, configs, out / "results.db", world)
    paths = build_report(out / "results.db", out)
    print(f"wrote {len(paths)} file(s) to {out} ({out / 'REPORT.md'}) in {time.perf_counter() - start:.0f} s",
          file=sys.stderr)
    return 0
