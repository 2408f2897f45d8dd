"""DAgger (Ross et al. 2011) at RIL's label budget: behaviour cloning, then rounds in which the current BC policy
plays validation maps, the expert labels every state it visits, and BC trains further on the demonstrations plus
every label so far (`aggregate`: the one aggregation loop, which RIL's IL fine-tuning runs too).

What makes it RIL's peer: RIL's IL part gets the demonstrations plus the expert's labels of its own DAgger rounds.
Given those counts (`labels`, or in a comparison RIL's run of the same seed), each round here takes exactly as many
labels, playing maps from the same block of validation maps until it has them and dropping the rest of the last
episode, so "RIL minus DAgger" measures the gate and the RL part, not a difference in expert labels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from rilnav.agents.base.entry import Algorithm, LearnerConfig, TrainRequest
from rilnav.agents.base.needs import played_need, typical_steps
from rilnav.agents.base.policies import BCPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.base.validation_maps import DAGGER
from rilnav.agents.bc.bc import BCConfig, bc_needs, fit_bc, train_bc
from rilnav.checks import require_ints
from rilnav.demos import Demonstrations
from rilnav.memory import Need
from rilnav.rollout import rollout
from rilnav.worlds import StatePolicy, World

LabelRound = Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""round -> (observations, the expert's labels, the episode each state belongs to) of one DAgger round."""


@dataclass(frozen=True)
class DAggerConfig(LearnerConfig):
    """DAgger's rounds and label budget (RIL's defaults: 2 rounds of 500 maps)."""

    bc: BCConfig = field(default_factory=BCConfig)
    rounds: int = 2
    """DAgger rounds after the first behaviour cloning (ignored when `labels` is given: one round per count)."""
    maps: int = 500
    """Validation maps played at a time in a round."""
    labels: tuple[int, ...] | None = None
    """Expert labels per round (RIL's `dagger_transitions`); None: every state of `maps` maps each round."""

    def __post_init__(self) -> None:
        require_ints(self, ("rounds",), low=0)
        require_ints(self, ("maps",))
        if self.labels is not None:
            labels = tuple(self.labels)
            if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in labels):
                raise ValueError(f"labels={self.labels!r} must be a list of integers >= 1 or None")
            object.__setattr__(self, "labels", labels)
        if self.maps * max(self.rounds, len(self.labels or ())) > DAGGER.size:
            raise ValueError(f"maps={self.maps} x rounds={self.rounds} is too large: DAgger has "
                             f"{DAGGER.size} validation maps in all")

    def unchecked(self) -> DAggerConfig:
        return replace(self, bc=self.bc.unchecked())

    @classmethod
    def matched(cls, ril: Any) -> DAggerConfig:
        """DAgger in a comparison: RIL's BC, rounds and maps (its label counts come from the RIL run itself)."""
        return cls(bc=ril.bc, rounds=ril.dagger_rounds, maps=ril.dagger_maps)

    def needs(self, world: World, transitions: int) -> list[Need]:
        rounds = len(self.labels) if self.labels is not None else self.rounds
        labelled = sum(self.labels) if self.labels is not None else rounds * self.maps * typical_steps(world)
        return [*bc_needs(world, self.bc, transitions + labelled),
                *played_need(world, self.maps, 1, "maps", self.bc.hidden)]

    @classmethod
    def from_dict(cls, data: dict) -> DAggerConfig:
        data = dict(data)
        if data.get("labels") is not None:
            data["labels"] = tuple(data["labels"])
        return cls(**(data | {"bc": BCConfig(**data["bc"])} if "bc" in data else data))


def visited_states(policy: Any, expert: StatePolicy, world: World, seeds: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every state `policy` visits in one episode per map: observations, the expert's actions there, and
    the index of the episode each belongs to (in the order visited: step by step across the maps)."""
    seen_obs, seen_labels, seen_episode = [], [], []

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()
        seen_obs.append(obs[rows].copy())
        seen_labels.append(np.asarray(expert.act_state(batch.state))[rows])
        seen_episode.append(rows)
        return policy.act(obs)[rows]

    rollout(world, seeds, choose)
    return np.concatenate(seen_obs), np.concatenate(seen_labels).astype(np.int64), np.concatenate(seen_episode)


def copied_network(network: torch.nn.Module, world: World, device: torch.device) -> torch.nn.Module:
    """A new network of the same kind with `network`'s weights (the original is left as it is)."""
    copy = type(network)(world, network.hidden).to(device)
    copy.load_state_dict(network.state_dict())
    return copy


def aggregate(network: torch.nn.Module, demos: Demonstrations, bc: BCConfig, seed: int, device: torch.device,
              world: World, label_round: LabelRound, rounds: int) -> list[int]:
    """DAgger's aggregation, training `network` in place: each round labels states (`label_round`, played by a
    policy of `network` as it is then), holds out every tenth episode's, and fits BC further on the
    demonstrations plus every label so far, its start competing (`keep_start`); returns the labels per round."""
    train, validation = demos.split(bc.validation_fraction, seed=seed)
    fit_obs, fit_actions = [train.observations], [train.actions]
    val_obs, val_actions = [validation.observations], [validation.actions]
    counts = []
    for round_ in range(rounds):
        obs, labels, episode = label_round(round_)
        held_out = episode % 10 == 0  # whole episodes, like the demonstrations' split
        fit_obs.append(obs[~held_out])
        fit_actions.append(labels[~held_out])
        val_obs.append(obs[held_out])
        val_actions.append(labels[held_out])
        counts.append(len(labels))
        fit_bc(network, (np.concatenate(fit_obs), np.concatenate(fit_actions)),
               (np.concatenate(val_obs), np.concatenate(val_actions)), bc, seed=seed + round_ + 1,
               device=device, world=world, keep_start=True)
        network.eval()
    return counts


def round_labels(policy, expert: StatePolicy, world: World, seed: int, cursor: int, maps: int,
                 wanted: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(observations, expert labels, episode index, next cursor) of one round: `policy` plays `maps` maps at a
    time from `cursor` in the seed's DAgger block until it has `wanted` labels (None: one batch), in episode
    order, cut to exactly `wanted`."""
    parts, held, episodes = [], 0, 0
    while True:
        if cursor + maps > DAGGER.size:
            raise ValueError(f"DAgger ran out of validation maps collecting {wanted} labels")
        obs, labels, episode = visited_states(policy, expert, world, DAGGER.maps(world, seed, maps, skip=cursor))
        order = np.argsort(episode, kind="stable")
        parts.append((obs[order], labels[order], episode[order] + episodes))
        held, episodes, cursor = held + len(labels), episodes + maps, cursor + maps
        if wanted is None or held >= wanted:
            break
    obs, labels, episode = (np.concatenate(column) for column in zip(*parts, strict=True))
    count = len(labels) if wanted is None else wanted
    return obs[:count], labels[:count], episode[:count], cursor


def dagger(world: World, config: DAggerConfig, demos: Demonstrations, seed: int, il: BCPolicy,
           device: torch.device) -> tuple[BCPolicy, list[int]]:
    """The DAgger rounds from the BC policy `il` (left as it is); returns the new policy and labels per round."""
    expert = world.require_expert("DAgger's expert labels")
    network = copied_network(il.network, world, device)
    policy = BCPolicy(network, world, config.bc.to_dict(), seed, device=device)
    wanted = list(config.labels) if config.labels is not None else [None] * config.rounds
    cursor = 0

    def label_round(round_: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nonlocal cursor
        obs, labels, episode, cursor = round_labels(policy, expert, world, seed, cursor, config.maps, wanted[round_])
        return obs, labels, episode

    counts = aggregate(network, demos, config.bc, seed, device, world, label_round, len(wanted))
    return policy, counts


def train(request: TrainRequest) -> DAggerPolicy:
    """The registry's train function: BC (the reused IL policy, or a fresh fit), then the DAgger rounds; with a
    RIL run of the same seed in `parts`, its label counts."""
    config: DAggerConfig = request.algo_config
    world, device, seed = request.world, request.device, request.seed
    ril = request.parts.get("ril")
    if ril is not None:
        config = replace(config, labels=tuple(int(n) for n in ril.metrics["dagger_transitions"]) or None,
                         rounds=len(ril.metrics["dagger_transitions"]))
    il = request.parts.get("il")
    if il is None:
        network, _ = train_bc(request.demos, config.bc, seed=seed, device=device)
        il = BCPolicy(network, world, config.bc.to_dict(), seed, device=device)
    policy, counts = dagger(world, config, request.demos, seed, il, device)
    policy = DAggerPolicy(policy.network, world, config.to_dict(), seed,
                          {"demonstrations": request.demos.n_episodes, "transitions": request.demos.n_transitions,
                           "dagger_labels": counts, "expert_labels": request.demos.n_transitions + sum(counts)},
                          device=device)
    if config.bc.check_learning:
        check_beats_random(policy, world, seed, f"DAgger ({len(counts)} rounds, {sum(counts)} labels)",
                           "give more demonstrations or rounds")
    return policy


class DAggerPolicy(BCPolicy):
    algo = "dagger"


ENTRY = Algorithm(name="dagger", label="DAgger", summary="DAgger (Ross et al. 2011): BC plus expert labels of the "
                  "states it visits, as many as RIL's IL part gets", config_type=DAggerConfig, train=train,
                  policy_type=DAggerPolicy, demonstrations=True, labels=True, reuses=("il", "ril"),
                  sweep_axes=("episodes", "demos"))
