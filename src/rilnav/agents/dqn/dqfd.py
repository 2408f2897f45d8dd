"""DQfD, Deep Q-learning from Demonstrations (Hester et al. 2018), on rilnav's DQN.

The demonstrations stay in their own replay buffer for the whole run. Every gradient step minimises
    J = J_DQ (1-step Double-DQN TD) + lambda1 J_n (n-step TD, n = 10) + lambda2 J_E (large-margin loss, demonstration
        rows only) + lambda3 ||theta||^2,
with J_E = max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E), l = margin (0.8) for a != a_E and 0 for a = a_E. Training starts
with `pretrain_epochs` passes over the demonstrations alone; during interaction a fixed share of each batch
(`demo_share`, 25%) is demonstration transitions. A fixed share rather than the paper's prioritised replay with a
demonstration bonus: rilnav's DQN replays uniformly, and a fixed share is what Ape-X DQfD (Pohlen et al. 2018)
uses, so the only change from the DQN baseline is the demonstrations (docs/algorithms.md).
DQfD trains with denormal floats flushed to zero: the L2 term drives the weights of inactive units into the
denormal range, where the CPU's arithmetic is many times slower (measured: training 2.4x slower over 250
episodes, and 6x over 1,000).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.entry import Algorithm, TrainRequest
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.dqn.config import DQNConfig, WithDQN, demonstration_replay_need, dqn_needs, replay_rows
from rilnav.agents.dqn.dqn import (DQNGroup, DQNRun, Member, dqn_metrics, stacked, start_group, td_targets,
                                   train_dqn_group, update_target)
from rilnav.agents.dqn.learner import l2_penalty
from rilnav.agents.dqn.replay import demonstration_metrics, demonstration_transitions
from rilnav.checks import require_ints, require_numbers
from rilnav.env.symmetry import Symmetries
from rilnav.memory import Need
from rilnav.worlds import World


@dataclass(frozen=True)
class DQfDConfig(WithDQN):
    """DQfD's hyper-parameters (the paper's, except the pre-training length, sized to rilnav's budgets)."""

    dqn: DQNConfig = field(default_factory=DQNConfig)
    """The DQN it extends (budgets, network, exploration, Double-DQN targets); its `n_step` is replaced by
    `n_step` below."""
    n_step: int = 10
    """n of the n-step TD loss (the paper's 10)."""
    margin: float = 0.8
    """l(a_E, a) for a != a_E in the large-margin loss (the paper's 0.8)."""
    n_step_weight: float = 1.0
    """lambda1 (the paper's 1)."""
    margin_weight: float = 1.0
    """lambda2 (the paper's 1)."""
    l2: float = 1e-5
    """lambda3, the L2 penalty on the weights (the paper's 1e-5)."""
    pretrain_epochs: float = 10.0
    """Passes over the demonstrations alone (in batches of `dqn.batch_size`) before any interaction: the paper's
    750,000 pre-training steps are for Atari; here they scale with the data (2,000 demonstrations: about 1,300)."""
    demo_share: float = 0.25
    """Share of each batch drawn from the demonstrations once interaction starts (Ape-X DQfD's 25%)."""

    def __post_init__(self) -> None:
        require_ints(self, ("n_step",))
        require_numbers(self, ("margin", "n_step_weight", "margin_weight", "l2", "pretrain_epochs"), 0, 1e3)
        require_numbers(self, ("demo_share",), 0, 1)

    @property
    def run_dqn(self) -> DQNConfig:
        """The DQN config its run trains with (n-step returns of length `n_step`)."""
        return replace(self.dqn, n_step=self.n_step)

    def needs(self, world: World, transitions: int) -> list[Need]:
        """The DQN's run (with a 1-step copy of each next observation) plus the demonstrations' replay rows."""
        rows = replay_rows(world, self.run_dqn)
        return [*dqn_needs(world, self.run_dqn), Need("1-step next observations", rows * world.observation_bytes,
                                                      "buffer_size"),
                demonstration_replay_need(world, transitions, observations=3, columns=2)]


def margin_loss(q_values: torch.Tensor, actions: torch.Tensor, margin: float) -> torch.Tensor:
    """Per row, max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E): zero exactly when the demonstrated action's value beats
    every other action's by at least `margin` (any leading axes; actions along the last)."""
    penalty = torch.full_like(q_values, margin)
    penalty.scatter_(-1, actions[..., None], 0.0)
    return (q_values + penalty).max(dim=-1).values - q_values.gather(-1, actions[..., None]).squeeze(-1)


def dqfd_losses(group: DQNGroup, batch: tuple[torch.Tensor, ...], demo_rows: int, config: DQfDConfig
                ) -> torch.Tensor:
    """Each seed's J on its batch (columns of a `one_step` replay buffer, (S, B, ...)), whose first `demo_rows`
    rows are demonstrations: an (S,) tensor."""
    obs, actions, returns, next_obs, discounts, one_reward, one_next, one_discount = batch
    learner = group.learner
    q_all = learner.online(obs)
    q = q_all.gather(2, actions[..., None]).squeeze(2)
    # Both targets in one pass of each network over the n-step and the 1-step next observations.
    targets = td_targets(learner, torch.cat([returns, one_reward], dim=1), torch.cat([next_obs, one_next], dim=1),
                         torch.cat([discounts, one_discount], dim=1), config.dqn.double_q)
    rows = q.shape[1]
    n_target, one_target = targets[:, :rows], targets[:, rows:]
    one_step = nn.functional.smooth_l1_loss(q, one_target, reduction="none").mean(dim=1)
    n_step = nn.functional.smooth_l1_loss(q, n_target, reduction="none").mean(dim=1)
    loss = one_step + config.n_step_weight * n_step
    if demo_rows:
        loss = loss + config.margin_weight * margin_loss(q_all[:, :demo_rows], actions[:, :demo_rows],
                                                         config.margin).mean(dim=1)
    if config.l2:
        loss = loss + config.l2 * l2_penalty(learner.weight_tensors(), group.size)
    return loss


def dqfd_batch(run: DQNRun, demos: tuple[np.ndarray, ...], size: int, demo_rows: int) -> tuple[np.ndarray, ...]:
    """One seed's batch: `demo_rows` rows of its demonstrations, the rest from its replay buffer, from its own
    generator."""
    rows = run.rng.integers(0, len(demos[1]), size=demo_rows)
    parts = [tuple(column[rows] for column in demos)]
    if demo_rows < size:
        parts.append(run.buffer.sample(size - demo_rows, run.rng))
    return tuple(np.concatenate(columns) for columns in zip(*parts, strict=True))


def dqfd_update(group: DQNGroup, active: np.ndarray, symmetries: Symmetries | None, *, config: DQfDConfig,
                demos: list[tuple[np.ndarray, ...]], demo_share: float) -> np.ndarray:
    """One DQfD gradient step of each active seed: round(share x batch) rows of its demonstrations (`demos[i]`:
    run i's), the rest from its own replay."""
    size = config.dqn.batch_size
    demo_rows = int(round(demo_share * size))
    batch = stacked(group, active, lambda run: dqfd_batch(run, demos[run.index], size, demo_rows), symmetries,
                    observation_columns=(3, 6))
    losses = dqfd_losses(group, batch, demo_rows, config)
    group.learner.step(losses, active, config.dqn.max_grad_norm)
    return losses.detach().cpu().numpy()


def pretrain_updates(config: DQfDConfig, transitions: int) -> int:
    """The pre-training steps: `pretrain_epochs` passes over `transitions` demonstration transitions."""
    return math.ceil(config.pretrain_epochs * transitions / config.dqn.batch_size)


def pretrain(group: DQNGroup, config: DQfDConfig, demos: list[tuple[np.ndarray, ...]], symmetries: Symmetries | None
             ) -> None:
    """Each seed's pre-training steps on its demonstrations alone (target network copied as in training): as many
    as its demonstrations call for, the seeds with fewer standing still once theirs are done."""
    counts = np.array([pretrain_updates(config, len(columns[1])) for columns in demos])
    losses = np.full(group.size, float("nan"))
    for step in range(1, int(counts.max(initial=0)) + 1):
        active = counts >= step
        losses = np.where(active, dqfd_update(group, active, symmetries, config=config, demos=demos, demo_share=1.0),
                          losses)
        update_target(group, config.dqn, np.full(group.size, step), active)
    for run, count, loss in zip(group.runs, counts, losses, strict=True):
        run.extra["pretrain_loss"], run.extra["pretrain_updates"] = float(loss), int(count)


@contextmanager
def denormals_flushed():
    """Flush denormal floats to zero inside the block (where the CPU supports it), as before it afterwards."""
    flushing = torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if flushing:
            torch.set_flush_denormal(False)


def train(request: TrainRequest) -> DQfDPolicy:
    """The registry's train function: pre-train on the demonstrations, then learn from interaction with them (a
    group of one: `train_group`)."""
    return train_group([request])[0]


def train_group(requests: list[TrainRequest]) -> list[DQfDPolicy]:
    """The requests' seeds trained together, each on its own demonstrations."""
    first = requests[0]
    config: DQfDConfig = first.algo_config
    dqn, world, device = config.run_dqn, first.world, first.device
    demos = [demonstration_transitions(r.demos, dqn.n_step, dqn.gamma, one_step=True) for r in requests]
    symmetries = world.symmetries() if dqn.augment else None
    members = [Member(r.seed, callback=r.callback, on_step=r.on_step, snapshots=r.snapshots) for r in requests]
    with denormals_flushed():
        if first.run is not None:  # resumed (one seed): its pre-training is done
            group = first.run.group
        else:
            group = start_group(world, dqn, [r.seed for r in requests], device, one_step=True)
            pretrain(group, config, demos, symmetries)
        update = partial(dqfd_update, config=config, demos=demos, demo_share=config.demo_share)
        trained = train_dqn_group(world, dqn, members, device, group=group, update=update)
    policies = []
    for request, run, columns, (network, log) in zip(requests, group.runs, demos, trained, strict=True):
        metrics = {**dqn_metrics(log), **demonstration_metrics(request.demos, columns),
                   "pretrain_updates": run.extra.get("pretrain_updates"),
                   "pretrain_loss": run.extra.get("pretrain_loss")}
        policy = DQfDPolicy(network, world, config.to_dict(), request.seed, metrics, device=device)
        if dqn.check_learning:
            check_beats_random(policy, world, request.seed, f"DQfD ({log.episodes} episodes, {log.updates} updates)",
                               "train longer (episodes, iterations) or give more demonstrations")
        policies.append(policy)
    return policies


class DQfDPolicy(DQNPolicy):
    algo = "dqfd"


ENTRY = Algorithm(name="dqfd", label="DQfD", summary="DQfD (Hester et al. 2018): DQN with demonstrations kept in "
                  "replay, n-step and large-margin losses, pre-training", config_type=DQfDConfig, train=train,
                  train_group=train_group, policy_type=DQfDPolicy, budgets=("episodes", "iterations"),
                  demonstrations=True, online=True, sweep_axes=("episodes", "iterations", "demos"))
