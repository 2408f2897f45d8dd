"""An ensemble of Q-networks (heads) trained by TD on the experience of a policy that reads them, bootstrapping
through that policy: the critic of the IBRL-style switch (`rilnav.agents.ril.switch`).

Each head is a Q-network with its own initial weights, target network, clipping and Adam state (one
`learner.make_learner` slot per head). All heads learn from the same replay batch; they differ by their initial
weights, which is what makes their spread a measure of what the data has not pinned down (as in REDQ and IBRL).
The behaviour is `choose(head Q-values, observations)` with epsilon-greedy exploration, and each head's target is
r + discount * Q_target,k(s', choose(Q_online(s'), s')): the values are those of the policy that acts, not of
RL's greedy policy. Budgets, discount, replay, exploration and target updates are the `DQNConfig`'s, as for the
DQN.

Seeds trained together, as the DQN's are: every seed's heads are slots of one learner (seed s, head k in slot
s * heads + k), so all seeds' updates are one batched step, and each seed keeps its own envs, replay buffer,
generator and `choose`, so a seed's run is what it would be alone (one seed is a group of one).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.networks import QNetwork
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Mirrors, TrainingLog, epsilon_at, finished_budget, step_and_store
from rilnav.agents.dqn.learner import Learner, initial_network, make_learner
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.worlds import World

Choose = Callable[[torch.Tensor, np.ndarray], np.ndarray]
"""choose(head Q-values (K, N, actions), observations (N, ...)) -> the policy's actions (N,)."""


def head_seed(seed: int, head: int, heads: int) -> int:
    """Torch's seed for head `head` of a run of dataset seed `seed` (distinct for every pair)."""
    return seed * heads + head


@dataclass
class CriticMember:
    """One seed's critic run: its seed, its policy's `choose`, and replay columns put in its buffer first."""

    seed: int
    choose: Choose
    prefill: tuple[np.ndarray, ...] | None = None


@dataclass
class _Run:
    """One seed's state between steps, besides its heads (the group's learner slots)."""

    member: CriticMember
    rng: np.random.Generator
    buffer: ReplayBuffer
    n_step: NStepReturns
    envs: Any
    obs: np.ndarray
    resetting: np.ndarray
    log: TrainingLog = field(default_factory=TrainingLog)
    credit: float = 0.0


def train_critic_ensemble(world: World, config: DQNConfig, heads: int, seed: int, choose: Choose,
                          device: str | torch.device = "cpu", prefill: tuple[np.ndarray, ...] | None = None
                          ) -> tuple[list[QNetwork], TrainingLog]:
    """`heads` fresh Q-networks trained on the training maps of dataset `seed` by `choose`'s experience (and
    `prefill`'s replay columns, e.g. the demonstrations), until `config`'s budget; the heads and the log (a group
    of one: `train_critic_ensembles`)."""
    return train_critic_ensembles(world, config, heads, [CriticMember(seed, choose, prefill)], device)[0]


def train_critic_ensembles(world: World, config: DQNConfig, heads: int, members: list[CriticMember],
                           device: str | torch.device = "cpu") -> list[tuple[list[QNetwork], TrainingLog]]:
    """Every member's critic trained together, each until `config`'s budget; each member's heads and log."""
    device = torch.device(device)
    networks = [initial_network(world, config.hidden, head_seed(member.seed, head, heads))
                for member in members for head in range(heads)]
    learner = make_learner(networks, config.learning_rate, device)
    symmetries = world.symmetries() if config.augment else None
    mirrors = Mirrors(symmetries, device) if symmetries is not None else None
    runs = [_start(world, config, member) for member in members]
    start = time.perf_counter()
    while True:
        playing = np.array([not finished_budget(config, run.log) for run in runs])
        if not playing.any():
            break
        with torch.no_grad():
            values = learner.online(_for_heads(np.stack([run.obs for run in runs]), heads, device))
        for index in np.flatnonzero(playing):
            _collect(runs[index], values[index * heads:(index + 1) * heads], config, world.n_actions)
        _learn(learner, runs, playing, config, heads, mirrors, symmetries)
        for index in np.flatnonzero(playing):
            runs[index].log.seconds = (time.perf_counter() - start) / len(runs)
    for run in runs:
        run.envs.close()
    return [([learner.network(index * heads + head, world) for head in range(heads)], run.log)
            for index, run in enumerate(runs)]


def _start(world: World, config: DQNConfig, member: CriticMember) -> _Run:
    """A seed's fresh run: its generator, replay buffer (with the member's prefill) and envs on its training maps."""
    buffer = ReplayBuffer(config.buffer_size, world.observation_shape, world.observation_dtype)
    if member.prefill is not None:
        buffer.add(*member.prefill)
    envs = world.vector_env(config.num_envs)
    obs, _ = envs.reset(seed=[int(s) for s in world.seeds.train(config.num_envs, member.seed)])
    return _Run(member, np.random.default_rng(member.seed), buffer,
                NStepReturns(config.n_step, config.gamma, config.num_envs), envs, obs,
                np.zeros(config.num_envs, dtype=np.bool_))


def _collect(run: _Run, values: torch.Tensor, config: DQNConfig, n_actions: int) -> None:
    """One step of a seed's envs: its policy's actions (from its heads' `values`), epsilon-greedy; the transitions
    stored (`dqn.step_and_store`)."""
    log = run.log
    actions = np.array(run.member.choose(values, run.obs), dtype=np.int64)
    explore = run.rng.random(config.num_envs) < epsilon_at(config, log.transitions)
    actions[explore] = run.rng.integers(0, n_actions, size=int(explore.sum()))
    step_and_store(run, actions)


def _learn(learner: Learner, runs: list[_Run], playing: np.ndarray, config: DQNConfig, heads: int,
           mirrors: Mirrors | None, symmetries) -> None:
    """The updates this step owes each playing seed (`replay_ratio` per env once its buffer holds
    `learning_starts` transitions), every owing seed's in one batched step, then its target updates."""
    for index in np.flatnonzero(playing):
        if runs[index].buffer.size >= config.learning_starts:
            runs[index].credit += config.replay_ratio * config.num_envs
    while True:
        active = np.array([playing[i] and run.credit >= 1.0
                           and not (config.iterations is not None and run.log.updates >= config.iterations)
                           for i, run in enumerate(runs)])
        if not active.any():
            break
        losses = critic_update(learner, runs, active, config, heads, mirrors, symmetries)
        hard = np.zeros(len(runs), dtype=np.bool_)
        for index in np.flatnonzero(active):
            run = runs[index]
            run.credit -= 1.0
            run.log.updates += 1
            run.log.last_loss = float(losses[index])
            hard[index] = config.target_tau is None and run.log.updates % config.target_update_interval == 0
        if config.target_tau is not None:
            learner.soften_target(np.repeat(active, heads), config.target_tau)
        elif hard.any():
            learner.copy_to_target(np.repeat(hard, heads))


def _for_heads(obs: np.ndarray | torch.Tensor, heads: int, device: torch.device) -> torch.Tensor:
    """(S, N, ...) observations of S seeds as the (S * heads, N, ...) input of every seed's heads."""
    return torch.as_tensor(obs, device=device).repeat_interleave(heads, dim=0)


def critic_update(learner: Learner, runs: list[_Run], active: np.ndarray, config: DQNConfig, heads: int,
                  mirrors: Mirrors | None, symmetries) -> np.ndarray:
    """One gradient step of every head of each active seed on one batch from that seed's replay buffer (drawn from
    its generator, then put in a random mirrored frame where the world has symmetries): Huber loss of Q_k(s, a)
    against r + discount * Q_target,k(s', a'), a' = the seed's `choose` on its online heads at s'. Returns each
    seed's mean loss over its heads (inactive seeds' entries are meaningless)."""
    device = learner.device
    batches = {}
    for index in np.flatnonzero(active):
        run = runs[index]
        batch = tuple(torch.as_tensor(column, device=device)[None]
                      for column in run.buffer.sample(config.batch_size, run.rng))
        if mirrors is not None:
            which = torch.as_tensor(run.rng.integers(0, len(symmetries.actions), size=(1, config.batch_size)),
                                    device=device)
            batch = mirrors.apply(batch, which, (3,))
        batches[index] = batch
    template = next(iter(batches.values()))
    obs, actions, rewards, next_obs, discounts = (
        torch.cat([batches[i][column] if i in batches else torch.zeros_like(template[column])
                   for i in range(len(runs))]) for column in range(5))
    with torch.no_grad():
        next_input = _for_heads(next_obs, heads, device)
        online_next = learner.online(next_input)
        next_actions = torch.zeros(next_obs.shape[:2], dtype=torch.long, device=device)
        for index in batches:
            chosen = runs[index].member.choose(online_next[index * heads:(index + 1) * heads],
                                               next_obs[index].cpu().numpy())
            next_actions[index] = torch.as_tensor(np.asarray(chosen), device=device)
        next_actions = next_actions.repeat_interleave(heads, dim=0)
        next_values = learner.target(next_input).gather(2, next_actions[..., None]).squeeze(2)
        targets = (rewards.repeat_interleave(heads, dim=0)
                   + discounts.repeat_interleave(heads, dim=0) * next_values)
    q = learner.online(_for_heads(obs, heads, device)).gather(
        2, actions.repeat_interleave(heads, dim=0)[..., None]).squeeze(2)
    losses = nn.functional.smooth_l1_loss(q, targets, reduction="none").mean(dim=1)
    learner.step(losses, np.repeat(active, heads), config.max_grad_norm)
    return losses.detach().view(len(runs), heads).mean(dim=1).cpu().numpy()
