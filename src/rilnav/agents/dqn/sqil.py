"""SQIL, Soft Q Imitation Learning (Reddy et al. 2020), in its discrete form on rilnav's DQN.

Imitation by reinforcement learning with a constant reward: demonstration transitions are replayed with reward +1,
the agent's own with reward 0 (the env's reward is never used for learning), and every batch is half of each.
The Q-learning is rilnav's Double DQN (epsilon-greedy, Huber loss), as imitation's SQIL uses SB3's DQN.
Episode ends are absorbing states that keep their side's reward (Kostrikov et al. 2019's treatment, which SQIL's
constant rewards need): a demonstration's last transition is worth 1 / (1 - gamma), as if the +1 went on forever,
and the agent's own terminal transitions 0. Without it, reaching the goal ends the +1 stream, so the learned
policy avoids the goal (measured: success 0.000 on the default world after 300 and 500 episodes). The env's reward
only scores the policy (evaluation, the learning check).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from rilnav.agents.base.entry import Algorithm, TrainRequest
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.dqn.config import DQNConfig, WithDQN, demonstration_replay_need, dqn_needs
from rilnav.agents.dqn.dqn import (DQNGroup, DQNRun, Member, dqn_metrics, stacked, td_losses,
                                   train_dqn_group)
from rilnav.agents.dqn.replay import demonstration_metrics, demonstration_transitions
from rilnav.checks import require_numbers
from rilnav.env.symmetry import Symmetries
from rilnav.memory import Need
from rilnav.worlds import World

DEMO_REWARD = 1.0
AGENT_REWARD = 0.0


@dataclass(frozen=True)
class SQILConfig(WithDQN):
    """SQIL's hyper-parameters: the DQN it runs, and the demonstrations' share of each batch (the paper's half)."""

    dqn: DQNConfig = field(default_factory=DQNConfig)
    demo_share: float = 0.5

    def __post_init__(self) -> None:
        require_numbers(self, ("demo_share",), 0, 1, low_open=True)
        if self.dqn.gamma >= 1:
            raise ValueError(f"dqn.gamma={self.dqn.gamma} must be below 1 for SQIL (its absorbing states are worth "
                             "1 / (1 - gamma))")

    def needs(self, world: World, transitions: int) -> list[Need]:
        return [*dqn_needs(world, self.dqn), demonstration_replay_need(world, transitions, observations=2)]


def sqil_demonstrations(demos, n_step: int, gamma: float) -> tuple[np.ndarray, ...]:
    """The demonstrations as replay columns with SQIL's rewards: +1 a step, and a terminal transition's return
    that of the absorbing state's endless +1, 1 / (1 - gamma) (sum_k<m gamma^k + gamma^m / (1 - gamma))."""
    columns = list(demonstration_transitions(demos, n_step, gamma, reward=DEMO_REWARD))
    terminal = columns[4] == 0.0
    columns[2] = np.where(terminal, DEMO_REWARD / (1.0 - gamma), columns[2]).astype(np.float32)
    return tuple(columns)


def sqil_batch(run: DQNRun, demos: tuple[np.ndarray, ...], batch_size: int, demo_share: float
               ) -> tuple[np.ndarray, ...]:
    """A batch of round(share x size) demonstration rows (their +1 rewards as stored) and agent rows whose
    returns are set to 0, in that order."""
    demo_rows = int(round(demo_share * batch_size))
    rows = run.rng.integers(0, len(demos[1]), size=demo_rows)
    demo = tuple(column[rows] for column in demos)
    agent = list(run.buffer.sample(batch_size - demo_rows, run.rng))
    agent[2] = np.full_like(agent[2], AGENT_REWARD)  # n-step returns of zero rewards are zero
    return tuple(np.concatenate(pair) for pair in zip(demo, agent, strict=True))


def sqil_update(group: DQNGroup, active: np.ndarray, symmetries: Symmetries | None, *, config: SQILConfig,
                demos: list[tuple[np.ndarray, ...]]) -> np.ndarray:
    """One gradient step of each active seed on its SQIL batch (`demos[i]`: run i's demonstrations)."""
    def sample(run: DQNRun) -> tuple[np.ndarray, ...]:
        return sqil_batch(run, demos[run.index], config.dqn.batch_size, config.demo_share)

    losses = td_losses(group.learner, stacked(group, active, sample, symmetries), config.dqn.double_q)
    group.learner.step(losses, active, config.dqn.max_grad_norm)
    return losses.detach().cpu().numpy()


def train(request: TrainRequest) -> SQILPolicy:
    """The registry's train function: a Q-network trained on SQIL's rewards (a group of one: `train_group`)."""
    return train_group([request])[0]


def train_group(requests: list[TrainRequest]) -> list[SQILPolicy]:
    """The requests' seeds trained together, each on its own demonstrations."""
    first = requests[0]
    config: SQILConfig = first.algo_config
    world, device, dqn = first.world, first.device, config.dqn
    demos = [sqil_demonstrations(r.demos, dqn.n_step, dqn.gamma) for r in requests]
    update = partial(sqil_update, config=config, demos=demos)
    members = [Member(r.seed, callback=r.callback, on_step=r.on_step, snapshots=r.snapshots) for r in requests]
    group = first.run.group if first.run is not None else None
    trained = train_dqn_group(world, dqn, members, device, group=group, update=update)
    policies = []
    for request, columns, (network, log) in zip(requests, demos, trained, strict=True):
        metrics = {**dqn_metrics(log), **demonstration_metrics(request.demos, columns)}
        policy = SQILPolicy(network, world, config.to_dict(), request.seed, metrics, device=device)
        if dqn.check_learning:
            check_beats_random(policy, world, request.seed, f"SQIL ({log.episodes} episodes, {log.updates} updates)",
                               "train longer (episodes, iterations) or give more demonstrations")
        policies.append(policy)
    return policies


class SQILPolicy(DQNPolicy):
    algo = "sqil"


ENTRY = Algorithm(name="sqil", label="SQIL", summary="SQIL (Reddy et al. 2020): DQN with reward 1 on "
                  "demonstrations, 0 on its own transitions", config_type=SQILConfig, train=train,
                  train_group=train_group, policy_type=SQILPolicy, budgets=("episodes", "iterations"),
                  demonstrations=True, online=True, sweep_axes=("episodes", "iterations", "demos"))
