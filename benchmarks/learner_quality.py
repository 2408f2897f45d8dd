"""Learner quality over seeds: DQN after 1,000 training episodes and BC from 2,000 expert demonstrations, on the
500 fixed test maps of the default world, for each observation mode, per seed; then the median, the minimum
and the spread (max - min) of the success rate. A seed whose training raised `FitFailed` (the learning check:
docs/reliability.md) is printed as FAILED and counted as success 0 in the summary.

    .venv/bin/python benchmarks/learner_quality.py [--algos rl il] [--modes egocentric grid]
        [--seeds 0 1 2 3 4 5 6 7 8 9] [--episodes 1000] [--num-demos 2000] [--bc-loss mse|cross_entropy]
        [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.base.quality import FitFailed
from rilnav.agents.bc.bc import LOSSES, BCConfig


def summary(rates: list[float]) -> dict:
    """Median, minimum, maximum and spread of per-seed success rates."""
    return {"median": statistics.median(rates), "min": min(rates), "max": max(rates),
            "spread": max(rates) - min(rates)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["il", "rl"], choices=["rl", "il"])
    parser.add_argument("--modes", nargs="+", default=["egocentric", "grid"], choices=["egocentric", "grid"])
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--episodes", type=int, default=1000, help="DQN training episodes")
    parser.add_argument("--num-demos", type=int, default=2000, help="BC expert demonstrations")
    parser.add_argument("--bc-loss", default="mse", choices=LOSSES, help="BC's loss (default: mse, the paper's)")
    parser.add_argument("--json", help="also write every row and summary here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results: dict = {"args": vars(args), "rows": [], "summaries": []}
    for mode in args.modes:
        world = GridNavConfig(obs_mode=mode)
        for algo in args.algos:
            rates = []
            for seed in args.seeds:
                start = time.perf_counter()
                budget = {"episodes": args.episodes} if algo == "rl" else {
                    "num_demos": args.num_demos, "algo_config": BCConfig(loss=args.bc_loss)}
                try:
                    policy = rilnav.train(algo, world, seed=seed, **budget)
                except FitFailed as error:
                    print(f"{mode} {algo} seed {seed}: FAILED {error}", flush=True)
                    rates.append(0.0)
                    results["rows"].append({"mode": mode, "algo": algo, "seed": seed, "failed": str(error)})
                    continue
                seconds = time.perf_counter() - start
                r = rilnav.evaluate(policy, world)
                rates.append(r.success_rate)
                row = {"mode": mode, "algo": algo, "seed": seed, "success": r.success_rate,
                       "collision": r.collision_rate, "timeout": r.timeout_rate, "seconds": seconds,
                       "metrics": policy.metrics}
                results["rows"].append(row)
                print(f"{mode} {algo} seed {seed}: success {r.success_rate:.3f} collision {r.collision_rate:.3f} "
                      f"timeout {r.timeout_rate:.3f} (trained in {seconds:.0f} s)", flush=True)
            figures = summary(rates)
            results["summaries"].append({"mode": mode, "algo": algo, "seeds": args.seeds, **figures})
            print(f"{mode} {algo} over seeds {args.seeds}: median {figures['median']:.3f}, min {figures['min']:.3f}, "
                  f"max {figures['max']:.3f}, spread {figures['spread']:.3f}", flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(results, out, indent=1)


if __name__ == "__main__":
    main()
