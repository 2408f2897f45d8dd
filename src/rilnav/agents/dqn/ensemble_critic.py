"""An ensemble of Q-networks (heads) trained by TD on the experience of a policy that reads them, bootstrapping
through that policy: the critic of the IBRL-style switch (`rilnav.agents.ril.switch`).

Each head is a Q-network with its own initial weights, target network, clipping and Adam state (one
`learner.make_learner` slot per head, so the heads' updates are one batched step). All heads learn from the same
replay batch; they differ by their initial weights, which is what makes their spread a measure of what the data
has not pinned down (as in REDQ and IBRL). The behaviour is `choose(head Q-values, observations)` with epsilon-greedy
exploration, and each head's target is r + discount * Q_target,k(s', choose(Q_online(s'), s')): the values are those
of the policy that acts, not of RL's greedy policy. Budgets, discount, replay, exploration and target updates are
the `DQNConfig`'s, as for the DQN.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.networks import QNetwork
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Mirrors, TrainingLog, epsilon_at, finished_budget
from rilnav.agents.dqn.learner import Learner, initial_network, make_learner
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.worlds import World

Choose = Callable[[torch.Tensor, np.ndarray], np.ndarray]
"""choose(head Q-values (K, N, actions), observations (N, ...)) -> the policy's actions (N,)."""


def head_seed(seed: int, head: int, heads: int) -> int:
    """Torch's seed for head `head` of a run of dataset seed `seed` (distinct for every pair)."""
    return seed * heads + head


def train_critic_ensemble(world: World, config: DQNConfig, heads: int, seed: int, choose: Choose,
                          device: str | torch.device = "cpu", prefill: tuple[np.ndarray, ...] | None = None
                          ) -> tuple[list[QNetwork], TrainingLog]:
    """`heads` fresh Q-networks trained on the training maps of dataset `seed` by `choose`'s experience (and
    `prefill`'s replay columns, e.g. the demonstrations), until `config`'s budget; the heads and the log."""
    device = torch.device(device)
    networks = [initial_network(world, config.hidden, head_seed(seed, head, heads)) for head in range(heads)]
    learner = make_learner(networks, config.learning_rate, device)
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(config.buffer_size, world.observation_shape, world.observation_dtype)
    if prefill is not None:
        buffer.add(*prefill)
    returns = NStepReturns(config.n_step, config.gamma, config.num_envs)
    symmetries = world.symmetries() if config.augment else None
    mirrors = Mirrors(symmetries, device) if symmetries is not None else None
    envs = world.vector_env(config.num_envs)
    obs, _ = envs.reset(seed=[int(s) for s in world.seeds.train(config.num_envs, seed)])
    resetting = np.zeros(config.num_envs, dtype=np.bool_)
    log, credit, start = TrainingLog(), 0.0, time.perf_counter()
    while not finished_budget(config, log):
        with torch.no_grad():
            actions = np.array(choose(learner.online(_for_heads(obs, heads, device)), obs), dtype=np.int64)
        explore = rng.random(config.num_envs) < epsilon_at(config, log.transitions)
        actions[explore] = rng.integers(0, world.n_actions, size=int(explore.sum()))
        next_obs, rewards, terminated, truncated, info = envs.step(actions)
        real = ~resetting
        done = (terminated | truncated) & real
        finished = returns.push(obs[real], actions[real], rewards[real], next_obs[real], terminated[real], done[real],
                                np.flatnonzero(real))
        if finished is not None:
            buffer.add(*finished)
        log.transitions += int(real.sum())
        log.episodes += int(done.sum())
        if "success" in info:
            log.successes += int(np.asarray(info["success"])[real].sum())
        resetting, obs = done, next_obs
        if buffer.size >= config.learning_starts:
            credit += config.replay_ratio * config.num_envs
        while credit >= 1.0 and not (config.iterations is not None and log.updates >= config.iterations):
            log.last_loss = critic_update(learner, buffer, config, heads, choose, rng, mirrors, symmetries)
            credit -= 1.0
            log.updates += 1
            if config.target_tau is not None:
                learner.soften_target(np.ones(heads, dtype=np.bool_), config.target_tau)
            elif log.updates % config.target_update_interval == 0:
                learner.copy_to_target(np.ones(heads, dtype=np.bool_))
        log.seconds = time.perf_counter() - start
    envs.close()
    return [learner.network(head, world) for head in range(heads)], log


def _for_heads(obs: np.ndarray | torch.Tensor, heads: int, device: torch.device) -> torch.Tensor:
    """(N, ...) observations as the (K, N, ...) input every head reads."""
    tensor = torch.as_tensor(obs, device=device)
    return tensor.unsqueeze(0).expand(heads, *tensor.shape)


def critic_update(learner: Learner, buffer: ReplayBuffer, config: DQNConfig, heads: int, choose: Choose,
                  rng: np.random.Generator, mirrors: Mirrors | None, symmetries) -> float:
    """One gradient step of every head on one replay batch (in a random mirrored frame where the world has
    symmetries): Huber loss of Q_k(s, a) against r + discount * Q_target,k(s', a'), a' = `choose` on the online
    heads at s'. Returns the heads' mean loss."""
    batch = tuple(torch.as_tensor(column, device=learner.device)[None]
                  for column in buffer.sample(config.batch_size, rng))
    if mirrors is not None:
        which = torch.as_tensor(rng.integers(0, len(symmetries.actions), size=(1, config.batch_size)),
                                device=learner.device)
        batch = mirrors.apply(batch, which, (3,))
    obs, actions, rewards, next_obs, discounts = (column[0] for column in batch)
    with torch.no_grad():
        next_input = _for_heads(next_obs, heads, learner.device)
        next_actions = torch.as_tensor(np.asarray(choose(learner.online(next_input), next_obs.cpu().numpy())),
                                       device=learner.device)
        next_values = learner.target(next_input).gather(2, next_actions.expand(heads, -1)[..., None]).squeeze(2)
        targets = rewards[None] + discounts[None] * next_values
    q = learner.online(_for_heads(obs, heads, learner.device)).gather(
        2, actions.expand(heads, -1)[..., None]).squeeze(2)
    losses = nn.functional.smooth_l1_loss(q, targets, reduction="none").mean(dim=1)
    learner.step(losses, np.ones(heads, dtype=np.bool_), config.max_grad_norm)
    return float(losses.detach().mean())
