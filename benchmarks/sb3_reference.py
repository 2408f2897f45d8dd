"""rilnav's DQN against Stable-Baselines3's DQN at equal env steps, on the suite's worlds: success on the same
test maps at each env-step checkpoint (a learning curve per seed), paired by map, and the training seconds each
took to reach SB3's final success.

rilnav's DQN runs with its defaults and the world file's `[algorithm]` settings (what the suite trains), one
seed alone on one core, as `rilnav train rl` does. Its curve comes from one run per seed: `Snapshots` on env
steps, each point bit-identical to a run stopped at that budget (with `exploration_fraction`, whose schedule
depends on the budget, a run of its own for each checkpoint).

SB3's DQN runs on the same world's own env: one env (SB3's usual setup), started on the seed's first training
map and playing that env's next maps, its observations scaled from the space's bounds as rilnav's networks
scale them. The RL Baselines3 Zoo publishes no DQN hyper-parameters for these worlds: its hyperparams/dqn.yml
has Atari and the classic-control tasks. So SB3 runs every configuration in `SB3_CONFIGS`, a small search
stated here:
- two of the Zoo's tuned settings for discrete-action MLP tasks, CartPole-v1's and LunarLander-v3's (its
  Acrobot-v1 settings are LunarLander's; MountainCar-v0's were left out to save time);
- rilnav's own settings translated to SB3, at rilnav's replay ratio 2 and at SB3's usual 0.25.
SB3's reference on a world is the configuration with the best mean success at the last checkpoint, chosen on
the test maps themselves, so the search favours SB3. Every configuration's epsilon decays over a fixed count
of env steps, so its checkpoints too are runs stopped there, as rilnav's are. Training seconds exclude the
checkpoint evaluations. Runs share the machine `--workers` at a time, so the seconds are comparable within one
run of this script, not as a speed benchmark.

    .venv/bin/python benchmarks/sb3_reference.py [--worlds default minigrid-8x8 minigrid-16x16]
        [--seeds 0 1 2] [--checkpoints 5000 10000 20000 40000] [--test-maps 500] [--configs ...] [--workers 2]
        [--json OUT] [--plot OUT.png]
    .venv/bin/python benchmarks/sb3_reference.py --configs --variant g99:gamma=0.99 ...   # rilnav variants only
    .venv/bin/python benchmarks/sb3_reference.py --replot RUN.json --plot OUT.png   # the figure of an earlier run
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from rilnav.agents.base.networks import QNetwork, input_scale
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.overrides import Overrides
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Snapshots, train_dqn
from rilnav.evaluate import run_episodes
from rilnav.experiments.paired import paired_difference, score_table
from rilnav.worlds import World, catalog

ZOO_CARTPOLE = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1_000, gamma=0.99,
                    target_update_interval=10, train_freq=256, gradient_steps=128, decay_steps=8_000,
                    exploration_final_eps=0.04, net_arch=[256, 256])
"""The Zoo's CartPole-v1 (exploration_fraction 0.16 of its 50,000 steps: 8,000)."""
ZOO_LUNAR = dict(learning_rate=6.3e-4, batch_size=128, buffer_size=50_000, learning_starts=0, gamma=0.99,
                 target_update_interval=250, train_freq=4, gradient_steps=-1, decay_steps=12_000,
                 exploration_final_eps=0.1, net_arch=[256, 256])
"""The Zoo's LunarLander-v3 (exploration_fraction 0.12 of its 100,000 steps: 12,000)."""
RILNAV_LIKE = dict(learning_rate=1e-3, batch_size=128, buffer_size=50_000, learning_starts=1_000, gamma=0.9,
                   target_update_interval=50, train_freq=1, gradient_steps=2, decay_steps=2_500,
                   exploration_final_eps=0.05, net_arch=[128, 128])
"""rilnav's DQNConfig() in SB3's terms: two updates per env step, a target copy every 100 updates (SB3 counts
`target_update_interval` in env steps)."""
RILNAV_LIKE_QUARTER = {**RILNAV_LIKE, "train_freq": 4, "gradient_steps": 1, "target_update_interval": 400}
"""The same at SB3's usual replay ratio 0.25: the fastest of SB3's settings to 0.90 on `default`
(benchmarks/time_to_quality.py --tune, docs/BENCHMARKS.md "Time to 0.90 success")."""
SB3_CONFIGS = {"zoo-cartpole": ZOO_CARTPOLE, "zoo-lunarlander": ZOO_LUNAR, "rilnav-like": RILNAV_LIKE,
               "rilnav-like-ratio0.25": RILNAV_LIKE_QUARTER}
RILNAV = "rilnav"


class WorldVecEnv(VecEnv):
    """One env of a rilnav world as SB3's VecEnv. The world's env autoresets on the step after a done; that
    step only resets, so it is taken here and SB3 sees the next episode's first observation at once."""

    def __init__(self, world: World, first_map: int) -> None:
        self.envs, self.first_map = world.vector_env(1), int(first_map)
        self.scale = input_scale(world.observation_space) if len(world.observation_shape) == 1 else None
        space = world.observation_space
        if self.scale is not None:
            space = spaces.Box(space.low * self.scale, space.high * self.scale, space.shape, np.float32)
        self.render_mode = None
        super().__init__(1, space, world.action_space)
        self.actions = np.zeros(1, dtype=np.int64)

    def _seen(self, obs: np.ndarray) -> np.ndarray:
        return obs.astype(np.float32) * self.scale if self.scale is not None else obs

    def reset(self) -> np.ndarray:
        obs, _ = self.envs.reset(seed=[self.first_map])
        return self._seen(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions, dtype=np.int64).reshape(1)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.envs.step(self.actions)
        done = terminated | truncated
        infos = [{}]
        if done[0]:
            infos[0] = {"terminal_observation": self._seen(obs)[0], "is_success": bool(info["success"][0]),
                        "TimeLimit.truncated": bool(truncated[0] and not terminated[0])}
            obs, *_ = self.envs.step(self.actions)
        return self._seen(obs), reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False]


class SB3Greedy:
    """SB3's Q-network, greedy, as a rilnav policy: it sees observations as its training env showed them."""

    def __init__(self, model: DQN, env: WorldVecEnv) -> None:
        self.model, self.env = model, env

    def act(self, observations: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.model.q_net(torch.as_tensor(self.env._seen(observations))).argmax(dim=1).numpy()


@dataclass(frozen=True)
class Task:
    world: str
    seed: int
    learner: str
    """"rilnav", "rilnav:NAME" for a `--variant`, or "sb3:NAME" for `SB3_CONFIGS[NAME]`."""
    checkpoints: tuple[int, ...]
    test_maps: int
    settings: tuple[str, ...] = ()
    """A variant's `--set`-style DQN settings (FIELD=VALUE), over the world file's."""


def _test(named, task: Task, policy) -> dict:
    return run_episodes(policy, named.test_world, named.test_world.seeds.test(task.test_maps)).to_dict()


def run_rilnav(named, task: Task) -> list[dict]:
    world = named.world
    config = DQNConfig(episodes=None, env_steps=max(task.checkpoints), check_learning=False)
    overrides = Overrides.from_table(named.algorithm, f"{named.name}'s [algorithm]")
    config = overrides.merged(Overrides.from_settings(task.settings, "rl")).apply("rl", config)
    snapshots = Snapshots("transitions", task.checkpoints)
    if config.exploration_fraction is None:
        train_dqn(world, config, seed=task.seed, snapshots=snapshots)
    else:  # epsilon's schedule is a share of the budget: a run of its own for each checkpoint
        for budget in task.checkpoints:
            network, log = train_dqn(world, replace(config, env_steps=budget), seed=task.seed)
            snapshots.taken[budget] = network.state_dict(), log
    points = []
    for budget in task.checkpoints:
        state, log = snapshots.taken[budget]
        network = QNetwork(world, config.hidden)
        network.load_state_dict(state)
        policy = DQNPolicy(network, world, config.to_dict(), task.seed)
        points.append({"env_steps": budget, "transitions": log.transitions, "seconds": log.seconds,
                       "outcomes": _test(named, task, policy)})
    return points


class _Checkpoints(BaseCallback):
    """Evaluates the model at each env-step checkpoint, its clock paused meanwhile."""

    def __init__(self, named, task: Task, env: WorldVecEnv) -> None:
        super().__init__()
        self.named, self.task, self.env = named, task, env
        self.points: list[dict] = []
        self.start, self.paused = time.perf_counter(), 0.0

    def _on_step(self) -> bool:
        due = self.task.checkpoints[len(self.points)]
        if self.num_timesteps >= due:
            seconds = time.perf_counter() - self.start - self.paused
            began = time.perf_counter()
            outcomes = _test(self.named, self.task, SB3Greedy(self.model, self.env))
            self.paused += time.perf_counter() - began
            self.points.append({"env_steps": due, "transitions": self.num_timesteps, "seconds": seconds,
                                "outcomes": outcomes})
        return len(self.points) < len(self.task.checkpoints)


def run_sb3(named, task: Task) -> list[dict]:
    settings = dict(SB3_CONFIGS[task.learner.split(":", 1)[1]])
    decay, arch = settings.pop("decay_steps"), settings.pop("net_arch")
    steps = max(task.checkpoints)
    env = WorldVecEnv(named.world, named.world.seeds.train(1, task.seed)[0])
    model = DQN("MlpPolicy", env, exploration_initial_eps=1.0, exploration_fraction=min(decay / steps, 1.0),
                max_grad_norm=10, policy_kwargs={"net_arch": arch}, seed=task.seed, device="cpu", verbose=0,
                **settings)
    callback = _Checkpoints(named, task, env)
    model.learn(total_timesteps=steps + 1, callback=callback)
    return callback.points


def run_task(task: Task) -> tuple[Task, list[dict], float]:
    torch.set_num_threads(1)
    named = catalog.get(task.world)
    clock = time.perf_counter()
    points = run_rilnav(named, task) if task.learner.split(":")[0] == RILNAV else run_sb3(named, task)
    return task, points, time.perf_counter() - clock


def success(points: list[dict]) -> list[float]:
    return [point["outcomes"]["success"].count("1") / len(point["outcomes"]["success"]) for point in points]


def first_reaching(points: list[dict], level: float) -> float | None:
    """Training seconds at the first checkpoint whose success is at least `level` (None: never)."""
    for point, value in zip(points, success(points), strict=True):
        if value >= level - 1e-9:
            return point["seconds"]
    return None


def report(world: str, runs: dict[tuple[str, int], list[dict]], seeds: list[int], checkpoints: tuple[int, ...]
           ) -> dict:
    """One world's table (printed) and figures: mean success per learner and checkpoint, the best SB3
    configuration, rilnav minus it paired by map, and the seconds to SB3's final success."""
    learners = sorted({learner for learner, _ in runs})
    mean = {learner: [statistics.mean(success(runs[learner, seed])[k] for seed in seeds)
                      for k in range(len(checkpoints))] for learner in learners}
    sb3 = [learner for learner in learners if learner.startswith("sb3:")]
    ours = [RILNAV, *(learner for learner in learners if learner.startswith(RILNAV + ":"))]
    # rilnav's DQN against SB3's best configuration; without SB3 runs, each variant against rilnav's defaults
    best = max(sb3, key=lambda learner: mean[learner][-1]) if sb3 else RILNAV
    pairs = [(RILNAV, best)] if sb3 else [(variant, RILNAV) for variant in ours[1:]]
    shown = ours + sb3
    against = f"; SB3's best configuration: {best}" if sb3 else ""
    print(f"\n### {world} (seeds {seeds}; success on the same test maps{against})\n")
    print("| env steps | " + " | ".join(shown) + " | " + " | ".join(f"{a} - {b}, paired [95% CI]" for a, b in pairs)
          + " |")
    print("|---:" * (len(shown) + len(pairs) + 1) + "|")
    differences: dict[str, list] = {f"{a} - {b}": [] for a, b in pairs}
    for k, steps in enumerate(checkpoints):
        cells = []
        for a, b in pairs:
            tables = [score_table([runs[name, seed][k]["outcomes"] for seed in seeds], "success_rate")
                      for name in (a, b)]
            difference = paired_difference(*tables, "success_rate")
            differences[f"{a} - {b}"].append(difference.to_dict())
            interval = ("" if difference.ci_low is None else
                        f" [{difference.ci_low:+.3f}, {difference.ci_high:+.3f}] {difference.verdict}")
            cells.append(f"{difference.difference:+.3f}{interval}")
        print(f"| {steps:,} | " + " | ".join(f"{mean[name][k]:.3f}" for name in shown) + " | " + " | ".join(cells)
              + " |")
    if not sb3:
        per_seed = {learner: [success(runs[learner, seed]) for seed in seeds] for learner in learners}
        return {"mean_success": mean, "paired": differences, "per_seed_success": per_seed}
    level = mean[best][-1]
    if level == 0:
        print("- SB3's final success is 0: no time to quality")
        level = float("inf")
    times = {learner: [first_reaching(runs[learner, seed], level) for seed in seeds] for learner in (RILNAV, best)}
    for learner, values in times.items():
        listed = ", ".join("-" if t is None else f"{t:.0f}" for t in values)
        print(f"- {learner}: training seconds to SB3's final success {level:.3f}, per seed: {listed}")
    per_seed = {learner: [success(runs[learner, seed]) for seed in seeds] for learner in learners}
    return {"mean_success": mean, "best_sb3": best, "paired": differences, "seconds_to_sb3_final": times,
            "per_seed_success": per_seed,
            "seconds": {learner: [[p["seconds"] for p in runs[learner, seed]] for seed in seeds]
                        for learner in learners}}


def plot(document: dict, path: str) -> None:
    """Success against env steps, one panel per world: each learner's mean over seeds, its seeds as thin lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = document["worlds"]
    figure, axes = plt.subplots(1, len(worlds), figsize=(4.2 * len(worlds), 3.6), dpi=100, squeeze=False)
    for axis, (world, figures) in zip(axes[0], worlds.items(), strict=True):
        steps = document["args"]["checkpoints"]
        others = iter(("C0", "C1", "C2", "C4", "C5", "C6"))
        for learner, curve in sorted(figures["mean_success"].items()):
            colour = "black" if learner == RILNAV else next(others)
            kind, _, variant = learner.partition(":")
            name = "rilnav DQN" if learner == RILNAV else f"{'SB3' if kind == 'sb3' else 'rilnav'} {variant}"
            axis.plot(steps, curve, marker="o", color=colour, linewidth=2 if learner == RILNAV else 1.2, label=name)
            for seed_curve in figures["per_seed_success"][learner]:
                axis.plot(steps, seed_curve, color=colour, linewidth=0.5, alpha=0.35)
        axis.set_xscale("log")
        axis.set_xticks(steps, [f"{step / 1000:g}k" for step in steps])
        axis.minorticks_off()
        axis.set_title(world)
        axis.set_xlabel("env steps")
        axis.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("success on the test maps")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["default", "minigrid-8x8", "minigrid-16x16"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--checkpoints", nargs="+", type=int, default=[5_000, 10_000, 20_000, 40_000])
    parser.add_argument("--test-maps", type=int, default=500)
    parser.add_argument("--configs", nargs="*", default=list(SB3_CONFIGS), choices=list(SB3_CONFIGS),
                        help="SB3's configurations (none: rilnav's variants against its defaults only)")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME:FIELD=VALUE[,FIELD=VALUE]",
                        help="also rilnav's DQN with these settings (e.g. g99:gamma=0.99), as rilnav:NAME")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", help="write every curve and the tables' figures here")
    parser.add_argument("--plot", help="draw the learning curves here (PNG)")
    parser.add_argument("--replot", metavar="RUN.json", help="no runs: draw --plot from this earlier --json")
    args = parser.parse_args()
    if args.replot:
        with open(args.replot) as source:
            plot(json.load(source), args.plot)
        return
    checkpoints = tuple(sorted(set(args.checkpoints)))
    variants = {name: tuple(settings.split(",")) for name, _, settings in
                (text.partition(":") for text in args.variant)}
    learners = [(RILNAV, ()), *((f"{RILNAV}:{name}", settings) for name, settings in variants.items()),
                *((f"sb3:{name}", ()) for name in args.configs)]
    tasks = [Task(world, seed, learner, checkpoints, args.test_maps, settings)
             for world in args.worlds for learner, settings in learners for seed in args.seeds]
    tasks.sort(key=lambda task: not task.learner.startswith(RILNAV))  # rilnav's runs are the dearest: first
    runs: dict[str, dict] = {world: {} for world in args.worlds}
    clock = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for done in as_completed([pool.submit(run_task, task) for task in tasks]):
            task, points, seconds = done.result()
            runs[task.world][task.learner, task.seed] = points
            print(f"{task.world} seed {task.seed} {task.learner}: success "
                  + ", ".join(f"{value:.3f}" for value in success(points)) + f" ({seconds:.0f} s)", flush=True)
    document = {"args": vars(args), "seconds": time.perf_counter() - clock, "worlds": {}}
    for world in args.worlds:
        document["worlds"][world] = report(world, runs[world], args.seeds, checkpoints)
        document["worlds"][world]["curves"] = {f"{learner} seed {seed}": points
                                               for (learner, seed), points in runs[world].items()}
    print(f"\n{time.perf_counter() - clock:.0f} s in all")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(document, out)
    if args.plot:
        plot(document, args.plot)


if __name__ == "__main__":
    main()
