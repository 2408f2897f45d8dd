"""Evaluation on a fixed list of seeded test maps: every policy is measured on the same maps, all at once, in
the one rollout loop (`rilnav.rollout`, which states the metrics)."""

from __future__ import annotations

import numpy as np

from rilnav.env.config import GridNavConfig
from rilnav.memory import require_memory
from rilnav.policy import Policy, StatePolicy
from rilnav.rollout import METRIC_KEYS, EpisodeOutcomes, EvalResult, batch_need, policy_choice, rollout
from rilnav.seeds import as_seeds
from rilnav.worlds import World, as_world

__all__ = ["METRIC_KEYS", "EpisodeOutcomes", "EvalResult", "evaluate", "run_episodes"]


def run_episodes(policy: Policy | StatePolicy, world: World, seeds: np.ndarray) -> EpisodeOutcomes:
    """One episode per seed, all envs stepped together until each has ended."""
    return rollout(world, world_seeds(seeds), policy_choice(policy))


def world_seeds(seeds: np.ndarray | list[int]) -> np.ndarray:
    """Map seeds as uint64, refusing negative or oversized ones with a clear message."""
    return as_seeds(seeds if isinstance(seeds, np.ndarray) else list(seeds))


def evaluate(policy: Policy | StatePolicy, world: World | GridNavConfig | str,
             test_seeds: np.ndarray | None = None, n_maps: int = 500) -> EvalResult:
    """Metrics of `policy` on the test maps (default: the first `n_maps` of the fixed test range).

    A policy, world or seed list that cannot be evaluated raises `ValueError` saying why."""
    if not callable(getattr(policy, "act_state", None)) and not callable(getattr(policy, "act", None)):
        raise ValueError(f"policy must have act(observations) or act_state(state), got {type(policy).__name__}")
    if not isinstance(world, (World, GridNavConfig, str)):
        raise ValueError(f"world must be a GridNavConfig, a World or a registered env id, got {type(world).__name__}")
    world = as_world(world)
    trained_in = getattr(policy, "world", None)  # rilnav's learners know the world they were trained in
    if isinstance(trained_in, World) and not callable(getattr(policy, "act_state", None)) \
            and trained_in.observation_shape != world.observation_shape:
        raise ValueError(f"the policy takes {trained_in.observation_name} of shape {trained_in.observation_shape}, "
                         f"the world gives {world.observation_name} of shape {world.observation_shape}")
    if test_seeds is None:
        if isinstance(n_maps, bool) or not isinstance(n_maps, int) or n_maps < 1:
            raise ValueError(f"n_maps={n_maps!r} must be an integer >= 1")
        require_memory([batch_need(world, n_maps, "n_maps")], f"evaluating on {n_maps} test maps")
        seeds = world.seeds.test(n_maps)
    else:
        seeds = world_seeds(test_seeds)
    return rollout(world, seeds, policy_choice(policy)).summary()
