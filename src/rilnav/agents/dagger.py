"""DAgger (Ross et al. 2011) at RIL's label budget: behaviour cloning, then rounds in which the current BC policy
plays validation maps, the expert labels every state it visits, and BC trains further on the demonstrations plus
every label so far (the same aggregation and early stopping as RIL's IL fine-tuning, `ril._dagger`).

What makes it RIL's peer: RIL's IL part gets the demonstrations plus the expert's labels of its own DAgger rounds.
Given those counts (`labels`, or in a comparison RIL's run of the same seed), each round here takes exactly as many
labels, playing maps from the same block of validation maps until it has them and dropping the rest of the last
episode, so "RIL minus DAgger" measures the gate and the RL part, not a difference in expert labels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from rilnav.agents.il import BCConfig, fit_bc, train_bc
from rilnav.agents.policies import BCPolicy
from rilnav.agents.quality import check_beats_random
from rilnav.agents.ril import _DAGGER, _GATE_TRAIN, visited_states
from rilnav.checks import require_ints
from rilnav.demos import Demonstrations
from rilnav.memory import Need
from rilnav.worlds import StatePolicy, World


@dataclass(frozen=True)
class DAggerConfig:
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
        if self.maps * max(self.rounds, len(self.labels or ())) > _GATE_TRAIN - _DAGGER:
            raise ValueError(f"maps={self.maps} x rounds={self.rounds} is too large: DAgger has "
                             f"{_GATE_TRAIN - _DAGGER} validation maps in all")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> DAggerConfig:
        data = dict(data)
        if data.get("labels") is not None:
            data["labels"] = tuple(data["labels"])
        return cls(**(data | {"bc": BCConfig(**data["bc"])} if "bc" in data else data))


def round_labels(policy, expert: StatePolicy, world: World, seed: int, cursor: int, maps: int,
                 wanted: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(observations, expert labels, episode index, next cursor) of one round: `policy` plays `maps` validation
    maps at a time from `cursor` in the seed's DAgger block until it has `wanted` labels (None: one batch), in
    episode order, cut to exactly `wanted`."""
    base = seed * world.seeds.dataset_stride
    parts, held, episodes = [], 0, 0
    while True:
        if cursor + maps > _GATE_TRAIN:
            raise ValueError(f"DAgger ran out of validation maps collecting {wanted} labels")
        obs, labels, episode = visited_states(policy, expert, world, world.seeds.validation(maps, base + cursor))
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
    train, validation = demos.split(config.bc.validation_fraction, seed=seed)
    fit_obs, fit_actions = [train.observations], [train.actions]
    val_obs, val_actions = [validation.observations], [validation.actions]
    network = type(il.network)(world).to(device)
    network.load_state_dict(il.network.state_dict())
    policy = BCPolicy(network, world, config.bc.to_dict(), seed, device=device)
    wanted = list(config.labels) if config.labels is not None else [None] * config.rounds
    cursor, counts = _DAGGER, []
    for round_, target in enumerate(wanted):
        obs, labels, episode, cursor = round_labels(policy, expert, world, seed, cursor, config.maps, target)
        held_out = episode % 10 == 0  # whole episodes, like the demonstrations' split
        fit_obs.append(obs[~held_out])
        fit_actions.append(labels[~held_out])
        val_obs.append(obs[held_out])
        val_actions.append(labels[held_out])
        counts.append(len(labels))
        fit_bc(network, (np.concatenate(fit_obs), np.concatenate(fit_actions)),
               (np.concatenate(val_obs), np.concatenate(val_actions)), config.bc, seed=seed + round_ + 1,
               device=device, world=world, keep_start=True)
        network.eval()
    return policy, counts


def train_dagger(request):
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


def with_budget(config: DAggerConfig, episodes: int | None, iterations: int | None) -> DAggerConfig:
    return config


def unchecked(config: DAggerConfig) -> DAggerConfig:
    return replace(config, bc=replace(config.bc, check_learning=False))


def matched(ril) -> DAggerConfig:
    """DAgger in a comparison: RIL's BC, rounds and maps (its label counts come from the RIL run itself)."""
    return DAggerConfig(bc=ril.bc, rounds=ril.dagger_rounds, maps=ril.dagger_maps)


def memory(world, config: DAggerConfig, transitions: int) -> list[Need]:
    from rilnav.agents import limits

    steps = limits.typical_steps(world)
    rounds = len(config.labels) if config.labels is not None else config.rounds
    rows = transitions + (sum(config.labels) if config.labels is not None else rounds * config.maps * steps)
    return [*limits.bc_needs(world, config.bc, rows), *limits.played_need(world, config.maps, 1, "maps")]
