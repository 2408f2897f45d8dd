"""Collecting expert demonstrations with the batched core: many maps at once, deterministic whatever the
batch size (attempt k always plays training map `train_seeds(.., seed)[k]`, and the kept episodes are the
first ones in attempt order)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rilnav.demos import Demonstrations
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.expert.planner import ExpertPolicy
from rilnav.policy import Policy, StatePolicy
from rilnav.seeds import DATASET_STRIDE, train_seeds


def _play_batch(policy: Policy | StatePolicy, config: GridNavConfig, seeds: np.ndarray) -> list[dict]:
    """Play one episode on each map; return per-episode records in seed order."""
    state = core.reset(config, seeds)
    batch, limit = state.batch_size, config.max_steps
    obs_shape = core.observation_shape(config)
    history = np.empty((limit + 1, batch, *obs_shape), dtype=core.observation_dtype(config))
    actions = np.zeros((limit, batch), dtype=np.int64)
    rewards = np.zeros((limit, batch))
    length = np.zeros(batch, dtype=np.int64)
    success = np.zeros(batch, dtype=np.bool_)
    collided = np.zeros(batch, dtype=np.bool_)
    active = np.ones(batch, dtype=np.bool_)
    uses_state = isinstance(policy, StatePolicy)
    t = 0
    core.observe_into(state, history[0])
    while active.any():
        chosen = policy.act_state(state) if uses_state else policy.act(history[t])
        chosen = np.where(active, chosen, 0).astype(np.int64)  # finished envs idle; their steps are ignored
        result = core.step_inplace(state, chosen)
        core.observe_into(state, history[t + 1])
        actions[t], rewards[t] = chosen, result.reward
        collided |= active & result.collision
        ended = active & (result.terminated | result.truncated)
        success |= ended & result.success
        t += 1
        length[ended] = t
        active &= ~ended
    return [  # copies: a view would keep the whole batch's buffers alive for as long as the record
        {"observations": history[: length[i], i].copy(), "final": history[length[i], i].copy(),
         "actions": actions[: length[i], i].copy(), "rewards": rewards[: length[i], i].copy(),
         "success": bool(success[i]), "collision": bool(collided[i]), "seed": int(seeds[i])}
        for i in range(batch)
    ]


HOPELESS_ATTEMPTS = 10_000
"""Attempts without a single success after which collection gives up: the demonstrator cannot succeed here."""


def collect_demonstrations(config: GridNavConfig, episodes: int, seed: int = 0, include_failures: bool = False,
                           batch_size: int = 1024, policy: Policy | StatePolicy | None = None,
                           progress: Callable[[int, int, int], None] | None = None) -> Demonstrations:
    """`episodes` demonstrations of the expert (or `policy`) on training maps of dataset `seed`.

    Only successful episodes are kept unless `include_failures`; attempts go on until `episodes` are kept.
    `progress(kept, attempted, successes)` is called after each batch.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if episodes > DATASET_STRIDE:
        raise ValueError(f"episodes={episodes} is more than the {DATASET_STRIDE} training maps a dataset can try")
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size} must be >= 1")
    policy = ExpertPolicy(config) if policy is None else policy
    kept: list[dict] = []
    attempted = successes = collisions = 0
    while len(kept) < episodes:
        if attempted >= DATASET_STRIDE:
            raise ValueError(f"only {len(kept)} of {episodes} episodes succeeded in {attempted} attempts (all the "
                             "training maps of this dataset seed)")
        if successes == 0 and not include_failures and attempted >= HOPELESS_ATTEMPTS:
            raise ValueError(f"the demonstrator reached the goal in none of {attempted} attempts: it cannot succeed "
                             "in this world (see max_steps and min_goal_distance), or keep the failures too "
                             "(include_failures, --include-failures)")
        n = min(batch_size, DATASET_STRIDE - attempted)
        for record in _play_batch(policy, config, train_seeds(attempted + n, seed)[attempted:]):
            if len(kept) == episodes:
                break  # later attempts of this batch are not part of the dataset
            attempted += 1
            successes += record["success"]
            collisions += record["collision"]
            if record["success"] or include_failures:
                kept.append(record)
        if progress is not None:
            progress(len(kept), attempted, successes)
    lengths = np.array([len(r["actions"]) for r in kept])
    return Demonstrations(
        observations=np.concatenate([r["observations"] for r in kept]),
        actions=np.concatenate([r["actions"] for r in kept]),
        rewards=np.concatenate([r["rewards"] for r in kept]),
        episode_starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]),
        final_observations=np.stack([r["final"] for r in kept]),
        episode_success=np.array([r["success"] for r in kept]),
        episode_collision=np.array([r["collision"] for r in kept]),
        map_seeds=np.array([r["seed"] for r in kept], dtype=np.uint64),
        map_episodes=np.zeros(len(kept), dtype=np.int64),
        config=config, attempts=attempted, attempt_successes=successes, attempt_collisions=collisions,
    )
