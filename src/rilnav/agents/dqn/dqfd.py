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
from rilnav.agents.dqn.config import WithDQN, demonstration_replay_need, dqn_needs, replay_rows
from rilnav.agents.dqn.dqn import (DQNConfig, DQNRun, dqn_metrics, gradient_step, mirrored, start_run, td_targets,
                                   train_dqn, update_target)
from rilnav.agents.dqn.replay import demonstration_transitions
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
    every other action's by at least `margin`."""
    penalty = torch.full_like(q_values, margin)
    penalty.scatter_(1, actions[:, None], 0.0)
    return (q_values + penalty).max(dim=1).values - q_values.gather(1, actions[:, None]).squeeze(1)


def dqfd_loss(run: DQNRun, batch: tuple[np.ndarray, ...], demo_rows: int, config: DQfDConfig,
              device: torch.device) -> torch.Tensor:
    """J of a batch whose first `demo_rows` rows are demonstrations (columns of a `one_step` replay buffer)."""
    obs, actions, returns, next_obs, discounts, one_reward, one_next, one_discount = (
        torch.as_tensor(x, device=device) for x in batch)
    q_all = run.q_net(obs)
    q = q_all.gather(1, actions[:, None]).squeeze(1)
    # Both targets in one pass of each network over the n-step and the 1-step next observations.
    targets = td_targets(run.q_net, run.target_net, torch.cat([returns, one_reward]),
                         torch.cat([next_obs, one_next]), torch.cat([discounts, one_discount]))
    n_target, one_target = targets[:len(q)], targets[len(q):]
    one_step = nn.functional.smooth_l1_loss(q, one_target)
    n_step = nn.functional.smooth_l1_loss(q, n_target)
    loss = one_step + config.n_step_weight * n_step
    if demo_rows:
        loss = loss + config.margin_weight * margin_loss(q_all[:demo_rows], actions[:demo_rows], config.margin).mean()
    if config.l2:
        loss = loss + config.l2 * sum((p ** 2).sum() for name, p in run.q_net.named_parameters() if "weight" in name)
    return loss


def dqfd_update(run: DQNRun, symmetries: Symmetries | None, *, config: DQfDConfig, demos: tuple[np.ndarray, ...],
                device: torch.device, demo_share: float) -> float:
    """One DQfD gradient step: round(share x batch) demonstration rows, the rest from the agent's replay."""
    size = config.dqn.batch_size
    demo_rows = int(round(demo_share * size))
    rows = run.rng.integers(0, len(demos[1]), size=demo_rows)
    parts = [tuple(column[rows] for column in demos)]
    if demo_rows < size:
        parts.append(run.buffer.sample(size - demo_rows, run.rng))
    batch = tuple(np.concatenate(columns) for columns in zip(*parts, strict=True))
    if symmetries is not None:
        batch = mirrored(batch, symmetries, run.rng, observation_columns=(3, 6))
    return gradient_step(run.q_net, run.optimizer, dqfd_loss(run, batch, demo_rows, config, device),
                         config.dqn.max_grad_norm)


def pretrain_updates(config: DQfDConfig, transitions: int) -> int:
    """The pre-training steps: `pretrain_epochs` passes over `transitions` demonstration transitions."""
    return math.ceil(config.pretrain_epochs * transitions / config.dqn.batch_size)


def pretrain(run: DQNRun, config: DQfDConfig, demos: tuple[np.ndarray, ...], symmetries: Symmetries | None,
             device: torch.device) -> float:
    """The pre-training steps on demonstrations alone (target network copied as in training); the last loss."""
    loss, updates = float("nan"), pretrain_updates(config, len(demos[1]))
    for step in range(1, updates + 1):
        loss = dqfd_update(run, symmetries, config=config, demos=demos, device=device, demo_share=1.0)
        update_target(run, config.dqn, step)
    run.extra["pretrain_loss"] = loss
    run.extra["pretrain_updates"] = updates
    return loss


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
    """The registry's train function: pre-train on the demonstrations, then learn from interaction with them."""
    with denormals_flushed():
        network, log, run, demos = _train(request)
    config: DQfDConfig = request.algo_config
    world, device, seed, dqn = request.world, request.device, request.seed, config.run_dqn
    metrics = {**dqn_metrics(log), "demonstrations": request.demos.n_episodes,
               "demonstration_transitions": int(len(demos[1])), "pretrain_updates": run.extra.get("pretrain_updates"),
               "pretrain_loss": run.extra.get("pretrain_loss")}
    policy = DQfDPolicy(network, world, config.to_dict(), seed, metrics, device=device)
    if dqn.check_learning:
        check_beats_random(policy, world, seed, f"DQfD ({log.episodes} episodes, {log.updates} updates)",
                           "train longer (episodes, iterations) or give more demonstrations")
    return policy


def _train(request):
    """Pre-training (unless the run is resumed) and interaction: (network, log, run, demonstration columns)."""
    config: DQfDConfig = request.algo_config
    world, device, seed = request.world, request.device, request.seed
    dqn = config.run_dqn
    demos = demonstration_transitions(request.demos, dqn.n_step, dqn.gamma, one_step=True)
    symmetries = world.symmetries() if dqn.augment else None
    run = request.run
    if run is None:
        run = start_run(world, dqn, seed, device, one_step=True)
        pretrain(run, config, demos, symmetries, device)
    update = partial(dqfd_update, config=config, demos=demos, device=device, demo_share=config.demo_share)
    network, log = train_dqn(world, dqn, seed=seed, device=device, callback=request.callback, run=run,
                             on_step=request.on_step, update=update)
    return network, log, run, demos


class DQfDPolicy(DQNPolicy):
    algo = "dqfd"


ENTRY = Algorithm(name="dqfd", label="DQfD", summary="DQfD (Hester et al. 2018): DQN with demonstrations kept in "
                  "replay, n-step and large-margin losses, pre-training", config_type=DQfDConfig, train=train,
                  policy_type=DQfDPolicy, budgets=("episodes", "iterations"), demonstrations=True, online=True,
                  sweep_axes=("episodes", "iterations", "demos"))
