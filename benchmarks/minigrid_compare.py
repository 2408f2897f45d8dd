"""RL, IL and RIL on MiniGrid's Dynamic-Obstacles (rilnav compare --env ... --small-validation), next to
Stable-Baselines3's DQN given, per seed, exactly the env steps rilnav's DQN took, in the same run and on the
same test maps. Prints one markdown table per size and writes OUT/<size>/sb3.json beside compare.json.

SB3's DQN is configured like rilnav's: a [256, 256] MLP, Adam at 1e-3, batch 128, buffer 50,000, 1,000
learning starts, gamma 0.9, two gradient steps per env step, the target network copied every 100 gradient
steps, epsilon from 1 to 0.05 over the first 2,500 steps, Huber loss, gradient norm 10 (SB3's DQN has no
Double-DQN targets and no mirror augmentation; rilnav's has no symmetries in MiniGrid either).

    .venv/bin/python benchmarks/minigrid_compare.py --sizes 8x8 16x16 --seeds 5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rilnav.experiments.backends import run_tasks
from rilnav.experiments.compare import CompareConfig, run_compare, write_outputs
from rilnav.experiments.compare_report import METRICS, markdown_table
from rilnav.experiments.stats import metric_bounds, summarise
from rilnav.worlds import as_world


class SB3Policy:
    """A trained SB3 model as a rilnav policy (greedy)."""

    def __init__(self, model) -> None:
        self.model = model

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.predict(observations, deterministic=True)[0], dtype=np.int64)


def train_sb3(env_id: str, steps: int, seed: int, test_maps: int) -> dict:
    """SB3 DQN for `steps` env steps on training seeds of dataset `seed`; its metrics on the test maps."""
    import torch
    from stable_baselines3 import DQN

    from rilnav.evaluate import evaluate

    torch.set_num_threads(1)
    world = as_world(env_id)
    env = world.make_env()
    env.reset(seed=int(world.seeds.train(1, seed)[0]))
    model = DQN("MlpPolicy", env, learning_rate=1e-3, buffer_size=50_000, learning_starts=1_000, batch_size=128,
                gamma=0.9, train_freq=1, gradient_steps=2, target_update_interval=50,
                exploration_fraction=min(2_500 / steps, 1.0), exploration_initial_eps=1.0,
                exploration_final_eps=0.05, max_grad_norm=10, policy_kwargs={"net_arch": [256, 256]}, seed=seed,
                device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - start
    metrics = evaluate(SB3Policy(model), world, world.seeds.test(test_maps)).to_dict()
    return {"seed": seed, "steps": steps, "seconds": seconds, "metrics": metrics}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["8x8", "16x16"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--num-demos", type=int, default=500)
    parser.add_argument("--test-maps", type=int, default=500)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="out/minigrid")
    args = parser.parse_args()
    for size in args.sizes:
        env_id = f"MiniGrid-Dynamic-Obstacles-{size}-v0"
        out = Path(args.out) / size
        out.mkdir(parents=True, exist_ok=True)
        config = CompareConfig(seeds=args.seeds, episodes=args.episodes, num_demos=args.num_demos,
                               test_maps=args.test_maps, workers=args.workers, small_validation=True,
                               check_learning=False)  # a failed seed is a row to report here, not an error
        clock = time.perf_counter()
        document = run_compare(as_world(env_id), config, out)
        write_outputs(document, out)
        compare_seconds = time.perf_counter() - clock
        steps = [json.loads((out / "runs" / f"seed{seed}" / "rl" / "metrics.json").read_text())["transitions"]
                 for seed in range(args.seeds)]
        rows: list[dict] = []
        run_tasks(train_sb3, [(env_id, steps[seed], seed, args.test_maps) for seed in range(args.seeds)],
                  rows.append, "process", args.workers)
        rows.sort(key=lambda row: row["seed"])
        results = dict(document["results"])
        results["sb3_dqn"] = {key: summarise([row["metrics"][key] for row in rows], metric_bounds(key))
                              for key in METRICS}
        rl_seconds = [row["seconds"]["rl"] for row in document["per_seed"]]
        summary = {"env": env_id, "compare": vars(args), "steps": steps, "sb3": rows, "results": results,
                   "rl_train_seconds": rl_seconds, "compare_seconds": compare_seconds}
        (out / "sb3.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        print(f"## {env_id}: {args.seeds} seeds, {args.test_maps} test maps, RL {args.episodes} episodes "
              f"(env steps per seed {steps}), IL {args.num_demos} demonstrations")
        print(markdown_table(results))
        print(f"training seconds per seed: rilnav DQN {np.median(rl_seconds):.0f} (median), SB3 DQN "
              f"{np.median([row['seconds'] for row in rows]):.0f}; compare took {compare_seconds:.0f} s\n")


if __name__ == "__main__":
    main()
