"""MiniGrid Dynamic-Obstacles expert quality: success, collision and timeout rates and mean episode length of
rilnav.expert.minigrid_planner on seeded episodes (seeds 0..N-1) of each size; `--risk-first` measures the
variant that plans around every cell a ball can reach next step before the walls-only shortest path.

    .venv/bin/python benchmarks/minigrid_expert.py [--episodes 1000] [--sizes 5x5 6x6 8x8 16x16] [--risk-first]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid ids)

from rilnav.expert.minigrid_planner import DynamicObstaclesExpert

SIZES = ("5x5", "6x6", "8x8", "16x16")


@dataclass
class Result:
    """Outcome counts over the episodes of one size."""

    successes: int = 0
    collisions: int = 0
    timeouts: int = 0
    steps: int = 0
    seconds: float = 0.0


def run_size(size: str, episodes: int, risk_first: bool = False) -> Result:
    """Run the expert on seeds 0..episodes-1 of one Dynamic-Obstacles size."""
    env = gym.make(f"MiniGrid-Dynamic-Obstacles-{size}-v0")
    expert, result, start = DynamicObstaclesExpert(risk_first), Result(), time.perf_counter()
    for seed in range(episodes):
        env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            _, reward, terminated, truncated, _ = env.step(int(expert.act_envs([env])[0]))
            result.steps += 1
        if terminated and reward > 0:
            result.successes += 1
        elif terminated:
            result.collisions += 1
        else:
            result.timeouts += 1
    env.close()
    result.seconds = time.perf_counter() - start
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="seeded episodes per size")
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=SIZES)
    parser.add_argument("--risk-first", action="store_true", help="plan around the balls' reach first")
    args = parser.parse_args()
    print(f"{'env':36s} {'success':>8s} {'collision':>10s} {'timeout':>8s} {'mean length':>12s} {'seconds':>8s}")
    for size in args.sizes:
        r = run_size(size, args.episodes, args.risk_first)
        n = args.episodes
        print(f"{'MiniGrid-Dynamic-Obstacles-' + size + '-v0':36s} {r.successes / n:8.3f} {r.collisions / n:10.3f} "
              f"{r.timeouts / n:8.3f} {r.steps / n:12.2f} {r.seconds:8.1f}")


if __name__ == "__main__":
    main()
