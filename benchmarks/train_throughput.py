"""Training throughput: rilnav's DQN and behaviour cloning against Stable-Baselines3's `DQN` and the
imitation library's `BC`, measured side by side in one run, on CPU with one torch thread.

DQN: env steps per second including the gradient updates, on the same egocentric env
(`gymnasium.make("rilnav/GridNav-v0", obs_mode="egocentric")` for SB3, the same world for rilnav's native
batched core), the same network (MLP obs->256->256->4), batch 128, 0.25 updates per env step (SB3
`train_freq=4, gradient_steps=1`; rilnav `replay_ratio=0.25`), the same learning_starts, buffer size,
learning rate, gamma, epsilon schedule (linear 1.0 -> 0.05 over 5,000 steps) and target-update period
(every 100 updates). rilnav's targets are Double DQN, one forward pass per update more than SB3's plain DQN
(rilnav has no switch for plain targets). Only the steps after learning starts are timed. rilnav collects
with its default 16 envs stepped together (SB3 with one env); rows with one env and with the old default
replay_ratio 2.0 are printed for information. Each trainer's gradient-update calls are timed too (rilnav's
`rl._update`, SB3's `DQN.train`), which splits its time per env step into the updates and everything else
(collection, replay, bookkeeping). The "arithmetic floor" is the time of one update's matrix products alone
(no activations, loss or optimiser): it bounds what any implementation of the same update can reach.

BC: training samples per second on the same expert demonstrations (egocentric, collected with
`collect_demonstrations`, the same training split), batch 256, a fixed number of batches: rilnav's
`train_bc` (cross-entropy + Adam, and the default mse + SGD; its time includes its per-epoch validation),
imitation's `BC` with an SB3 `ActorCriticPolicy` of `net_arch=[256, 256]` (and, for information, with no
hidden value layers, `net_arch=dict(pi=[256, 256], vf=[])`), and a plain torch loop as a reference. The
last column is the validation agreement with the expert after training, as a check that each one learned.

Each measurement is repeated, the cases interleaved so drifting machine load hits them alike, and the
median is printed.

    .venv/bin/python benchmarks/train_throughput.py [--repeats 3] [--dqn-steps 6000] [--bc-batches 1000]
        [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable

import gymnasium
import numpy as np
import torch
from torch import nn

import rilnav  # noqa: F401  (registers rilnav/GridNav-v0)
from rilnav.agents.base.networks import HIDDEN
from rilnav.agents.bc.bc import BCConfig, accuracy, train_bc
from rilnav.agents.dqn import dqn as rl

N_ACTIONS = 4  # GridNav's actions
from rilnav.agents.dqn.dqn import DQNConfig, TrainingLog, train_dqn
from rilnav.demos import Demonstrations, to_trajectories
from rilnav.env.config import GridNavConfig
from rilnav.env.core import observation_shape
from rilnav.expert.collect import collect_demonstrations

WORLD = GridNavConfig(obs_mode="egocentric")
DQN_BATCH = 128
BC_BATCH = 256
BUFFER_SIZE = 50_000
LEARNING_RATE = 1e-3
GAMMA = 0.9
EPSILON_DECAY_STEPS = 5_000
EPSILON_END = 0.05
TARGET_UPDATE_UPDATES = 100  # rilnav counts gradient updates; SB3 counts env steps (x 4 at 0.25 updates/step)
VALIDATION_FRACTION = 0.1

Result = dict[str, float]  # rate, plus what the table prints beside it


# -- DQN -------------------------------------------------------------------------------------------------


class UpdateTimer:
    """Wraps a trainer's update function and sums the seconds spent inside it (calls after `start()`)."""

    def __init__(self, function: Callable) -> None:
        self.function, self.seconds, self.timing = function, 0.0, False

    def start(self) -> None:
        self.seconds, self.timing = 0.0, True

    def __call__(self, *args, **kwargs):
        if not self.timing:
            return self.function(*args, **kwargs)
        start = time.perf_counter()
        result = self.function(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        return result


def _split(rate_steps: int, seconds: float, update_seconds: float, updates: int) -> Result:
    """The figures every DQN row prints: rate, and the time per env step split into updates and the rest."""
    return {"rate": rate_steps / seconds, "steps": rate_steps, "updates_per_step": updates / rate_steps,
            "update_ms": 1e3 * update_seconds / max(updates, 1),
            "other_us_per_step": 1e6 * (seconds - update_seconds) / rate_steps}


def rilnav_dqn(learning_starts: int, timed_steps: int, replay_ratio: float, num_envs: int, seed: int) -> Result:
    """Env steps/s of `train_dqn` over the steps after learning starts (updates included)."""
    config = DQNConfig(episodes=None, iterations=10**9, num_envs=num_envs, replay_ratio=replay_ratio,
                       batch_size=DQN_BATCH, buffer_size=BUFFER_SIZE, learning_starts=learning_starts,
                       learning_rate=LEARNING_RATE, gamma=GAMMA, target_update_interval=TARGET_UPDATE_UPDATES,
                       epsilon_start=1.0, epsilon_end=EPSILON_END, epsilon_decay_steps=EPSILON_DECAY_STEPS,
                       max_grad_norm=10.0, augment=False)  # SB3 has no mirror augmentation: same work
    marks: dict[str, tuple[float, int, int]] = {}
    timer = UpdateTimer(rl._update)

    def callback(log: TrainingLog) -> bool:
        if log.updates == 0:  # the last callback before the first update is where timing starts
            marks["start"] = (log.seconds, log.transitions, log.updates)
            timer.start()
            return True
        marks["end"] = (log.seconds, log.transitions, log.updates)
        return log.transitions < learning_starts + timed_steps

    rl._update = timer  # train_dqn looks `_update` up in its module on every call
    try:
        train_dqn(WORLD, config, seed=seed, device="cpu", callback=callback)
    finally:
        rl._update = timer.function
    (t0, n0, u0), (t1, n1, u1) = marks["start"], marks["end"]
    return _split(n1 - n0, t1 - t0, timer.seconds, u1 - u0)


def sb3_dqn(learning_starts: int, timed_steps: int, seed: int) -> Result:
    """Env steps/s of SB3's `DQN.learn` over the steps after learning starts (updates included)."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    total = learning_starts + timed_steps

    class StartTimer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.start: float | None = None
            self.start_updates = 0

        def _on_step(self) -> bool:
            if self.num_timesteps == learning_starts:  # SB3 trains once num_timesteps > learning_starts
                self.start = time.perf_counter()
                self.start_updates = self.model._n_updates
                update_timer.start()
            return True

    env = gymnasium.make("rilnav/GridNav-v0", obs_mode="egocentric")
    model = DQN("MlpPolicy", env, learning_rate=LEARNING_RATE, buffer_size=BUFFER_SIZE,
                learning_starts=learning_starts, batch_size=DQN_BATCH, gamma=GAMMA, train_freq=4,
                gradient_steps=1, target_update_interval=4 * TARGET_UPDATE_UPDATES,
                exploration_fraction=EPSILON_DECAY_STEPS / total, exploration_initial_eps=1.0,
                exploration_final_eps=EPSILON_END, max_grad_norm=10.0,
                policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=seed, verbose=0)
    update_timer = UpdateTimer(model.train)
    model.train = update_timer  # learn() calls self.train(...): the instance attribute wins
    timer = StartTimer()
    model.learn(total_timesteps=total, callback=timer)
    end = time.perf_counter()
    steps = model.num_timesteps - learning_starts
    env.close()
    return _split(steps, end - timer.start, update_timer.seconds, model._n_updates - timer.start_updates)


def update_floor(in_features: int, double_dqn: bool, repeats: int = 200) -> Result:
    """Milliseconds of one update's matrix products alone (MLP in->256->256->4, batch 128): the forward
    passes on next_obs (online and target for Double DQN, target only for plain DQN), the forward pass on obs
    and the backward products (weight gradients of all three layers, input gradients of the top two)."""
    generator = torch.Generator().manual_seed(0)
    sizes = [(HIDDEN, in_features), (HIDDEN, HIDDEN), (N_ACTIONS, HIDDEN)]
    weights = [torch.randn(size, generator=generator) * 0.05 for size in sizes]
    biases = [torch.zeros(size[0]) for size in sizes]
    x = torch.rand(DQN_BATCH, in_features, generator=generator)
    passes = 3 if double_dqn else 2

    def products() -> None:
        for _ in range(passes):
            activations = [x]
            for weight, bias in zip(weights, biases, strict=True):
                activations.append(torch.addmm(bias, activations[-1], weight.t()))
        grad = torch.ones(DQN_BATCH, N_ACTIONS)
        for layer in (2, 1, 0):
            grad.t().mm(activations[layer])  # weight gradient
            if layer > 0:
                grad = grad.mm(weights[layer])  # input gradient
    for _ in range(20):
        products()
    start = time.perf_counter()
    for _ in range(repeats):
        products()
    milliseconds = 1e3 * (time.perf_counter() - start) / repeats
    return {"rate": milliseconds, "update_ms": milliseconds}


# -- BC --------------------------------------------------------------------------------------------------


def rilnav_bc(demos: Demonstrations, loss: str, batches: int, seed: int) -> Result:
    config = BCConfig(loss=loss, batch_size=BC_BATCH, max_epochs=10**6, patience=10**6,
                      validation_fraction=VALIDATION_FRACTION)
    network, log = train_bc(demos, config, seed=seed, device="cpu", max_updates=batches)
    _, validation = demos.split(VALIDATION_FRACTION, seed=seed)
    return {"rate": log.samples_seen / log.seconds, "samples": log.samples_seen,
            "accuracy": accuracy(network, validation.observations, validation.actions, torch.device("cpu"))}


def imitation_bc(demos: Demonstrations, batches: int, seed: int, net_arch: list | dict) -> Result:
    """Samples/s of imitation's `BC.train(n_batches=...)` (building BC and its data loader is not timed)."""
    from imitation.algorithms.bc import BC
    from imitation.util import logger as imit_logger
    from stable_baselines3.common.policies import ActorCriticPolicy

    torch.manual_seed(seed)
    train, validation = demos.split(VALIDATION_FRACTION, seed=seed)
    env = gymnasium.make("rilnav/GridNav-v0", obs_mode="egocentric")
    policy = ActorCriticPolicy(env.observation_space, env.action_space,
                               lr_schedule=lambda _: torch.finfo(torch.float32).max,  # BC uses its own optimiser
                               net_arch=net_arch)
    with tempfile.TemporaryDirectory(prefix="rilnav-bench-imitation-") as folder:
        bc = BC(observation_space=env.observation_space, action_space=env.action_space,
                rng=np.random.default_rng(seed), policy=policy, demonstrations=to_trajectories(train),
                batch_size=BC_BATCH, optimizer_kwargs={"lr": LEARNING_RATE}, device="cpu",
                custom_logger=imit_logger.configure(folder, format_strs=[]))
        start = time.perf_counter()
        bc.train(n_batches=batches, progress_bar=False)
        seconds = time.perf_counter() - start
    predicted, _ = bc.policy.predict(validation.observations, deterministic=True)
    env.close()
    return {"rate": batches * BC_BATCH / seconds, "samples": batches * BC_BATCH,
            "accuracy": float((predicted == validation.actions).mean())}


def torch_bc(demos: Demonstrations, batches: int, seed: int) -> Result:
    """A plain torch loop: MLP obs->256->256->4, cross-entropy, Adam, random mini-batches by epoch."""
    torch.manual_seed(seed)
    train, validation = demos.split(VALIDATION_FRACTION, seed=seed)
    obs, actions = torch.tensor(train.observations), torch.tensor(train.actions)
    network = nn.Sequential(nn.Linear(obs.shape[1], HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                            nn.Linear(HIDDEN, N_ACTIONS))
    optimizer = torch.optim.Adam(network.parameters(), lr=LEARNING_RATE)
    done, samples = 0, 0
    start = time.perf_counter()
    while done < batches:
        order = torch.randperm(len(actions))
        for first in range(0, len(order), BC_BATCH):
            rows = order[first:first + BC_BATCH]
            loss = nn.functional.cross_entropy(network(obs[rows]), actions[rows])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            samples += len(rows)
            done += 1
            if done == batches:
                break
    seconds = time.perf_counter() - start
    return {"rate": samples / seconds, "samples": samples,
            "accuracy": accuracy(network, validation.observations, validation.actions, torch.device("cpu"))}


# -- running ---------------------------------------------------------------------------------------------


def _measure(cases: dict[str, Callable[[], Result]], repeats: int) -> dict[str, list[Result]]:
    results: dict[str, list[Result]] = {name: [] for name in cases}
    for _ in range(repeats):  # interleave the cases so drifting machine load hits them alike
        for name, run in cases.items():
            results[name].append(run())
            if torch.get_num_threads() != 1:
                raise RuntimeError(f"{name} changed torch's thread count to {torch.get_num_threads()}")
    return results


def _table(title: str, unit: str, extra: str, results: dict[str, list[Result]], baseline: str,
           baseline_label: str) -> dict[str, float]:
    medians = {name: statistics.median(r["rate"] for r in runs) for name, runs in results.items()}
    split = "update_ms" in next(iter(results.values()))[0]  # DQN rows: time per step split into updates / rest
    print(f"\n{title}")
    print(f"{'case':50s} {'median ' + unit:>15s} {'min':>10s} {'max':>10s} {extra:>9s} {baseline_label:>10s}"
          + (f" {'ms/update':>10s} {'other us/step':>14s}" if split else ""))
    for name, runs in results.items():
        rates = [r["rate"] for r in runs]
        key = "updates_per_step" if "updates_per_step" in runs[0] else "accuracy"
        row = (f"{name:50s} {medians[name]:15,.0f} {min(rates):10,.0f} {max(rates):10,.0f} "
               f"{statistics.median(r[key] for r in runs):9.3f} {medians[name] / medians[baseline]:10.2f}")
        if split:
            row += (f" {statistics.median(r['update_ms'] for r in runs):10.2f}"
                    f" {statistics.median(r['other_us_per_step'] for r in runs):14.0f}")
        print(row)
    return medians


def _print_floor(floors: dict[str, list[Result]], dqn: dict[str, float], sb3_name: str) -> dict[str, float]:
    """What the arithmetic floor allows at 0.25 updates per env step, against SB3's rate measured above."""
    floor_ms = {name: statistics.median(r["update_ms"] for r in runs) for name, runs in floors.items()}
    print(f"\nArithmetic floor: one update's matrix products alone (batch {DQN_BATCH}), median of "
          f"{len(next(iter(floors.values())))}")
    for name, milliseconds in floor_ms.items():
        bound = 1e3 / (0.25 * milliseconds)
        print(f"{name:50s} {milliseconds:6.2f} ms -> at most {bound:,.0f} env steps/s at 0.25 updates/step "
              f"= {bound / dqn[sb3_name]:.2f}x SB3")
    per_update = 1e3 * 0.25 ** -1 / (3 * dqn[sb3_name])
    print(f"3x SB3 ({3 * dqn[sb3_name]:,.0f} env steps/s) leaves {per_update:.2f} ms per update for everything")
    return floor_ms


def _warm_up() -> None:
    """Pay the one-off costs (imports, torch's lazy set-up on the first optimiser) before any case is timed."""
    import imitation.algorithms.bc  # noqa: F401
    import stable_baselines3  # noqa: F401

    network = nn.Linear(4, 4)
    optimizer = torch.optim.Adam(network.parameters())
    network(torch.zeros(2, 4)).sum().backward()
    nn.utils.clip_grad_norm_(network.parameters(), 10.0)
    optimizer.step()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--learning-starts", type=int, default=1_000, help="DQN steps before the first update")
    parser.add_argument("--dqn-steps", type=int, default=6_000, help="DQN env steps timed after learning starts")
    parser.add_argument("--episodes", type=int, default=2_000, help="expert episodes for BC")
    parser.add_argument("--bc-batches", type=int, default=1_000, help="BC mini-batches timed per case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the medians to this JSON file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    _warm_up()

    ls, steps, seed = args.learning_starts, args.dqn_steps, args.seed
    rilnav_name, sb3_name = ("rilnav train_dqn replay_ratio=0.25 (16 envs)",
                             "SB3 DQN train_freq=4 gradient_steps=1 (1 env)")
    dqn_cases: dict[str, Callable[[], Result]] = {
        rilnav_name: lambda: rilnav_dqn(ls, steps, 0.25, 16, seed),
        sb3_name: lambda: sb3_dqn(ls, steps, seed),
        "rilnav train_dqn replay_ratio=0.25 num_envs=1": lambda: rilnav_dqn(ls, steps, 0.25, 1, seed),
        "rilnav train_dqn replay_ratio=2.0 (the old default)": lambda: rilnav_dqn(ls, steps, 2.0, 16, seed),
    }
    dqn = _table(f"DQN training, env steps/s after {ls:,} learning-starts steps ({steps:,} timed steps, "
                 f"batch {DQN_BATCH}, MLP 256-256), median of {args.repeats}", "steps/s", "upd/step",
                 _measure(dqn_cases, args.repeats), sb3_name, "x SB3")
    in_features = observation_shape(WORLD)[0]
    floor = _print_floor(_measure({
        "Double DQN targets (rilnav): 3 forward passes": lambda: update_floor(in_features, double_dqn=True),
        "plain DQN targets (SB3): 2 forward passes": lambda: update_floor(in_features, double_dqn=False),
    }, 5 * args.repeats), dqn, sb3_name)

    start = time.perf_counter()
    demos = collect_demonstrations(WORLD, args.episodes, seed=seed)
    collect_seconds = time.perf_counter() - start
    batches = args.bc_batches
    bc_cases: dict[str, Callable[[], Result]] = {
        "rilnav train_bc cross_entropy+Adam": lambda: rilnav_bc(demos, "cross_entropy", batches, seed),
        "rilnav train_bc mse+SGD (default)": lambda: rilnav_bc(demos, "mse", batches, seed),
        "imitation BC net_arch=[256, 256]": lambda: imitation_bc(demos, batches, seed, [256, 256]),
        "imitation BC net_arch=dict(pi=[256, 256], vf=[])": lambda: imitation_bc(
            demos, batches, seed, {"pi": [256, 256], "vf": []}),
        "plain torch MLP loop (cross_entropy+Adam)": lambda: torch_bc(demos, batches, seed),
    }
    imitation_name = "imitation BC net_arch=[256, 256]"
    obs_size = demos.observations.shape[1]
    bc = _table(f"BC training, samples/s ({demos.n_episodes:,} expert episodes, {demos.n_transitions:,} "
                f"transitions, collected in {collect_seconds:.1f} s; {batches:,} batches of {BC_BATCH}, MLP "
                f"{obs_size}-256-256-4), median of {args.repeats}", "samples/s", "val acc",
                _measure(bc_cases, args.repeats), imitation_name, "x imitat.")

    print(f"\nrilnav/SB3 DQN ratio at 0.25 updates/step: {dqn[rilnav_name] / dqn[sb3_name]:.2f}x")
    print(f"rilnav/imitation BC ratio (cross_entropy+Adam): "
          f"{bc['rilnav train_bc cross_entropy+Adam'] / bc[imitation_name]:.2f}x; "
          f"(mse+SGD): {bc['rilnav train_bc mse+SGD (default)'] / bc[imitation_name]:.2f}x")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as file:
            json.dump({"dqn_median_steps_per_second": dqn, "update_floor_ms": floor,
                       "bc_median_samples_per_second": bc,
                       "repeats": args.repeats, "dqn_timed_steps": steps, "learning_starts": ls,
                       "bc_batches": batches}, file, indent=2)


if __name__ == "__main__":
    main()
