"""Learner quality: DQN after 1,000 training episodes and BC from 2,000 expert demonstrations, on the 500
fixed test maps of the default world (egocentric observations), per seed and the median.

    .venv/bin/python benchmarks/learner_quality.py [--algos rl il] [--seeds 0 1 2 3 4] [--obs-mode egocentric]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import rilnav
from rilnav import GridNavConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["rl", "il"], choices=["rl", "il"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--obs-mode", default="egocentric", choices=["grid", "egocentric"])
    parser.add_argument("--episodes", type=int, default=1000, help="DQN training episodes")
    parser.add_argument("--num-demos", type=int, default=2000, help="BC expert demonstrations")
    args = parser.parse_args()
    torch.set_num_threads(1)
    world = GridNavConfig(obs_mode=args.obs_mode)
    for algo in args.algos:
        rates = []
        for seed in args.seeds:
            start = time.perf_counter()
            policy = rilnav.train(algo, world, episodes=args.episodes if algo == "rl" else None,
                                  num_demos=args.num_demos if algo in ("il", "ril") else None, seed=seed)
            seconds = time.perf_counter() - start
            r = rilnav.evaluate(policy, world)
            rates.append(r.success_rate)
            print(f"{algo} seed {seed}: success {r.success_rate:.3f} collision {r.collision_rate:.3f} "
                  f"timeout {r.timeout_rate:.3f} reward {r.average_reward:+.3f} (trained in {seconds:.0f} s; "
                  f"{policy.metrics})", flush=True)
        print(f"{algo} median success over seeds {args.seeds}: {statistics.median(rates):.3f}", flush=True)


if __name__ == "__main__":
    main()
