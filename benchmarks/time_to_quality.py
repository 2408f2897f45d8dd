"""Time to quality: wall-clock seconds rilnav's DQN and Stable-Baselines3's DQN need to reach a success
(`--target`, 0.90) on the same 500 fixed test maps of a suite world (`--world`: `default`, `minigrid-8x8`, ...),
trained on the same training maps of each seed, with the same network (an MLP of `DQNConfig().hidden`, rilnav's
default width) and one torch thread.

Both trainers are evaluated greedily on the 500 test maps every `--every` seconds of training time; the clock
is paused while they are evaluated, so only training counts. A run stops at its first checkpoint at or above
`--target` success, or at its time limit. Per seed the script prints the time each needed (None: not reached
within the limit) and SB3's success at rilnav's time; then the medians and the ratio of the medians.

SB3's hyper-parameters are `SB3_CONFIGS[--sb3-config]`; `--tune` runs every named configuration on the
given seeds first and prints how each did (that is how the default was chosen: docs/BENCHMARKS.md).
rilnav runs its defaults (`DQNConfig()`: 16 envs, replay ratio 0.5, Double DQN, mirror augmentation where the
world has mirrors) with the world file's `[algorithm]` settings and, as `RILNAV_CONFIGS` names, the same at SB3's
replay ratio 0.25; the ratio is printed for each. SB3 plays the world's own env (`sb3_reference.WorldVecEnv`:
one env started on the seed's first training map; its 16-env configuration only in `default`).

    .venv/bin/python benchmarks/time_to_quality.py [--world default] [--seeds 0 1 2 3 4] [--every 5]
        [--target 0.90] [--rilnav-limit 150] [--sb3-limit 400] [--sb3-config NAME] [--rilnav-configs NAME ...]
        [--tune] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import gymnasium
import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_reference import SB3Greedy, WorldVecEnv

from rilnav.agents.base.overrides import Overrides
from rilnav.agents.dqn.dqn import DQNConfig, greedy_actions, train_dqn
from rilnav.evaluate import run_episodes
from rilnav.policy import RandomPolicy
from rilnav.worlds import catalog
from rilnav.worlds.catalog import NamedWorld

ENV_ID = "rilnav/GridNav-v0"
"""The default world's Gymnasium id: SB3's 16-env configuration plays it (in `default` only)."""
TEST_MAPS = 500
STEPS = 10_000_000
"""SB3's `total_timesteps` (never reached: runs stop at the target or the time limit); its exploration
fraction is set so that epsilon decays over the configuration's `decay_steps` env steps."""

RILNAV_LIKE = dict(n_envs=1, learning_rate=1e-3, buffer_size=50_000, learning_starts=1_000, batch_size=128,
                   gamma=0.9, target_update_interval=400, decay_steps=2_500, train_freq=4, gradient_steps=1)
"""rilnav's DQN settings translated to SB3 (gamma 0.9, batch 128, buffer 50k, epsilon over 2,500 steps, a
target copy every 100 updates), at SB3's usual replay ratio 0.25."""

SB3_CONFIGS: dict[str, dict] = {
    # The issue's first probe: SB3's usual Atari-like settings scaled down.
    "probe": dict(n_envs=1, learning_rate=5e-4, buffer_size=100_000, learning_starts=1_000, batch_size=64,
                  gamma=0.99, target_update_interval=1_000, decay_steps=20_000, train_freq=4, gradient_steps=1),
    "rilnav-like": RILNAV_LIKE,
    # One update per env step, a target copy every 100 updates.
    "rilnav-like-ratio1": {**RILNAV_LIKE, "target_update_interval": 100, "train_freq": 1},
    # 16 envs as rilnav collects, 4 updates per vector step (ratio 0.25), a target copy every 100 updates.
    "rilnav-like-16envs": {**RILNAV_LIKE, "n_envs": 16, "train_freq": 1, "gradient_steps": 4},
    # rilnav's replay ratio 2 (two updates per env step, a target copy every 100 updates): SB3's best setting on
    # MiniGrid 8x8 in benchmarks/sb3_reference.py.
    "rilnav-like-ratio2": {**RILNAV_LIKE, "target_update_interval": 50, "train_freq": 1, "gradient_steps": 2},
    # SB3's default discount.
    "rilnav-like-gamma0.99": {**RILNAV_LIKE, "gamma": 0.99},
    # A slower epsilon decay (10,000 steps) and a smaller step size.
    "rilnav-like-slow": {**RILNAV_LIKE, "learning_rate": 5e-4, "decay_steps": 10_000},
}
DEFAULT_SB3 = "rilnav-like"

RILNAV_CONFIGS: dict[str, dict] = {
    "default": {},  # DQNConfig() as shipped: replay ratio 0.5 since 2026-12-25 (2 before)
    "ratio0.25": dict(replay_ratio=0.25),  # SB3's replay ratio (train_freq 4, gradient_steps 1)
}


class Clock:
    """Training wall time, paused while a checkpoint is evaluated."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.paused = 0.0

    def now(self) -> float:
        return time.perf_counter() - self.start - self.paused

    def pause(self, work: Callable[[], float]) -> float:
        began = time.perf_counter()
        result = work()
        self.paused += time.perf_counter() - began
        return result


class Checkpoints:
    """Evaluates at every `every` seconds of training time; says when to stop."""

    def __init__(self, evaluate: Callable[[], float], every: float, limit: float, target: float) -> None:
        self.evaluate, self.every, self.limit, self.target = evaluate, every, limit, target
        self.clock = Clock()
        self.curve: list[tuple[float, float]] = []
        self.reached: float | None = None

    def tick(self) -> bool:
        """Called during training; False when training should stop."""
        now = self.clock.now()
        if now < self.every * (len(self.curve) + 1):
            return True
        at = self.every * (len(self.curve) + 1)
        success = self.clock.pause(self.evaluate)
        self.curve.append((at, success))
        if success >= self.target and self.reached is None:
            self.reached = at
        return self.reached is None and at < self.limit


def test_success(named: NamedWorld, policy) -> float:
    """Greedy success rate on the world's 500 fixed test maps."""
    world = named.test_world
    return float(run_episodes(policy, world, world.seeds.test(TEST_MAPS)).success.mean())


class _Greedy:
    def __init__(self, act: Callable[[np.ndarray], np.ndarray]) -> None:
        self.act = act


def run_rilnav(named: NamedWorld, seed: int, every: float, limit: float, target: float, name: str) -> Checkpoints:
    """rilnav's DQN with `RILNAV_CONFIGS[name]` over the world file's `[algorithm]`, stopped by the checkpoints."""
    device = torch.device("cpu")
    state: dict = {}
    checkpoints = Checkpoints(lambda: test_success(named, _Greedy(lambda obs: greedy_actions(state["net"], obs,
                                                                                              device))),
                              every, limit, target)

    def on_step(run) -> None:
        state["net"] = run.q_net

    config = DQNConfig(episodes=None, iterations=10**9, check_learning=False, **RILNAV_CONFIGS[name])
    config = Overrides.from_table(named.algorithm, f"{named.name}'s [algorithm]").apply("rl", config)
    train_dqn(named.world, config, seed=seed, on_step=on_step, callback=lambda log: checkpoints.tick())
    return checkpoints


class _Tick(BaseCallback):
    def __init__(self, checkpoints: Checkpoints) -> None:
        super().__init__()
        self.checkpoints = checkpoints

    def _on_step(self) -> bool:
        return self.checkpoints.tick()


def run_sb3(named: NamedWorld, seed: int, every: float, limit: float, target: float, name: str) -> Checkpoints:
    """SB3's DQN with configuration `name`, on the world's env started on the seed's training maps."""
    settings = dict(SB3_CONFIGS[name])
    n_envs, decay_steps = settings.pop("n_envs"), settings.pop("decay_steps")
    first_map = int(named.world.seeds.train(1, seed)[0])
    if n_envs == 1:
        env = WorldVecEnv(named.world, first_map)
    else:  # (the default world's Gymnasium env; `main` allows it there only)
        env = DummyVecEnv([lambda: gymnasium.make(ENV_ID, obs_mode="egocentric") for _ in range(n_envs)])
        env.seed(first_map)  # env i starts on training map i of the seed
    model = DQN("MlpPolicy", env, policy_kwargs=dict(net_arch=list(DQNConfig().hidden)),
                exploration_initial_eps=1.0, exploration_final_eps=0.05, exploration_fraction=decay_steps / STEPS,
                seed=seed, device="cpu", **settings)
    policy = SB3Greedy(model, env) if n_envs == 1 else _Greedy(lambda obs: sb3_greedy(model, obs))
    checkpoints = Checkpoints(lambda: test_success(named, policy), every, limit, target)
    model.learn(total_timesteps=STEPS, callback=_Tick(checkpoints))
    return checkpoints


def sb3_greedy(model: DQN, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return model.q_net(torch.as_tensor(obs)).argmax(dim=1).numpy()


def success_at(curve: list[tuple[float, float]], at: float | None) -> float | None:
    """The success of a run's last checkpoint at or before time `at`."""
    if at is None:
        return None
    earlier = [success for t, success in curve if t <= at + 1e-9]
    return earlier[-1] if earlier else None


def median_time(times: list[float | None], limit: float) -> tuple[float, bool]:
    """Median time to target; a run that never reached it counts as its limit (so the median is a lower
    bound then, flagged by the second value)."""
    values = [limit if t is None else t for t in times]
    return statistics.median(values), any(t is None for t in times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="default", help="a suite world (rilnav worlds lists them)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--every", type=float, default=5.0, help="seconds of training between evaluations")
    parser.add_argument("--target", type=float, default=0.90)
    parser.add_argument("--rilnav-limit", type=float, default=150.0)
    parser.add_argument("--sb3-limit", type=float, default=400.0)
    parser.add_argument("--sb3-config", default=DEFAULT_SB3, choices=sorted(SB3_CONFIGS))
    parser.add_argument("--rilnav-configs", nargs="+", default=list(RILNAV_CONFIGS), choices=sorted(RILNAV_CONFIGS))
    parser.add_argument("--tune", action="store_true", help="run every SB3 configuration (no rilnav runs)")
    parser.add_argument("--json", help="write the curves here")
    args = parser.parse_args()
    named = catalog.get(args.world)
    wide = [name for name in ([*SB3_CONFIGS] if args.tune else [args.sb3_config]) if SB3_CONFIGS[name]["n_envs"] > 1]
    if wide and args.world != "default":
        parser.error(f"SB3 configuration {wide[0]} plays several envs: only in the default world")
    torch.set_num_threads(1)
    test_success(named, RandomPolicy(n_actions=int(named.world.action_space.n)))  # compile before any clock starts
    results: dict = {"args": vars(args), "runs": []}
    ours_names = [] if args.tune else args.rilnav_configs
    theirs_names = sorted(SB3_CONFIGS) if args.tune else [args.sb3_config]
    limits = {**{f"rilnav:{n}": args.rilnav_limit for n in ours_names},
              **{f"sb3:{n}": args.sb3_limit for n in theirs_names}}
    for seed in args.seeds:
        row: dict = {"seed": seed}
        runs = [(f"rilnav:{n}", lambda n=n: run_rilnav(named, seed, args.every, args.rilnav_limit, args.target, n))
                for n in ours_names]
        runs += [(f"sb3:{n}", lambda n=n: run_sb3(named, seed, args.every, args.sb3_limit, args.target, n))
                 for n in theirs_names]
        for key, run in runs:
            checkpoints = run()
            row[key] = {"reached": checkpoints.reached, "curve": checkpoints.curve}
            print(f"seed {seed}: {key} reached {args.target} at {checkpoints.reached} s (limit {limits[key]:.0f} s; "
                  f"best {max(s for _, s in checkpoints.curve):.3f})", flush=True)
        for key in limits:
            if key.startswith("sb3:") and ours_names:
                at = row[f"rilnav:{ours_names[0]}"]["reached"]
                row[key]["success_at_rilnav_time"] = success_at(row[key]["curve"], at)
                print(f"seed {seed}: {key} success at rilnav:{ours_names[0]}'s time ({at} s): "
                      f"{row[key]['success_at_rilnav_time']}", flush=True)
        results["runs"].append(row)
    for key, limit in limits.items():
        middle, censored = median_time([run[key]["reached"] for run in results["runs"]], limit)
        results[f"median:{key}"] = middle
        print(f"{key}: median time to {args.target} over seeds {args.seeds}: {'>=' if censored else ''}{middle:.0f} s")
    for ours in ours_names:
        for theirs in theirs_names:
            ratio = results[f"median:sb3:{theirs}"] / results[f"median:rilnav:{ours}"]
            print(f"ratio sb3:{theirs} / rilnav:{ours} (median times): {ratio:.2f}x (issue 32's target: >= 2x)")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(results, out, indent=1)


if __name__ == "__main__":
    main()
