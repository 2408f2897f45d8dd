"""Environment throughput: steps/s of rilnav's vector env (several batch sizes) and single env, against
MiniGrid's `MiniGrid-Dynamic-Obstacles-8x8-v0` measured in the same run.

Every figure includes computing observations and auto-resetting finished episodes; actions are drawn
uniformly at random beforehand. Each measurement is repeated and the median is printed.

    .venv/bin/python benchmarks/env_throughput.py [--repeats 5] [--seconds 1.0] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import gymnasium
import numpy as np

import rilnav  # noqa: F401  (registers rilnav/GridNav-v0)

BATCH_SIZES = (1, 64, 1024, 4096)


def _time_loop(step_fn: Callable[[int], None], steps_per_call: int, seconds: float) -> float:
    """Steps/s of `step_fn` called repeatedly for about `seconds` (after a short warm-up)."""
    for i in range(20):
        step_fn(i)
    calls, start = 0, time.perf_counter()
    while True:
        for _ in range(50):
            step_fn(calls)
            calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls * steps_per_call / elapsed


def vector_env(batch: int, seconds: float, copy: bool) -> float:
    env = gymnasium.make_vec("rilnav/GridNav-v0", num_envs=batch, vectorization_mode="vector_entry_point",
                             copy=copy)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, size=(1024, batch))
    rate = _time_loop(lambda i: env.step(actions[i % 1024]), batch, seconds)
    env.close()
    return rate


def single_env(env: gymnasium.Env, seconds: float) -> float:
    env.reset(seed=0)
    n = env.action_space.n
    actions = np.random.default_rng(0).integers(0, n, size=4096).tolist()

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions[i % 4096])
        if terminated or truncated:
            env.reset()

    rate = _time_loop(step, 1, seconds)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds per measurement")
    parser.add_argument("--json", help="also write the medians to this JSON file")
    args = parser.parse_args()

    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    cases: dict[str, Callable[[], float]] = {}
    for batch in BATCH_SIZES:
        cases[f"rilnav vector B={batch}"] = lambda b=batch: vector_env(b, args.seconds, copy=True)
    cases["rilnav vector B=4096 copy=False"] = lambda: vector_env(4096, args.seconds, copy=False)
    cases["rilnav single (gymnasium.make)"] = lambda: single_env(gymnasium.make("rilnav/GridNav-v0"), args.seconds)
    cases["rilnav single (GridNavEnv)"] = lambda: single_env(
        rilnav.env.gym_env.GridNavEnv(), args.seconds)
    cases["minigrid single (gymnasium.make)"] = lambda: single_env(
        gymnasium.make("MiniGrid-Dynamic-Obstacles-8x8-v0"), args.seconds)

    results: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):  # interleave the cases so drifting machine load hits them alike
        for name, run in cases.items():
            results[name].append(run())
    medians = {name: statistics.median(rates) for name, rates in results.items()}
    minigrid_rate = medians["minigrid single (gymnasium.make)"]
    print(f"{'case':36s} {'median steps/s':>15s} {'min':>12s} {'max':>12s} {'x MiniGrid':>11s}")
    for name, rates in results.items():
        print(f"{name:36s} {medians[name]:15,.0f} {min(rates):12,.0f} {max(rates):12,.0f} "
              f"{medians[name] / minigrid_rate:11.1f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as file:
            json.dump({"median_steps_per_second": medians, "repeats": args.repeats}, file, indent=2)


if __name__ == "__main__":
    main()
