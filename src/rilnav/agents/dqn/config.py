"""The DQN's hyper-parameters (`DQNConfig`), the config of a learner built on the DQN (`WithDQN`), and what a
DQN run holds in memory at its peak (networks, the replay buffer, update batches, the training envs)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from rilnav.agents.base.entry import LearnerConfig
from rilnav.agents.base.networks import Q_HIDDEN, check_hidden
from rilnav.agents.base.needs import TRAINED_COPIES, TRANSITION_BYTES, networks_need, observation_fields, row_bytes
from rilnav.checks import require_bools, require_ints, require_numbers
from rilnav.memory import Need
from rilnav.seeds import DATASET_STRIDE
from rilnav.worlds import World


@dataclass(frozen=True)
class DQNConfig(LearnerConfig):
    """DQN hyper-parameters; invalid values raise `ValueError` naming the field."""

    section = "dqn"  # (not a field: the kind of part `--set dqn.FIELD` and `[algorithm.dqn]` set)

    episodes: int | None = 1000
    """Stop after this many finished training episodes (None: no episode limit)."""
    hidden: tuple[int, ...] = Q_HIDDEN
    """The Q-network's layer widths (docs/algorithms.md, "Network width")."""
    iterations: int | None = None
    """Stop after this many gradient updates (None: no update limit)."""
    env_steps: int | None = None
    """Stop after this many env transitions collected (None: no limit): a budget every learner can be given alike,
    whatever its replay ratio."""
    num_envs: int = 16
    """Environments stepped together to collect experience."""
    replay_ratio: float = 0.5
    """Gradient updates per collected transition (0.5 chosen across 7 worlds at their budgets, at a quarter of
    ratio 2's compute; docs/algorithms.md, "The DQN defaults")."""
    batch_size: int = 128
    """Transitions per gradient update."""
    buffer_size: int = 50_000
    """Replay capacity in transitions."""
    learning_starts: int = 1_000
    """Transitions collected before the first update."""
    learning_rate: float = 1e-3
    """Adam step size."""
    gamma: float = 0.97
    """Discount (0.97 chosen across 7 worlds: 0.9's horizon of about 10 steps left RL at chance in `rooms`;
    docs/algorithms.md, "The DQN defaults")."""
    n_step: int = 1
    """Steps of real reward in each target before bootstrapping (n-step returns)."""
    target_update_interval: int = 100
    """Gradient updates between hard copies of the online network into the target network."""
    target_tau: float | None = None
    """If set, a soft (Polyak) target update by this fraction after every gradient update instead."""
    epsilon_start: float = 1.0
    """Exploration at the start."""
    epsilon_end: float = 0.05
    """Exploration after the decay."""
    epsilon_decay_steps: int = 2_500
    """Env transitions over which epsilon decays linearly (a fixed count, not a share of the budget)."""
    exploration_fraction: float | None = None
    """If set, epsilon decays over this share of the `env_steps` budget instead (as Stable-Baselines3's
    `exploration_fraction`), so exploration scales with the budget; needs `env_steps`. Such a run is no prefix
    of a longer one, so `Snapshots` (learning curves from one run) refuse it."""
    double_q: bool = True
    """Double-DQN targets (the online network picks the next action, the target network values it); False: the
    original DQN's max over the target network, as Stable-Baselines3's DQN does."""
    max_grad_norm: float = 10.0
    """Gradient clipping."""
    augment: bool = True
    """Replay each sampled transition in a random mirrored frame of the map, in worlds that have symmetries
    (GridNav's mirrors; measured: median success 0.886 -> 0.928 over 5 seeds, docs/algorithms.md)."""
    check_learning: bool = True
    """After training, the greedy policy must beat random actions on held-out validation maps, or training
    raises `FitFailed` (`quality.check_beats_random`) instead of returning a policy that acts at chance."""

    def __post_init__(self) -> None:
        check_hidden(self)
        require_ints(self, ("episodes", "iterations", "env_steps"), optional=True)
        if self.episodes is None and self.iterations is None and self.env_steps is None:
            raise ValueError("give a budget: episodes, iterations or env_steps")
        require_ints(self, ("num_envs", "batch_size", "buffer_size", "target_update_interval", "epsilon_decay_steps",
                            "n_step"))
        require_ints(self, ("learning_starts",), low=0)
        require_bools(self, ("augment", "check_learning", "double_q"))
        if self.target_tau is not None and not (isinstance(self.target_tau, float) and 0 < self.target_tau <= 1):
            raise ValueError(f"target_tau={self.target_tau!r} must be a float in (0, 1] or None")
        require_numbers(self, ("replay_ratio",), 0, 1e3, low_open=True)
        require_numbers(self, ("learning_rate",), 0, 1, low_open=True)
        require_numbers(self, ("max_grad_norm",), 0, 1e6, low_open=True)
        require_numbers(self, ("gamma", "epsilon_start", "epsilon_end"), 0, 1)
        if self.exploration_fraction is not None:
            require_numbers(self, ("exploration_fraction",), 0, 1, low_open=True)
            if self.env_steps is None:
                raise ValueError(f"exploration_fraction={self.exploration_fraction!r} is a share of the env_steps "
                                 "budget: give env_steps too, or leave it unset (epsilon_decay_steps applies)")
        if self.num_envs > DATASET_STRIDE:
            raise ValueError(f"num_envs={self.num_envs} is too large: allowed 1..{DATASET_STRIDE} (the envs start on "
                             "distinct training maps of one dataset seed)")
        if self.learning_starts > self.buffer_size:
            raise ValueError(f"learning_starts={self.learning_starts} exceeds buffer_size={self.buffer_size}: the "
                             "buffer could never hold that many transitions, so no update would ever run")

    def with_budgets(self, episodes: int | None, iterations: int | None) -> DQNConfig:
        """This config with these budgets (both None: as it is)."""
        if episodes is None and iterations is None:
            return self
        return DQNConfig(**{**self.to_dict(), "episodes": episodes, "iterations": iterations})

    @property
    def decay_steps(self) -> float:
        """Env transitions over which epsilon decays: `exploration_fraction` of `env_steps`, else
        `epsilon_decay_steps`."""
        if self.exploration_fraction is None:
            return self.epsilon_decay_steps
        return max(self.exploration_fraction * self.env_steps, 1.0)

    @property
    def run_dqn(self) -> DQNConfig:
        """The DQN config its run trains with (what a training checkpoint holds): itself."""
        return self

    @classmethod
    def matched(cls, ril: Any) -> DQNConfig:
        return ril.dqn

    def needs(self, world: World, transitions: int) -> list[Need]:
        return dqn_needs(world, self)


@dataclass(frozen=True)
class WithDQN(LearnerConfig):
    """A learner built on the DQN training loop, its `dqn` field the DQN it runs (DQfD, JSRL, SQIL): the budgets
    and the learning check are that DQN's, and in a comparison it is RIL's DQN."""

    dqn: DQNConfig = field(default_factory=DQNConfig)

    def with_budgets(self, episodes: int | None, iterations: int | None) -> Any:
        return replace(self, dqn=self.dqn.with_budgets(episodes, iterations))

    def unchecked(self) -> Any:
        return replace(self, dqn=self.dqn.unchecked())

    @property
    def run_dqn(self) -> DQNConfig:
        return self.dqn

    @classmethod
    def matched(cls, ril: Any) -> Any:
        return cls(dqn=ril.dqn)

    @classmethod
    def from_dict(cls, data: dict) -> Any:
        return cls(**(data | {"dqn": DQNConfig(**data["dqn"])} if "dqn" in data else data))


def replay_rows(world: World, config: DQNConfig, prefill: int = 0) -> int:
    """The most transitions the replay buffer will hold: `buffer_size`, or what the budget can collect when
    that is less (the buffer grows with the transitions stored)."""
    envs = config.num_envs
    collected = math.inf
    if config.episodes is not None:  # finished episodes overshoot by < num_envs, and num_envs are in flight
        collected = (config.episodes + 2 * envs) * world.max_steps
    if config.iterations is not None:  # updates start at learning_starts (n-step lag), then replay_ratio a step
        collected = min(collected, config.learning_starts + envs * (config.n_step + 3)
                        + math.ceil(config.iterations / config.replay_ratio))
    if config.env_steps is not None:  # the last step may overshoot by fewer than num_envs
        collected = min(collected, config.env_steps + envs)
    return int(min(config.buffer_size, prefill + collected))


def dqn_needs(world: World, config: DQNConfig, transitions: int = 0, prefill: int = 0) -> list[Need]:
    """A DQN run: networks, replay buffer (with `prefill` demonstration transitions), update batches, envs."""
    obs, pending = world.observation_bytes, min(config.n_step, world.max_steps) * world.observation_bytes
    hidden = config.hidden
    update = 4 * obs + row_bytes(world, True, hidden) + 2 * row_bytes(world, hidden=hidden)  # rows, 1 + 2 passes
    acting = world.episode_bytes + 3 * obs + row_bytes(world, hidden=hidden) + pending
    rows, size = replay_rows(world, config, prefill), observation_fields(world)
    held = "buffer_size" if rows == config.buffer_size else "the training budget"
    return [networks_need(world, TRAINED_COPIES, hidden=hidden),
            Need("replay buffer", rows * (2 * obs + TRANSITION_BYTES), f"{held}; {size}"),
            Need("update batches", config.batch_size * update, f"batch_size; {size}"),
            Need("training envs", config.num_envs * acting, f"num_envs; {size}")]


def demonstration_replay_need(world: World, transitions: int, observations: int, columns: int = 1) -> Need:
    """Demonstration transitions kept in replay rows of their own: `observations` observation columns and
    `columns` sets of the other columns (DQfD's rows carry a 1-step target beside the n-step one)."""
    return Need("demonstration replay",
                transitions * (observations * world.observation_bytes + columns * TRANSITION_BYTES),
                "the demonstrations' size")
