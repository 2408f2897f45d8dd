"""The RL module: DQN (paper Alg. 1, Eq. 1, with a deep network) on a world's vector env.

Double DQN targets with a target network, Huber loss, Adam, gradient clipping, a linear epsilon-greedy
schedule over a fixed number of env steps (never a share of the budget, so learning curves can be read
off one run), a NumPy replay buffer. Truncation is not termination: a truncated transition bootstraps.
Experience comes from the world's vector env (GridNav's native `GridNavVectorEnv`; a `SyncVectorEnv` of any
other Gymnasium env) with Gymnasium's NEXT_STEP autoreset: the step after a done is the new episode's reset,
and that transition is not stored.
Budgets: `episodes` (finished training episodes) and `iterations` (gradient updates); training stops at
whichever is reached first.
Options for RIL (paper Alg. 4): continue from a trained network on other maps (fine-tuning on validation
maps), and `Guidance` (the guided variant: a guide policy picks some behaviour actions, with a decaying
probability, and demonstrations seed the replay buffer).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.entry import Algorithm, Role, TrainRequest
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.checks import require_ints, require_numbers
from rilnav.env.symmetry import Symmetries
from rilnav.policy import Policy
from rilnav.worlds import World


def epsilon_at(config: DQNConfig, transitions: int) -> float:
    """Linear decay from epsilon_start to epsilon_end over epsilon_decay_steps transitions."""
    fraction = min(transitions / config.epsilon_decay_steps, 1.0)
    return config.epsilon_start + fraction * (config.epsilon_end - config.epsilon_start)


@dataclass(frozen=True)
class Guidance:
    """Guided exploration: each behaviour action is `policy`'s with probability `start`, falling linearly to 0
    over `decay_steps` transitions (otherwise epsilon-greedy); `prefill` one-step transitions (obs, actions,
    rewards, next_obs, terminated), e.g. the expert's demonstrations, are put in the replay buffer first."""

    policy: Policy | None = None
    start: float = 0.5
    decay_steps: int = 5_000
    prefill: tuple[np.ndarray, ...] | None = None

    def __post_init__(self) -> None:
        require_numbers(self, ("start",), 0, 1)
        require_ints(self, ("decay_steps",))

    def probability(self, transitions: int) -> float:
        if self.policy is None:
            return 0.0
        return self.start * max(0.0, 1.0 - transitions / self.decay_steps)


@dataclass
class TrainingLog:
    """What a training run reports as it goes (and returns at the end)."""

    episodes: int = 0
    transitions: int = 0
    updates: int = 0
    successes: int = 0
    last_loss: float = float("nan")
    seconds: float = 0.0


@dataclass
class Snapshots:
    """Copies of the network taken during one run, for learning curves: for each budget in `at`, the network at
    the moment a run with that budget (`axis` "episodes" or "updates") would have stopped, so a snapshot is
    bit-identical to training from scratch with that budget (no schedule depends on the total budget)."""

    axis: str
    at: tuple[int, ...]
    taken: dict[int, tuple[dict[str, torch.Tensor], TrainingLog]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.axis not in ("episodes", "updates"):
            raise ValueError(f"axis={self.axis!r} is unknown: allowed 'episodes' or 'updates'")

    def observe(self, log: TrainingLog, network: nn.Module, seconds: float) -> None:
        reached = getattr(log, self.axis)
        for budget in self.at:
            if budget not in self.taken and reached >= budget:
                state = {key: value.detach().clone() for key, value in network.state_dict().items()}
                self.taken[budget] = (state, replace(log, seconds=seconds))


def greedy_actions(network: nn.Module, obs: np.ndarray, device: torch.device) -> np.ndarray:
    """argmax_a Q(s, a) for a batch, in one forward pass."""
    with torch.no_grad():
        return network(torch.as_tensor(obs, device=device)).argmax(dim=1).cpu().numpy()


@dataclass
class DQNRun:
    """A DQN training run's whole state between two collection steps. A training checkpoint saves it
    (`training_checkpoint`), and a run resumed from it continues exactly as the uninterrupted run would."""

    q_net: QNetwork
    target_net: QNetwork
    optimizer: torch.optim.Optimizer
    buffer: ReplayBuffer
    n_step: NStepReturns
    rng: np.random.Generator
    envs: Any
    """The world's vector env (a Gymnasium `VectorEnv`)."""
    obs: np.ndarray
    """The observations the next actions are chosen from."""
    resetting: np.ndarray
    """(num_envs,) bool: the env's next step is the reset after a done (not stored)."""
    log: TrainingLog
    update_credit: float = 0.0
    """Fractional gradient updates owed (replay_ratio * transitions so far - updates done)."""
    episode_steps: np.ndarray | None = None
    """(num_envs,) steps played so far in each env's current episode (JSRL's guide acts for the first ones)."""
    extra: dict = field(default_factory=dict)
    """An algorithm's own state between steps, JSON-ready (JSRL's horizon); checkpoints keep it."""

    def __post_init__(self) -> None:
        if self.episode_steps is None:
            self.episode_steps = np.zeros(len(self.resetting), dtype=np.int64)


def start_run(world: World, config: DQNConfig, seed: int = 0, device: str | torch.device = "cpu",
              q_net: QNetwork | None = None, map_seeds: np.ndarray | None = None,
              prefill: tuple[np.ndarray, ...] | None = None, one_step: bool = False) -> DQNRun:
    """A fresh run: networks, optimiser, replay buffer (with `prefill` transitions) and envs on their first maps.
    `one_step`: the buffer keeps each transition's 1-step target beside its n-step one (DQfD)."""
    device = torch.device(device)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    initial = q_net
    q_net = QNetwork(world).to(device)
    if initial is not None:
        q_net.load_state_dict(initial.state_dict())
    target_net = QNetwork(world).to(device)
    target_net.load_state_dict(q_net.state_dict())
    optimizer = torch.optim.Adam(q_net.parameters(), lr=config.learning_rate)
    buffer = ReplayBuffer(config.buffer_size, world.observation_shape, world.observation_dtype, one_step)
    if prefill is not None:
        obs_, actions_, rewards_, next_obs_, terminated_ = prefill
        buffer.add(obs_, actions_, rewards_, next_obs_, np.where(terminated_, 0.0, config.gamma))
    # The world's vector env, NEXT_STEP autoreset: env i starts on training map train(...)[i] and plays its
    # next episodes; the step after a done only resets that env, and is not stored.
    envs = world.vector_env(config.num_envs)
    seeds = world.seeds.train(config.num_envs, seed) if map_seeds is None else np.asarray(map_seeds)[:config.num_envs]
    if len(seeds) != config.num_envs:
        raise ValueError(f"map_seeds has {len(seeds)} seeds, fewer than num_envs={config.num_envs}")
    obs, _ = envs.reset(seed=[int(s) for s in seeds])
    return DQNRun(q_net, target_net, optimizer, buffer,
                  NStepReturns(config.n_step, config.gamma, config.num_envs, one_step), rng, envs, obs,
                  np.zeros(config.num_envs, dtype=np.bool_), TrainingLog())


def train_dqn(world: World, config: DQNConfig, seed: int = 0, device: str | torch.device = "cpu",
              callback: Callable[[TrainingLog], bool | None] | None = None, *, q_net: QNetwork | None = None,
              map_seeds: np.ndarray | None = None, guidance: Guidance | None = None,
              snapshots: Snapshots | None = None, run: DQNRun | None = None,
              on_step: Callable[[DQNRun], None] | None = None, update: Update | None = None,
              behaviour: Behaviour | None = None) -> tuple[QNetwork, TrainingLog]:
    """Train a Q-network on training maps of dataset `seed`; returns it and the log.

    `callback(log)` is called after every collected batch of steps; returning False stops training.
    `q_net`: go on training this network (a copy; the argument is left as it is). `map_seeds`: the envs'
    seeds instead of the training maps (e.g. validation maps). `guidance`: see `Guidance`. `snapshots`: filled
    with the network at each budget on the way (a learning curve from one run). `run`: continue this run (e.g.
    restored from a checkpoint) instead of starting one. `on_step(run)`: called after every collected batch,
    before `callback`, with the run's state (to write checkpoints).
    Hooks of the algorithms built on this loop: `update(run, symmetries)` does one gradient step and returns its
    loss (default `dqn_update`: Double DQN on the replay buffer; DQfD and SQIL add demonstrations);
    `behaviour(run, actions)` may replace the epsilon-greedy actions in place (JSRL's guide).
    """
    device = torch.device(device)
    guidance = guidance or Guidance()
    if run is None:
        run = start_run(world, config, seed, device, q_net, map_seeds, guidance.prefill)
    update = update or partial(dqn_update, config=config, device=device)
    symmetries = world.symmetries() if config.augment else None
    n_actions = world.n_actions
    log = run.log
    start = time.perf_counter() - log.seconds
    while not finished_budget(config, log):  # (a resumed run may have stopped right at its budget)
        epsilon = epsilon_at(config, log.transitions)
        actions = greedy_actions(run.q_net, run.obs, device)
        explore = run.rng.random(config.num_envs) < epsilon
        actions[explore] = run.rng.integers(0, n_actions, size=int(explore.sum()))
        guide_probability = guidance.probability(log.transitions)
        if guide_probability > 0:  # no draw otherwise: unguided runs keep their random stream
            guided = run.rng.random(config.num_envs) < guide_probability
            actions[guided] = np.asarray(guidance.policy.act(run.obs))[guided]
        if behaviour is not None:
            behaviour(run, actions)
        next_obs, rewards, terminated, truncated, info = run.envs.step(actions)
        real = ~run.resetting
        run.episode_steps = np.where(real, run.episode_steps + 1, 0)  # a reset step starts the next episode
        done = (terminated | truncated) & real
        finished = run.n_step.push(run.obs[real], actions[real], rewards[real], next_obs[real], terminated[real],
                                   done[real], np.flatnonzero(real))
        if finished is not None:
            run.buffer.add(*finished)
        log.transitions += int(real.sum())
        log.episodes += int(done.sum())
        if "success" in info:  # (absent from a SyncVectorEnv's info when every env was resetting)
            log.successes += int(np.asarray(info["success"])[real].sum())
        run.resetting = done
        run.obs = next_obs

        if run.buffer.size >= config.learning_starts:
            run.update_credit += config.replay_ratio * config.num_envs
            while run.update_credit >= 1.0:
                run.update_credit -= 1.0
                log.last_loss = update(run, symmetries)
                log.updates += 1
                update_target(run, config, log.updates)
                if snapshots is not None and snapshots.axis == "updates":
                    snapshots.observe(log, run.q_net, time.perf_counter() - start)
                if config.iterations is not None and log.updates >= config.iterations:
                    break
        log.seconds = time.perf_counter() - start
        if snapshots is not None and snapshots.axis == "episodes":
            snapshots.observe(log, run.q_net, log.seconds)
        if on_step is not None:
            on_step(run)
        if callback is not None and callback(log) is False:
            break
    return run.q_net, log


def update_target(run: DQNRun, config: DQNConfig, updates: int) -> None:
    """After gradient update number `updates`: a soft (Polyak) step of the target network, or every
    `target_update_interval` updates a hard copy of the online network."""
    if config.target_tau is not None:
        with torch.no_grad():
            for target, online in zip(run.target_net.parameters(), run.q_net.parameters(), strict=True):
                target.lerp_(online, config.target_tau)
    elif updates % config.target_update_interval == 0:
        run.target_net.load_state_dict(run.q_net.state_dict())


def dqn_metrics(log: TrainingLog) -> dict:
    """The training figures a DQN run directory's metrics.json holds."""
    return {"episodes": log.episodes, "transitions": log.transitions, "updates": log.updates,
            "training_success_rate": log.successes / max(log.episodes, 1), "final_loss": log.last_loss,
            "seconds": log.seconds}


def train(request: TrainRequest) -> DQNPolicy:
    """The registry's train function: a `DQNPolicy` trained from interaction."""
    network, log = train_dqn(request.world, request.algo_config, seed=request.seed, device=request.device,
                             callback=request.callback, run=request.run, on_step=request.on_step)
    policy = DQNPolicy(network, request.world, request.algo_config.to_dict(), request.seed, dqn_metrics(log),
                       device=request.device)
    if request.algo_config.check_learning:
        check_beats_random(policy, request.world, request.seed, f"DQN ({log.episodes} episodes, {log.updates} updates)",
                           "train longer (episodes, iterations) or change the learning rate")
    return policy


def finished_budget(config: DQNConfig, log: TrainingLog) -> bool:
    """Whether the run has reached its episode or update budget."""
    return ((config.episodes is not None and log.episodes >= config.episodes)
            or (config.iterations is not None and log.updates >= config.iterations))


Update = Callable[[DQNRun, Symmetries | None], float]
"""One gradient step of a run (its networks, optimiser, buffer and random generator); returns the loss."""
Behaviour = Callable[[DQNRun, np.ndarray], None]
"""Changes a run's behaviour actions (chosen from `run.obs`) in place before they are played."""


def mirrored(batch: tuple[np.ndarray, ...], symmetries: Symmetries, rng: np.random.Generator,
             observation_columns: tuple[int, ...] = (3,)) -> tuple[np.ndarray, ...]:
    """A sampled batch (obs and action first) with each row in a random mirrored frame of the map: the action
    and every observation column (`observation_columns`, besides column 0) in the same frame."""
    which = rng.integers(0, len(symmetries.actions), size=len(batch[1]))
    columns = list(batch)
    columns[0], columns[1] = symmetries.apply(batch[0], batch[1], which)
    for index in observation_columns:
        columns[index], _ = symmetries.apply(batch[index], batch[1], which)
    return tuple(columns)


def td_targets(q_net: nn.Module, target_net: nn.Module, returns: torch.Tensor, next_obs: torch.Tensor,
               discounts: torch.Tensor) -> torch.Tensor:
    """Double-DQN targets: return + discount * Q_target(s', argmax_a Q_online(s', a)), without gradients."""
    with torch.no_grad():
        next_actions = q_net(next_obs).argmax(dim=1, keepdim=True)
        return returns + discounts * target_net(next_obs).gather(1, next_actions).squeeze(1)


def gradient_step(q_net: nn.Module, optimizer: torch.optim.Optimizer, loss: torch.Tensor,
                  max_grad_norm: float) -> float:
    """Back-propagate `loss`, clip the gradient norm and step the optimiser; returns the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(q_net.parameters(), max_grad_norm)
    optimizer.step()
    return float(loss.item())


def td_loss(run: DQNRun, batch: tuple[np.ndarray, ...], device: torch.device) -> torch.Tensor:
    """The Huber loss of Q(s, a) against the Double-DQN target on (obs, actions, returns, next_obs, discounts)."""
    obs, actions, returns, next_obs, discounts = (torch.as_tensor(x, device=device) for x in batch[:5])
    target = td_targets(run.q_net, run.target_net, returns, next_obs, discounts)
    q = run.q_net(obs).gather(1, actions[:, None]).squeeze(1)
    return nn.functional.smooth_l1_loss(q, target)


def dqn_update(run: DQNRun, symmetries: Symmetries | None, *, config: DQNConfig, device: torch.device) -> float:
    """One Double-DQN gradient step on a batch sampled from the replay buffer (each row in a random mirrored
    frame when `symmetries` is given); returns the Huber loss."""
    batch = run.buffer.sample(config.batch_size, run.rng)
    if symmetries is not None:
        batch = mirrored(batch, symmetries, run.rng)
    return gradient_step(run.q_net, run.optimizer, td_loss(run, batch, device), config.max_grad_norm)


ENTRY = Algorithm(name="rl", label="RL (DQN)", summary="DQN (paper Alg. 1): Double-DQN from interaction",
                  config_type=DQNConfig, train=train, policy_type=DQNPolicy, budgets=("episodes", "iterations"),
                  online=True, sweep_axes=("episodes", "iterations"), role=Role.RL)
