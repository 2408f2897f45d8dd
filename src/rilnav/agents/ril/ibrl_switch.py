"""The IBRL-style switch learner (`rilnav.agents.integration.switch`): an IL part (the comparison's BC, or one
trained here) and a critic ensemble trained from scratch by TD on the switch's own experience, bootstrapping
through the switch (`rilnav.agents.dqn.ensemble_critic`), with the demonstrations in its replay buffer first as
IBRL's are. It takes the DQN's budget (its env steps and updates are the critic's), so in a comparison it plays as
many env steps as the DQN."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from rilnav.agents.base.entry import Algorithm, LearnerConfig, Role, TrainRequest
from rilnav.agents.base.needs import heaviest, networks_need
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.bc.bc import BCConfig, bc_needs, train_bc
from rilnav.agents.dqn.config import DQNConfig, demonstration_replay_need, dqn_needs
from rilnav.agents.dqn.dqn import dqn_metrics
from rilnav.agents.dqn.ensemble_critic import CriticMember, train_critic_ensembles
from rilnav.agents.dqn.replay import demonstration_metrics, demonstration_transitions
from rilnav.agents.integration.switch import CriticEnsemble, SwitchPolicy, switch_actions
from rilnav.checks import require_bools, require_ints
from rilnav.memory import Need
from rilnav.worlds import World

MAX_HEADS = 32


@dataclass(frozen=True)
class SwitchConfig(LearnerConfig):
    """The switch's critic (its TD training: the DQN's fields), its IL part, the heads and beta."""

    dqn: DQNConfig = field(default_factory=DQNConfig)
    """The critic's training: budgets, discount, replay, exploration, target updates, each head's width."""
    bc: BCConfig = field(default_factory=BCConfig)
    """The IL part, where none is reused (in a comparison: the IL baseline of the same seed)."""
    heads: int = 5
    """Q-networks in the critic ensemble (IBRL and REDQ use a few; 1: no spread, the bound is the mean)."""
    confidence: float = 1.0
    """beta: RL's action where mean - beta * std of its advantage over IL's action, across heads, is above 0."""
    demonstrations_in_replay: bool = True
    """The demonstrations' transitions go into the critic's replay buffer before the first step (IBRL's)."""

    def __post_init__(self) -> None:
        if not isinstance(self.dqn, DQNConfig) or not isinstance(self.bc, BCConfig):
            raise ValueError("dqn must be a DQNConfig and bc a BCConfig")
        require_ints(self, ("heads",), high=MAX_HEADS)
        require_bools(self, ("demonstrations_in_replay",))
        if not isinstance(self.confidence, int | float) or isinstance(self.confidence, bool) \
                or not self.confidence >= 0:
            raise ValueError(f"confidence={self.confidence!r} must be a number >= 0 (0: the critic's greedy action "
                             "wherever it prefers it, inf: pure IL)")

    def with_budgets(self, episodes: int | None, iterations: int | None) -> SwitchConfig:
        return replace(self, dqn=self.dqn.with_budgets(episodes, iterations))

    def unchecked(self) -> SwitchConfig:
        return replace(self, dqn=self.dqn.unchecked(), bc=self.bc.unchecked())

    @classmethod
    def matched(cls, ril: Any) -> SwitchConfig:
        """The switch in a comparison: RIL's DQN (the same budget) and BC (its IL part is the IL baseline)."""
        return cls(dqn=ril.dqn, bc=ril.bc)

    def needs(self, world: World, transitions: int) -> list[Need]:
        prefill = transitions if self.demonstrations_in_replay else 0
        critic = [*dqn_needs(world, self.dqn, prefill=prefill),
                  networks_need(world, 2 * (self.heads - 1), "the critic's other heads and their targets",
                                self.dqn.hidden)]
        if prefill:
            critic.append(demonstration_replay_need(world, transitions, observations=2))
        return heaviest(bc_needs(world, self.bc, transitions), critic)

    @classmethod
    def from_dict(cls, data: dict) -> SwitchConfig:
        parts = {"dqn": DQNConfig, "bc": BCConfig}
        return cls(**{key: parts[key](**value) if key in parts else value for key, value in data.items()})


def train(request: TrainRequest) -> SwitchPolicy:
    """The registry's train function (a group of one: `train_group`)."""
    return train_group([request])[0]


def train_group(requests: list[TrainRequest]) -> list[SwitchPolicy]:
    """The requests' seeds (one world, one config) trained together, each as it would be alone: its IL part
    (reused, or behaviour cloning here), then every seed's critic ensemble trained on its own switch's experience
    in one batched learner (`ensemble_critic.train_critic_ensembles`), then each seed's learning check."""
    first = requests[0]
    config: SwitchConfig = first.algo_config
    world, device = first.world, first.device
    members, parts = [], []
    for request in requests:
        il = request.parts.get("il")
        if il is None:
            network, _ = train_bc(request.demos, config.bc, seed=request.seed, device=device)
            il = BCPolicy(network, world, config.bc.to_dict(), request.seed, device=device)
        prefill = None
        if config.demonstrations_in_replay:
            prefill = demonstration_transitions(request.demos, config.dqn.n_step, config.dqn.gamma)
        members.append(CriticMember(request.seed, _choosing(il, config.confidence), prefill))
        parts.append(il)
    trained = train_critic_ensembles(world, config.dqn, config.heads, members, device)
    policies = []
    for request, il, member, (networks, log) in zip(requests, parts, members, trained, strict=True):
        heads = [DQNPolicy(network, world, config.dqn.to_dict(), request.seed, device=device) for network in networks]
        metrics = {**dqn_metrics(log), "il_reused": "il" in request.parts, "demonstrations": request.demos.n_episodes}
        if member.prefill is not None:
            metrics |= demonstration_metrics(request.demos, member.prefill)
        policy = SwitchPolicy(CriticEnsemble(heads), il, config.confidence, world, config.to_dict(), request.seed,
                              metrics)
        if config.dqn.check_learning:
            check_beats_random(policy, world, request.seed, f"the IBRL-style switch ({log.episodes} episodes, "
                               f"{log.updates} updates)", "train longer (episodes, iterations) or check the IL part")
        policies.append(policy)
    return policies


def _choosing(il: BCPolicy, confidence: float):
    """The switch's `choose` for one seed's critic: its heads' values and its IL part's logits."""
    def choose(head_q, obs):
        return switch_actions(head_q, il.scores(obs), confidence)

    return choose


ENTRY = Algorithm(name="ibrl-switch", label="IBRL switch",
                  summary="IBRL-style switch (after Hu et al. 2023): BC's action unless the lower confidence bound of "
                  "a critic ensemble's advantage, trained by TD through the switch, favours RL's",
                  config_type=SwitchConfig, train=train, train_group=train_group, policy_type=SwitchPolicy,
                  budgets=("episodes", "iterations"), demonstrations=True, reuses=("il",), role=Role.INTEGRATION,
                  by_default=False)
