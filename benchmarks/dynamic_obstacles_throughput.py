"""Native Dynamic-Obstacles throughput: steps/s of rilnav's native world (`rilnav/DynamicObstacles-<size>-v0`,
MiniGrid's rules on a batched Numba core) against MiniGrid's own env, side by side in one run, and optionally
EnvPool's C++ Dynamic-Obstacles run in another interpreter (EnvPool is not a dependency of rilnav).

Every figure includes the observations (rilnav and MiniGrid: the 147 float32 values of `MiniGridWorld`, MiniGrid's
env through `gymnasium.make` and rilnav's flat-image wrapper) and resetting finished episodes; actions are
uniformly random (0 left, 1 right, 2 forward), drawn beforehand; one thread. The cases are interleaved and
repeated; medians are printed with the min and max, and ratios to MiniGrid's single env of the same size.

    .venv/bin/python benchmarks/dynamic_obstacles_throughput.py [--repeats 3] [--seconds 1.0] [--sizes 8x8 16x16]
        [--batches 256 4096] [--envpool-python /tmp/envpool-venv/bin/python] [--expert-maps 500]

`--expert-maps N` also plays the native expert on N test maps of each size and MiniGrid's planner
(`rilnav.expert.minigrid_planner`) on MiniGrid's env, and prints their success, collision and timeout rates.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
from collections.abc import Callable

import gymnasium
import minigrid  # noqa: F401  (registers the MiniGrid ids)
import numpy as np

from rilnav.rollout import policy_choice, rollout
from rilnav.worlds import make
from rilnav.worlds.minigrid import flat_image

SIZES = ("5x5", "6x6", "8x8", "16x16")
MINIGRID = "MiniGrid single env (gymnasium.make + flat image)"

ENVPOOL_SNIPPET = r"""
import json, sys, time
import numpy as np
import envpool
env_id, num_envs, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
env = envpool.make_gymnasium(env_id, num_envs=num_envs, batch_size=num_envs, num_threads=1, seed=0)
env.reset()
actions = np.random.default_rng(0).integers(0, 3, size=(1024, num_envs)).astype(np.int32)
for i in range(20):
    env.step(actions[i])
calls, start = 0, time.perf_counter()
while True:
    for _ in range(50):
        env.step(actions[calls % 1024])
        calls += 1
    elapsed = time.perf_counter() - start
    if elapsed >= seconds:
        break
print(json.dumps({"steps_per_s": calls * num_envs / elapsed, "version": envpool.__version__}))
"""


def time_loop(step: Callable[[int], None], steps_per_call: int, seconds: float) -> float:
    """Steps/s of `step(i)` called repeatedly for about `seconds`, after a short warm-up."""
    for i in range(20):
        step(i)
    calls, start = 0, time.perf_counter()
    while True:
        for _ in range(50):
            step(calls)
            calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls * steps_per_call / elapsed


def minigrid_single(size: str, seconds: float) -> float:
    """MiniGrid's env as MiniGridWorld makes it: `gymnasium.make` and the flat-image wrapper."""
    env = flat_image(gymnasium.make(f"MiniGrid-Dynamic-Obstacles-{size}-v0"))
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 3, size=4096).tolist()

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions[i % 4096])
        if terminated or truncated:
            env.reset()

    return time_loop(step, 1, seconds)


def native(size: str, batch: int, seconds: float) -> float:
    """The native world's vector env of `batch` envs (NEXT_STEP autoreset, observations copied out)."""
    envs = make(f"rilnav/DynamicObstacles-{size}-v0").vector_env(batch)
    envs.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 3, size=(1024, batch))
    return time_loop(lambda i: envs.step(actions[i % 1024]), batch, seconds)


def envpool(python: str, size: str, batch: int, seconds: float) -> tuple[float | None, str]:
    """EnvPool's steps/s in its own interpreter, or None and why not."""
    try:
        done = subprocess.run([python, "-c", ENVPOOL_SNIPPET, f"MiniGrid-Dynamic-Obstacles-{size}-v0", str(batch),
                               str(seconds)], capture_output=True, text=True, timeout=120 + 10 * seconds,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
    except (OSError, subprocess.TimeoutExpired) as error:
        return None, f"could not run {python}: {error}"
    if done.returncode != 0:
        return None, (done.stderr.strip().splitlines() or ["no output"])[-1]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return float(result["steps_per_s"]), f"envpool {result['version']}"


def summary(values: list[float]) -> str:
    return f"{statistics.median(values):>12,.0f} {min(values):>12,.0f} {max(values):>12,.0f}"


def throughput(args: argparse.Namespace) -> None:
    """The steps/s table: every case of every size, interleaved, `repeats` times."""
    cases: list[tuple[str, str, Callable[[], float | None]]] = []
    notes: set[str] = set()
    for size in args.sizes:
        cases.append((size, MINIGRID, lambda size=size: minigrid_single(size, args.seconds)))
        cases.append((size, "native single env (vector_env(1))", lambda size=size: native(size, 1, args.seconds)))
        for batch in args.batches:
            cases.append((size, f"native batch of {batch}",
                          lambda size=size, batch=batch: native(size, batch, args.seconds)))
        if args.envpool_python:
            for batch in (1, 16):
                def run(size=size, batch=batch) -> float | None:
                    rate, note = envpool(args.envpool_python, size, batch, args.seconds)
                    notes.add(note)
                    return rate
                cases.append((size, f"EnvPool C++ {'single env' if batch == 1 else f'{batch} envs'}, 1 thread",
                              run))
    rates: dict[tuple[str, str], list[float]] = {}
    for repeat in range(args.repeats):
        for size, label, run in cases:
            rate = run()
            if rate is not None:
                rates.setdefault((size, label), []).append(rate)
        print(f"repeat {repeat + 1} of {args.repeats} done", flush=True)
    if not args.envpool_python:
        notes.add("EnvPool not measured (no --envpool-python)")
    print(f"\n{'size':6s} {'case':52s} {'median steps/s':>14s} {'min':>12s} {'max':>12s} {'x MiniGrid':>10s}")
    for size, label, _ in cases:
        values = rates.get((size, label))
        if not values:
            print(f"{size:6s} {label:52s} {'(failed)':>14s}")
            continue
        base = statistics.median(rates[(size, MINIGRID)])
        print(f"{size:6s} {label:52s} {summary(values)} {statistics.median(values) / base:10.1f}")
    for note in sorted(notes):
        print(f"note: {note}")


def expert_quality(maps: int, sizes: list[str]) -> None:
    """The native expert on the native world against MiniGrid's planner on MiniGrid's env, on the same test seeds
    (not the same maps: each world lays out its own map from a seed)."""
    print(f"\n{'world (expert)':44s} {'success':>8s} {'collision':>10s} {'timeout':>8s} {'steps to goal':>13s} "
          f"{'seconds':>8s}")
    for size in sizes:
        for env_id in (f"rilnav/DynamicObstacles-{size}-v0", f"MiniGrid-Dynamic-Obstacles-{size}-v0"):
            world = make(env_id)
            start = time.perf_counter()
            result = rollout(world, world.seeds.test(maps), policy_choice(world.expert())).summary()
            print(f"{env_id:44s} {result.success_rate:8.3f} {result.collision_rate:10.3f} {result.timeout_rate:8.3f} "
                  f"{result.time_to_goal_steps:13.2f} {time.perf_counter() - start:8.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds a measurement")
    parser.add_argument("--sizes", nargs="+", default=["8x8", "16x16"], choices=SIZES)
    parser.add_argument("--batches", nargs="+", type=int, default=[256, 4096])
    parser.add_argument("--envpool-python", help="an interpreter with envpool installed (kept out of rilnav's venv)")
    parser.add_argument("--expert-maps", type=int, default=0, help="also compare the experts on this many maps")
    args = parser.parse_args()
    throughput(args)
    if args.expert_maps:
        expert_quality(args.expert_maps, args.sizes)


if __name__ == "__main__":
    main()
