"""Each world's training budget from learning curves (`rilnav.experiments.budget_curves`): success on validation
maps against env steps for every DQN-family learner (RL, DQfD, SQIL, JSRL), its seeds trained together, and the
budget the rule reads off them, as the `[budget]` line for the world's file.

A task is one (world, learner) with all of its seeds; tasks run `--workers` at a time, the dearest first (the
seconds are comparable within one run of this script, not as a speed benchmark). Each learner gets the same env
steps; DQfD's pre-training updates and JSRL's curriculum episodes on validation maps are listed beside its curve.

    .venv/bin/python benchmarks/world_budgets.py --worlds default rooms [--learners rl dqfd sqil jsrl]
        [--seeds 0 1 2] [--start 5000] [--cap 500000] [--maps 300] [--set FIELD=VALUE ...] [--workers 2]
        [--json OUT] [--plot OUT.png]
    .venv/bin/python benchmarks/world_budgets.py --reread RUN.json [--plot OUT.png]  # an earlier run's tables again
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

from rilnav.experiments.budget_curves import (CAP, DQN_FAMILY, TOLERANCE, chance_success, choose_budget, doubling,
                                              first_learning, learner_curves, lowest_curve, mean_curve, world_budget)
from rilnav.worlds import catalog


def run_task(world: str, learner: str, seeds: tuple[int, ...], checkpoints: tuple[int, ...], maps: int,
             settings: tuple[str, ...]) -> tuple[str, str, dict, float]:
    clock = time.perf_counter()
    runs = learner_curves(catalog.get(world), learner, seeds, checkpoints, maps, settings=settings)
    return world, learner, runs, time.perf_counter() - clock


def report(world: str, curves: dict[str, dict], checkpoints: tuple[int, ...], cap: int, chance: float) -> dict:
    """One world's table (printed): mean success per learner and checkpoint, and the budget chosen."""
    means = {learner: mean_curve(runs) for learner, runs in curves.items()}
    lowest = {learner: lowest_curve(runs) for learner, runs in curves.items()}
    plateau = choose_budget(checkpoints, means, TOLERANCE, cap, chance)
    learning = first_learning(checkpoints, lowest, chance)
    choice = world_budget(checkpoints, means, lowest, TOLERANCE, cap, chance)
    learners = [name for name in DQN_FAMILY if name in means]
    print(f"\n### {world} (mean success over seeds on validation maps; random actions: {chance:.3f})\n")
    print("| env steps | " + " | ".join(learners) + " |")
    print("|---:" * (len(learners) + 1) + "|")
    for k, steps in enumerate(checkpoints):
        print(f"| {steps:,} | " + " | ".join(f"{means[name][k]:.3f}" for name in learners) + " |")
    for learner in learners:
        extras = [run["extra"] for run in curves[learner].values()]
        used = [f"{key.replace('_', ' ')} {', '.join(str(extra[key]) for extra in extras)}"
                for key in ("pretrain_updates", "curriculum_episodes") if any(extra[key] for extra in extras)]
        if used:
            print(f"- {learner} also used, per seed: {'; '.join(used)}")
    steps = {"plateau": plateau.env_steps, "learning": learning, "budget": choice.env_steps}
    named = {key: "none yet" if value is None else f"{value:,} env steps" for key, value in steps.items()}
    print(f"- the best learner's plateau: {named['plateau']}; every learner above chance on every seed first at: "
          f"{'never' if learning is None else named['learning']}")
    print(f"- budget: {named['budget']} ({choice.learner} {choice.success:.3f}; {choice.reason})")
    if choice.env_steps is not None:
        print(f"  [budget]\n  env_steps = {choice.env_steps}")
    return {"mean_success": means, "lowest_success": lowest, "chance": chance, "plateau": plateau.env_steps,
            "learning": learning, "budget": choice.env_steps, "learner": choice.learner, "success": choice.success,
            "reason": choice.reason, "curves": curves}


def plot(document: dict, path: str) -> None:
    """Success against env steps, one panel per world: each learner's mean over seeds, its seeds as thin lines,
    and the chosen budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = document["worlds"]
    steps = document["checkpoints"]
    figure, axes = plt.subplots(1, len(worlds), figsize=(4.2 * len(worlds), 3.6), dpi=100, squeeze=False)
    for axis, (world, figures) in zip(axes[0], worlds.items(), strict=True):
        for colour, learner in zip(("black", "C0", "C1", "C2", "C3", "C4", "C5"), DQN_FAMILY, strict=False):
            if learner not in figures["mean_success"]:
                continue
            axis.plot(steps, figures["mean_success"][learner], marker="o", color=colour, label=learner)
            for run in figures["curves"][learner].values():
                axis.plot(steps, [point["success"] for point in run["points"]], color=colour, linewidth=0.5,
                          alpha=0.35)
        if figures["budget"] is not None:
            axis.axvline(figures["budget"], color="grey", linestyle="--", linewidth=1)
        axis.set_xscale("log")
        axis.set_xticks(steps, [f"{step / 1000:g}k" for step in steps])
        axis.minorticks_off()
        axis.set_title(world)
        axis.set_xlabel("env steps")
        axis.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("success on validation maps")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["default"])
    parser.add_argument("--learners", nargs="+", default=list(DQN_FAMILY), choices=DQN_FAMILY)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--start", type=int, default=5_000, help="the first checkpoint; the next ones double it")
    parser.add_argument("--cap", type=int, default=CAP, help="the last checkpoint and the largest budget")
    parser.add_argument("--maps", type=int, default=300, help="validation maps a checkpoint is scored on")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a DQN setting for every learner, over the world file's (e.g. gamma=0.97)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", help="write every curve and the budgets here")
    parser.add_argument("--plot", help="draw the learning curves here (PNG)")
    parser.add_argument("--reread", metavar="RUN.json",
                        help="no runs: the tables and budgets of this earlier --json again (and --plot, --json)")
    args = parser.parse_args()
    if args.reread:
        with open(args.reread) as source:
            earlier = json.load(source)
        steps, cap = tuple(earlier["checkpoints"]), earlier["args"]["cap"]
        earlier["worlds"] = {world: report(world, figures["curves"], steps, cap, figures["chance"])
                             for world, figures in earlier["worlds"].items()}
        write(earlier, args)
        return
    checkpoints = doubling(args.start, args.cap)
    settings = tuple(f"dqn.{setting}" for setting in args.set)
    tasks = [(world, learner) for learner in args.learners for world in args.worlds]
    tasks.sort(key=lambda task: task[1] == "rl")  # RL, without demonstrations, is the cheapest: last
    curves: dict[str, dict] = {world: {} for world in args.worlds}
    clock = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(run_task, world, learner, tuple(args.seeds), checkpoints, args.maps, settings)
                   for world, learner in tasks]
        for done in as_completed(futures):
            world, learner, runs, seconds = done.result()
            curves[world][learner] = runs
            print(f"{world} {learner}: mean success " + ", ".join(f"{value:.3f}" for value in mean_curve(runs))
                  + f" ({seconds:.0f} s)", flush=True)
    document = {"args": vars(args), "checkpoints": list(checkpoints), "seconds": time.perf_counter() - clock,
                "worlds": {world: report(world, curves[world], checkpoints, args.cap,
                                         chance_success(catalog.get(world), tuple(args.seeds), args.maps))
                           for world in args.worlds}}
    print(f"\n{time.perf_counter() - clock:.0f} s in all")
    write(document, args)


def write(document: dict, args: argparse.Namespace) -> None:
    if args.json:
        with open(args.json, "w") as out:
            json.dump(document, out)
    if args.plot:
        plot(document, args.plot)


if __name__ == "__main__":
    main()
