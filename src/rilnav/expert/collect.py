"""Collecting demonstrations (the world's expert, or any policy) in the one rollout loop: many maps at once,
deterministic whatever the batch size (attempt k always plays training map `train(.., seed)[k]`, and the kept
episodes are the first ones in attempt order). Buffers grow with the steps actually played."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from rilnav.demos import Demonstrations, DemosError, load
from rilnav.env.config import GridNavConfig
from rilnav.policy import Policy, StatePolicy
from rilnav.rollout import policy_choice, rollout
from rilnav.worlds import World, WorldError, as_world
from rilnav.worlds.base import EpisodeBatch, StepOutcome, file_sha256


class _EpisodeRecorder:
    """Each env's observations, actions and rewards as it plays, and its observation after the last step."""

    def __init__(self, size: int) -> None:
        self.rows: list[np.ndarray] = []
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []
        self.final: dict[int, np.ndarray] = {}
        self.size = size

    def before_step(self, batch: EpisodeBatch, rows: np.ndarray, actions: np.ndarray) -> None:
        self.rows.append(rows)
        self.obs.append(batch.observations()[rows].copy())
        self.actions.append(actions[rows].copy())

    def after_step(self, batch: EpisodeBatch, rows: np.ndarray, outcome: StepOutcome, ended: np.ndarray) -> None:
        self.rewards.append(outcome.reward[rows].copy())
        if len(ended):
            final = batch.observations()
            for i in ended:
                self.final[int(i)] = final[i].copy()

    def episodes(self) -> list[dict]:
        """Per env, in env order: observations, actions, rewards (each in step order) and the final observation."""
        rows = np.concatenate(self.rows)
        order = np.argsort(rows, kind="stable")  # grouped by env, each env's steps in time order
        obs, actions, rewards = (np.concatenate(parts)[order] for parts in (self.obs, self.actions, self.rewards))
        bounds = np.searchsorted(rows[order], np.arange(self.size + 1))
        return [{"observations": obs[bounds[i]:bounds[i + 1]], "actions": actions[bounds[i]:bounds[i + 1]],
                 "rewards": rewards[bounds[i]:bounds[i + 1]], "final": self.final[i]} for i in range(self.size)]


def _play_batch(policy: Policy | StatePolicy, world: World, seeds: np.ndarray) -> list[dict]:
    """Play one episode on each map; return per-episode records in seed order."""
    recorder = _EpisodeRecorder(len(seeds))
    outcomes = rollout(world, seeds, policy_choice(policy), recorder)
    return [{**episode, "success": bool(outcomes.success[i]), "collision": bool(outcomes.collided[i]),
             "seed": int(seeds[i])} for i, episode in enumerate(recorder.episodes())]


HOPELESS_ATTEMPTS = 10_000
"""Attempts without a single success after which collection gives up: the demonstrator cannot succeed here."""


def collect_demonstrations(world: World | GridNavConfig | str, episodes: int, seed: int = 0,
                           include_failures: bool = False, batch_size: int = 1024,
                           policy: Policy | StatePolicy | None = None,
                           progress: Callable[[int, int, int], None] | None = None) -> Demonstrations:
    """`collect` for what a user gives (a world, a `GridNavConfig` or a registered env id): the library's entry
    point; rilnav's own code has a `World` already and calls `collect`."""
    return collect(as_world(world), episodes, seed, include_failures, batch_size, policy, progress)


def collect(world: World, episodes: int, seed: int = 0, include_failures: bool = False, batch_size: int = 1024,
            policy: Policy | StatePolicy | None = None, progress: Callable[[int, int, int], None] | None = None
            ) -> Demonstrations:
    """`episodes` demonstrations of the world's expert (or `policy`) on training maps of dataset `seed`.

    Only successful episodes are kept unless `include_failures`; attempts go on until `episodes` are kept.
    `progress(kept, attempted, successes)` is called after each batch. A world without an expert needs `policy`.
    A world whose demonstrations come from a file (`World.demonstrations`) gives them from it instead
    (`from_file`), unless `policy` is given.
    """
    if world.demonstrations is not None and policy is None:
        return from_file(world, episodes, seed)
    stride = world.seeds.dataset_stride
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if episodes > stride:
        raise ValueError(f"episodes={episodes} is more than the {stride} training maps a dataset can try")
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size} must be >= 1")
    policy = world.require_expert("collecting demonstrations") if policy is None else policy
    kept: list[dict] = []
    attempted = successes = collisions = 0
    while len(kept) < episodes:
        if attempted >= stride:
            raise ValueError(f"only {len(kept)} of {episodes} episodes succeeded in {attempted} attempts (all the "
                             "training maps of this dataset seed)")
        if successes == 0 and not include_failures and attempted >= HOPELESS_ATTEMPTS:
            raise ValueError(f"the demonstrator reached the goal in none of {attempted} attempts: it cannot succeed "
                             "in this world (see max_steps and min_goal_distance), or keep the failures too "
                             "(include_failures, --include-failures)")
        n = min(batch_size, stride - attempted)
        for record in _play_batch(policy, world, world.seeds.train(attempted + n, seed)[attempted:]):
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
        config=world, attempts=attempted, attempt_successes=successes, attempt_collisions=collisions,
    )


def file_demonstrations(world: World) -> Demonstrations:
    """The whole demonstrations file of `world` (`World.demonstrations`), checked: unchanged since the world was
    read, and recorded in this world's environment (by any demonstrator). A `WorldError` says what is wrong."""
    source = world.demonstrations
    if source is None:
        raise WorldError(f"world {world.name} has no demonstrations file")
    if file_sha256(source.path) != source.sha256:
        raise WorldError(f"demonstrations file {source.path} has changed since the world was read (its SHA-256 "
                         "differs): read the world again")
    demos = _load(source.path, source.sha256)
    if demos.world.environment() != world.environment():
        raise WorldError(f"demonstrations file {source.path} was recorded in another world "
                         f"({demos.world.describe()}) than {world.describe()}")
    return demos


def from_file(world: World, episodes: int, seed: int = 0) -> Demonstrations:
    """`episodes` of the world's file's episodes: all of them when it holds no more, else a subset drawn with
    `seed` (kept in file order), so that seeds of a comparison see different data only where there is more."""
    demos = file_demonstrations(world)
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if episodes >= demos.n_episodes:
        return demos
    chosen = np.random.default_rng(seed).choice(demos.n_episodes, size=int(episodes), replace=False)
    return demos.select_episodes(np.sort(chosen))


@lru_cache(maxsize=4)
def _load(path: str, sha256: str) -> Demonstrations:
    """A demonstrations file read once per process and content (`sha256` keys the cache)."""
    try:
        return load(path)
    except DemosError as error:
        raise WorldError(f"demonstrations file: {error}") from None
