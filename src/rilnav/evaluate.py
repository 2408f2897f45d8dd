"""Evaluation on a fixed list of seeded test maps: every policy is measured on the same maps, all at once.

Metrics (DESIGN.md, "Evaluation protocol"): success rate (share of episodes reaching the goal), collision rate
(share with at least one collision), average reward (mean episode return), time to goal (mean steps of the
successful episodes, and mean wall seconds the policy spent deciding them), timeout rate (share truncated).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields

import numpy as np

from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.policy import Policy, StatePolicy
from rilnav.seeds import test_seeds as default_test_seeds


@dataclass(frozen=True)
class EvalResult:
    """Metrics over `episodes` test maps (one episode each)."""

    success_rate: float
    collision_rate: float
    average_reward: float
    time_to_goal_steps: float
    """Mean steps of the successful episodes (NaN when none succeeded)."""
    time_to_goal_seconds: float
    """Mean wall seconds of the policy's decisions in the successful episodes (NaN when none succeeded)."""
    timeout_rate: float
    episodes: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready (NaN becomes None)."""
        return {key: (None if isinstance(v, float) and np.isnan(v) else v) for key, v in asdict(self).items()}


METRIC_KEYS = tuple(field.name for field in fields(EvalResult))
"""The metrics of an evaluation, in order: the JSON keys of `rilnav eval` and the results database's columns."""


@dataclass(frozen=True)
class EpisodeOutcomes:
    """Per-episode results of one evaluation, in test-seed order."""

    returns: np.ndarray
    steps: np.ndarray
    success: np.ndarray
    collided: np.ndarray
    truncated: np.ndarray
    decision_seconds: np.ndarray

    def summary(self) -> EvalResult:
        n = len(self.returns)
        won = self.success
        return EvalResult(
            success_rate=float(won.mean()),
            collision_rate=float(self.collided.mean()),
            average_reward=float(self.returns.mean()),
            time_to_goal_steps=float(self.steps[won].mean()) if won.any() else float("nan"),
            time_to_goal_seconds=float(self.decision_seconds[won].mean()) if won.any() else float("nan"),
            timeout_rate=float(self.truncated.mean()),
            episodes=n,
        )


def run_episodes(policy: Policy | StatePolicy, config: GridNavConfig, seeds: np.ndarray) -> EpisodeOutcomes:
    """One episode per seed, all envs stepped together until each has ended."""
    state = core.reset(config, seeds)
    batch = state.batch_size
    obs = np.empty((batch, *core.observation_shape(config)), dtype=core.observation_dtype(config))
    active = np.ones(batch, dtype=np.bool_)
    returns = np.zeros(batch)
    collided = np.zeros(batch, dtype=np.bool_)
    success = np.zeros(batch, dtype=np.bool_)
    truncated = np.zeros(batch, dtype=np.bool_)
    steps = np.zeros(batch, dtype=np.int64)
    seconds = np.zeros(batch)
    uses_state = isinstance(policy, StatePolicy)
    while active.any():
        start = time.perf_counter()
        if uses_state:
            actions = policy.act_state(state)
        else:
            core.observe_into(state, obs)
            actions = policy.act(obs)
        seconds[active] += (time.perf_counter() - start) / active.sum()
        result = core.step_inplace(state, np.asarray(actions, dtype=np.int64))
        returns[active] += result.reward[active]
        collided[active] |= result.collision[active]
        steps[active] += 1
        ended = active & (result.terminated | result.truncated)
        success[ended] = result.success[ended]
        truncated[ended] = result.truncated[ended]
        active &= ~ended
    return EpisodeOutcomes(returns, steps, success, collided, truncated, seconds)


def play_episodes(config: GridNavConfig, seeds: np.ndarray,
                  choose: Callable[[core.EnvState, np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """One episode per seed, all stepped together; returns each episode's return.

    `choose(state, obs, rows)` gives the actions of the envs still playing (`rows`; `obs` holds every env's
    observation) and may record what it sees: the loop for rollouts that collect data rather than metrics."""
    state = core.reset(config, seeds)
    obs = np.empty((state.batch_size, *core.observation_shape(config)), dtype=core.observation_dtype(config))
    active = np.ones(state.batch_size, dtype=np.bool_)
    returns = np.zeros(state.batch_size)
    while active.any():
        core.observe_into(state, obs)
        rows = np.flatnonzero(active)
        actions = np.zeros(state.batch_size, dtype=np.int64)
        actions[rows] = choose(state, obs, rows)
        result = core.step_inplace(state, actions)
        returns[rows] += result.reward[rows]
        active &= ~(result.terminated | result.truncated)
    return returns


def evaluate(policy: Policy | StatePolicy, config: GridNavConfig, test_seeds: np.ndarray | None = None,
             n_maps: int = 500) -> EvalResult:
    """Metrics of `policy` on the test maps (default: the first `n_maps` of the fixed test range).

    A policy, world or seed list that cannot be evaluated raises `ValueError` saying why."""
    if not callable(getattr(policy, "act_state", None)) and not callable(getattr(policy, "act", None)):
        raise ValueError(f"policy must have act(observations) or act_state(state), got {type(policy).__name__}")
    if not isinstance(config, GridNavConfig):
        raise ValueError(f"config must be a GridNavConfig, got {type(config).__name__}")
    trained_in = getattr(policy, "world", None)  # rilnav's learners know the world they were trained in
    if isinstance(trained_in, GridNavConfig) and not isinstance(policy, StatePolicy) \
            and core.observation_shape(trained_in) != core.observation_shape(config):
        raise ValueError(f"the policy takes {trained_in.obs_mode} observations of shape "
                         f"{core.observation_shape(trained_in)}, the world gives {config.obs_mode} observations of "
                         f"shape {core.observation_shape(config)}")
    if test_seeds is None:
        if isinstance(n_maps, bool) or not isinstance(n_maps, int) or n_maps < 1:
            raise ValueError(f"n_maps={n_maps!r} must be an integer >= 1")
        seeds = default_test_seeds(n_maps)
    else:
        seeds = core.as_seeds(test_seeds if isinstance(test_seeds, np.ndarray) else list(test_seeds))
    return run_episodes(policy, config, seeds).summary()
