"""The networks' width as a measured choice: success on the test maps and training wall time of DQN (`rl`) and
behaviour cloning (`il`) at several layer widths, over several seeds, on several worlds.

Each (world, learner, width) trains `--seeds` seeds (DQN's seeds together, `rilnav.agents.api.train_group`, as
`rilnav compare` trains them) with the learner's defaults except the width and the world's budget below, and plays
them on `--test-maps` fixed test maps. Printed: mean success with a 95% Student-t interval over seeds, the
training seconds per seed (the group's wall time divided by its seeds), and the network's parameter count.

Budgets: `default` and `rooms` and MiniGrid 8x8 (rilnav's native Dynamic-Obstacles) are trained at the budgets
below (DQN: episodes, or gradient updates with the discount and replay ratio at which DQN learns in `rooms`, see
`WORLDS`; BC: 2,000 demonstrations). The grid-observation case (`default-grid`) measures the CNN encoders' linear
layer (the last width).

    .venv/bin/python benchmarks/network_width.py [--worlds default rooms minigrid-8x8 default-grid]
        [--widths 64,64 128,128 256,256] [--seeds 5] [--test-maps 300] [--learners rl il] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from rilnav import GridNavConfig
from rilnav.agents.api import train_group
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.config import DQNConfig
from rilnav.evaluate import run_episodes
from rilnav.experiments.stats import summarise
from rilnav.expert.collect import collect
from rilnav.worlds import as_world, catalog

WORLDS = {
    "default": (lambda: catalog.get("default").world, {}),
    "rooms": (lambda: catalog.get("rooms").world,
              {"episodes": None, "iterations": 25_000, "gamma": 0.99, "replay_ratio": 0.25}),
    "minigrid-8x8": (lambda: as_world("rilnav/DynamicObstacles-8x8-v0"), {}),
    "default-grid": (lambda: as_world(GridNavConfig(obs_mode="grid")), {}),
}
"""name -> (the world, DQN's settings besides the width: `rooms` needs a longer horizon and budget to learn)."""
DEMONSTRATIONS = 2000


def measure(world, learner: str, hidden: tuple[int, ...], seeds: int, test_maps: int, dqn: dict,
            demos: list) -> dict:
    """Train `seeds` seeds of `learner` at width `hidden`; their test success and training seconds."""
    if learner == "rl":
        config = DQNConfig(**{**dqn, "hidden": hidden, "check_learning": False})
        given = None
    else:
        config = BCConfig(hidden=hidden, check_learning=False)
        given = demos
    start = time.perf_counter()
    policies = train_group(learner, world, list(range(seeds)), algo_config=config, demos=given)
    seconds = (time.perf_counter() - start) / seeds
    maps = world.seeds.test(test_maps)
    success = [float(run_episodes(policy, world, maps).summary().success_rate) for policy in policies]
    parameters = sum(p.numel() for p in QNetwork(world, hidden).parameters())
    return {"success": summarise(success, (0.0, 1.0)), "per_seed": success, "seconds_per_seed": seconds,
            "parameters": parameters}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["default", "rooms", "minigrid-8x8", "default-grid"],
                        choices=list(WORLDS))
    parser.add_argument("--widths", nargs="+", default=["64,64", "128,128", "256,256"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--test-maps", type=int, default=300)
    parser.add_argument("--learners", nargs="+", default=["rl", "il"], choices=["rl", "il"])
    parser.add_argument("--json", metavar="OUT")
    args = parser.parse_args()
    torch.set_num_threads(1)
    widths = [tuple(int(w) for w in text.split(",")) for text in args.widths]
    results: dict = {}
    for name in args.worlds:
        make, dqn = WORLDS[name]
        world = make()
        demos = [collect(world, DEMONSTRATIONS, seed=seed) for seed in range(args.seeds)] if "il" in args.learners \
            else None
        for learner in args.learners:
            for hidden in widths:
                key = f"{name} {learner} {'-'.join(map(str, hidden))}"
                row = measure(world, learner, hidden, args.seeds, args.test_maps, dqn, demos)
                results[key] = row
                s = row["success"]
                low, high = (f"{s['ci_low']:.3f}", f"{s['ci_high']:.3f}") if s["ci_low"] is not None else ("-", "-")
                print(f"{key:28s} success {s['mean']:.3f} [{low}, {high}]  {row['seconds_per_seed']:7.1f} s/seed  "
                      f"{row['parameters']:7d} parameters  per seed {np.round(row['per_seed'], 3).tolist()}",
                      flush=True)
                if args.json:
                    Path(args.json).write_text(json.dumps({"seeds": args.seeds, "test_maps": args.test_maps,
                                                           "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
