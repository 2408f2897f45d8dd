"""Demonstrations: a frozen, validated dataset of expert (or human) episodes, its `.npz` file format, a split
by episode, and converters to and from the `imitation` library's trajectories (optional import).

No torch here: the data layer is plain NumPy.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rilnav import atomic, worlds
from rilnav.env.config import GridNavConfig
from rilnav.safe_npz import NpzError, read_npz
from rilnav.worlds import World, WorldError, as_world, from_dict

FORMAT_NAME = "rilnav-demonstrations"
FORMAT_VERSION = 1
_ARRAYS = ("observations", "actions", "rewards", "episode_starts", "final_observations", "episode_success",
           "episode_collision", "map_seeds", "map_episodes")


class DemosError(ValueError):
    """A demonstrations file or dataset that cannot be used; the message says what is wrong."""


def _frozen(array: np.ndarray, dtype: Any) -> np.ndarray:
    out = np.array(array, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """E episodes, N transitions in total, in the world `config` (whose observations they are)."""

    observations: np.ndarray
    """(N, *obs_shape): the observation before each action (uint8 planes or float32 vectors)."""
    actions: np.ndarray
    """(N,) int64 in 0..n-1 (GridNav: 0 up, 1 down, 2 left, 3 right): the demonstrator's action."""
    rewards: np.ndarray
    """(N,) float64: the reward that followed."""
    episode_starts: np.ndarray
    """(E,) int64: index of each episode's first transition; episode e spans [starts[e], starts[e+1])."""
    final_observations: np.ndarray
    """(E, *obs_shape): the observation after each episode's last action."""
    episode_success: np.ndarray
    """(E,) bool: the episode reached the goal."""
    episode_collision: np.ndarray
    """(E,) bool: the episode had a collision (with `collision_ends_episode=False` a collided episode can still
    succeed)."""
    map_seeds: np.ndarray
    """(E,) uint64: each episode's map seed."""
    map_episodes: np.ndarray
    """(E,) int64: each episode's episode counter under its seed (0 for the first map of a seed)."""
    config: GridNavConfig | World
    """The world the episodes were recorded in: a `GridNavConfig` (a GridNav world is stored as its config), or
    any other `World`."""
    attempts: int = -1
    """Episodes attempted to make this dataset (more than E when failures were dropped); -1 means E."""
    attempt_successes: int = -1
    """Attempted episodes that reached the goal; -1 means the kept successes."""
    attempt_collisions: int = -1
    """Attempted episodes with a collision; -1 means the kept collisions."""
    obs_mode: str = field(init=False)
    """The observation mode: GridNav's ("grid" or "egocentric"), "box" for other worlds."""

    def __post_init__(self) -> None:
        if isinstance(self.config, worlds.GridNavWorld) and self.config.demonstrator == "expert":
            object.__setattr__(self, "config", self.config.config)  # (a world with another demonstrator stays one)
        if not isinstance(self.config, (GridNavConfig, World)):
            raise DemosError(f"config must be a GridNavConfig or a World, got {type(self.config).__name__}")
        grid = self.config.config if isinstance(self.config, worlds.GridNavWorld) else self.config
        object.__setattr__(self, "obs_mode", grid.obs_mode if isinstance(grid, GridNavConfig) else "box")
        float_grids = self._freeze_arrays()
        self._check_observations(float_grids)
        self._check_transitions_and_episodes()
        self._check_attempt_counts()

    def _freeze_arrays(self) -> list[str]:
        """Replace every array field by a read-only copy of its dtype; returns grid observation fields that
        arrived as floats (refused once their shapes are known to be right)."""
        obs_dtype = self.world.observation_dtype
        seeds = np.asarray(self.map_seeds)
        if seeds.dtype.kind == "i" and (seeds < 0).any():
            raise DemosError("map_seeds must be >= 0")
        float_grids: list[str] = []
        for name, dtype in (("observations", obs_dtype), ("final_observations", obs_dtype),
                            ("actions", np.int64), ("rewards", np.float64), ("episode_starts", np.int64),
                            ("episode_success", np.bool_), ("episode_collision", np.bool_),
                            ("map_seeds", np.uint64), ("map_episodes", np.int64)):
            value = getattr(self, name)
            if name.endswith("observations"):
                if self.obs_mode == "grid" and np.asarray(value).dtype.kind == "f":
                    float_grids.append(name)
            try:
                object.__setattr__(self, name, _frozen(value, dtype))
            except (TypeError, ValueError, OverflowError) as error:
                raise DemosError(f"{name}: cannot be read as {np.dtype(dtype).name}: {error}") from None
            if getattr(self, name).ndim == 0:
                raise DemosError(f"{name} must be an array, got a scalar")
        return float_grids

    def _check_observations(self, float_grids: list[str]) -> None:
        obs_shape = self.world.observation_shape
        n, e = len(self.actions), len(self.episode_starts)
        if e == 0 and n:
            raise DemosError(f"{n} transitions but no episode boundaries")
        if self.observations.shape != (n, *obs_shape):
            raise DemosError(f"observations have shape {self.observations.shape}, expected ({n}, "
                             f"{', '.join(map(str, obs_shape))}) for {n} actions in obs_mode {self.obs_mode!r}")
        if self.final_observations.shape != (e, *obs_shape):
            raise DemosError(f"final_observations have shape {self.final_observations.shape}, expected "
                             f"({e}, {', '.join(map(str, obs_shape))})")
        if float_grids:
            raise DemosError(f"{float_grids[0]}: grid observations must be integers 0 or 1, not floats")
        space = self.world.observation_space
        for name in ("observations", "final_observations"):
            values = getattr(self, name)
            if values.size and not (np.all(values >= space.low) and np.all(values <= space.high)):
                low, high = np.min(space.low).item(), np.max(space.high).item()
                raise DemosError(f"{name} must lie in [{low}, {high}] for obs_mode {self.obs_mode!r}")

    def _check_transitions_and_episodes(self) -> None:
        n, e = len(self.actions), len(self.episode_starts)
        if self.rewards.shape != (n,) or self.actions.ndim != 1:
            raise DemosError(f"actions and rewards must both have shape ({n},), got {self.actions.shape} "
                             f"and {self.rewards.shape}")
        n_actions = self.world.n_actions
        if n and (self.actions.min() < 0 or self.actions.max() >= n_actions):
            names = " (up, down, left, right)" if isinstance(self.config, GridNavConfig) else ""
            raise DemosError(f"actions must be in 0..{n_actions - 1}{names}")
        if not np.isfinite(self.rewards).all():
            raise DemosError("rewards must be finite")
        if e:
            if self.episode_starts[0] != 0 or (np.diff(self.episode_starts) <= 0).any() or self.episode_starts[-1] >= n:
                raise DemosError("episode_starts must start at 0, increase strictly and stay below the number of "
                                 f"transitions ({n}): every episode has at least one transition")
        for name in ("episode_success", "episode_collision", "map_seeds", "map_episodes"):
            if getattr(self, name).shape != (e,):
                raise DemosError(f"{name} has shape {getattr(self, name).shape}, expected ({e},) for {e} episodes")
        if self.world.collision_ends_episode and (self.episode_success & self.episode_collision).any():
            raise DemosError("an episode cannot both succeed and collide in a world where a collision ends the "
                             "episode")

    def _check_attempt_counts(self) -> None:
        e = len(self.episode_starts)
        for name, kept in (("attempts", e), ("attempt_successes", int(self.episode_success.sum())),
                           ("attempt_collisions", int(self.episode_collision.sum()))):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise DemosError(f"{name}={value!r} must be an integer")
            object.__setattr__(self, name, kept if value == -1 else int(value))
            if getattr(self, name) < kept:
                raise DemosError(f"{name}={value} is fewer than the {kept} kept")
        if self.attempt_successes > self.attempts or self.attempt_collisions > self.attempts:
            raise DemosError("attempt_successes and attempt_collisions cannot exceed attempts")

    # -- views -------------------------------------------------------------------------------------------

    @property
    def world(self) -> World:
        """The world the episodes were recorded in, as a `World`."""
        return as_world(self.config)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_starts)

    @property
    def n_transitions(self) -> int:
        return len(self.actions)

    @property
    def episode_lengths(self) -> np.ndarray:
        """(E,) number of transitions of each episode."""
        return np.diff(np.append(self.episode_starts, self.n_transitions))

    def episode_index(self) -> np.ndarray:
        """(N,) the episode each transition belongs to."""
        return np.repeat(np.arange(self.n_episodes), self.episode_lengths)

    def transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(obs, actions, rewards, next_obs, terminated), one row per transition: what a replay buffer takes.

        An episode's last transition is terminal when it reached the goal, or collided in a world where a
        collision ends the episode; otherwise it was truncated and bootstraps."""
        last = np.append(self.episode_starts[1:], self.n_transitions) - 1
        next_obs = np.empty_like(self.observations)
        next_obs[:-1] = self.observations[1:]
        next_obs[last] = self.final_observations
        terminated = np.zeros(self.n_transitions, dtype=np.bool_)
        terminated[last] = self.episode_terminated()
        return self.observations, self.actions, self.rewards, next_obs, terminated

    def episode_terminated(self) -> np.ndarray:
        """(E,) bool: the episode ended by termination (the goal, or a collision in a world where a collision
        ends the episode), not by truncation at `max_steps`."""
        return self.episode_success | (self.episode_collision & self.world.collision_ends_episode)

    def summary(self) -> dict[str, Any]:
        """What `rilnav demos info` prints: rates over every attempted episode, length over the kept ones."""
        attempts = max(self.attempts, 1)
        return {
            "episodes": self.n_episodes,
            "transitions": self.n_transitions,
            "success_rate": self.attempt_successes / attempts if self.attempts else float("nan"),
            "collision_rate": self.attempt_collisions / attempts if self.attempts else float("nan"),
            "mean_length": float(self.episode_lengths.mean()) if self.n_episodes else float("nan"),
            "attempts": self.attempts,
            "obs_mode": self.obs_mode,
            "config": self.config.to_dict(),
        }

    def select_episodes(self, episodes: np.ndarray | Sequence[int]) -> Demonstrations:
        """The dataset of the given episodes (in that order); attempt counts become those of the subset."""
        chosen = np.asarray(episodes)
        if chosen.dtype == np.bool_:
            if chosen.shape != (self.n_episodes,):
                raise ValueError(f"a boolean episode mask must have shape ({self.n_episodes},), got {chosen.shape}")
            chosen = np.flatnonzero(chosen)
        chosen = chosen.astype(np.int64)
        lengths = self.episode_lengths[chosen]
        rows = np.concatenate([np.arange(s, s + n) for s, n in zip(self.episode_starts[chosen], lengths)]) \
            if len(chosen) else np.zeros(0, dtype=np.int64)
        return Demonstrations(
            observations=self.observations[rows], actions=self.actions[rows], rewards=self.rewards[rows],
            episode_starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(chosen) else np.zeros(0),
            final_observations=self.final_observations[chosen], episode_success=self.episode_success[chosen],
            episode_collision=self.episode_collision[chosen], map_seeds=self.map_seeds[chosen],
            map_episodes=self.map_episodes[chosen], config=self.config,
        )

    def split(self, validation_fraction: float = 0.2, seed: int = 0) -> tuple[Demonstrations, Demonstrations]:
        """(train, validation) by whole episodes, shuffled with `seed`; no episode is in both."""
        if not 0.0 < validation_fraction < 1.0:
            raise ValueError(f"validation_fraction={validation_fraction} must be between 0 and 1 (exclusive)")
        if self.n_episodes < 2:
            raise ValueError(f"cannot split {self.n_episodes} episode(s) into training and validation")
        order = np.random.default_rng(seed).permutation(self.n_episodes)
        n_val = min(max(1, round(validation_fraction * self.n_episodes)), self.n_episodes - 1)
        return self.select_episodes(np.sort(order[n_val:])), self.select_episodes(np.sort(order[:n_val]))


def concatenate(parts: Sequence[Demonstrations]) -> Demonstrations:
    """One dataset from several recorded in the same world (attempt counts add up)."""
    if not parts:
        raise DemosError("nothing to concatenate")
    config = parts[0].config
    for part in parts[1:]:
        if part.config != config:
            raise DemosError("cannot join demonstrations recorded in different worlds (configs differ)")
    lengths = [p.n_transitions for p in parts]
    offsets = np.cumsum([0, *lengths[:-1]])
    return Demonstrations(
        observations=np.concatenate([p.observations for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        rewards=np.concatenate([p.rewards for p in parts]),
        episode_starts=np.concatenate([p.episode_starts + o for p, o in zip(parts, offsets)]),
        final_observations=np.concatenate([p.final_observations for p in parts]),
        episode_success=np.concatenate([p.episode_success for p in parts]),
        episode_collision=np.concatenate([p.episode_collision for p in parts]),
        map_seeds=np.concatenate([p.map_seeds for p in parts]),
        map_episodes=np.concatenate([p.map_episodes for p in parts]),
        config=config,
        attempts=sum(p.attempts for p in parts),
        attempt_successes=sum(p.attempt_successes for p in parts),
        attempt_collisions=sum(p.attempt_collisions for p in parts),
    )


# -- the .npz file ---------------------------------------------------------------------------------------


def check_writable(path: str | Path) -> Path:
    """`path` as a Path that `save` can write (checked before collecting anything)."""
    try:
        return atomic.check_writable(path)
    except ValueError as error:
        raise DemosError(str(error)) from None


def save(demos: Demonstrations, path: str | Path) -> Path:
    """Write `demos` as a versioned `.npz` (format name and version, config as JSON), atomically."""
    path = check_writable(path)
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "config": demos.config.to_dict(),
              "attempts": demos.attempts, "attempt_successes": demos.attempt_successes,
              "attempt_collisions": demos.attempt_collisions}
    arrays = {name: getattr(demos, name) for name in _ARRAYS}
    with atomic.atomic_write(path) as file:
        np.savez_compressed(file, header=np.array(json.dumps(header)), **arrays)
    return path


def load(path: str | Path) -> Demonstrations:
    """Read a demonstrations file; a missing, truncated, corrupt, foreign or wrong-version file raises
    `DemosError` (no pickle, no allocation beyond what the file holds)."""
    try:
        data = read_npz(path, what="demonstrations")
    except NpzError as error:
        raise DemosError(str(error)) from None
    if "header" not in data:
        raise DemosError(f"{path} is not a rilnav demonstrations file (no header)")
    try:
        header = json.loads(str(data["header"]))
    except (ValueError, TypeError) as error:
        raise DemosError(f"{path} is not a readable demonstrations file (its header is not JSON: {error})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise DemosError(f"{path} is not a rilnav demonstrations file")
    if header.get("version") != FORMAT_VERSION:
        raise DemosError(f"{path} has format version {header.get('version')!r}; this rilnav reads "
                         f"version {FORMAT_VERSION}")
    missing = [name for name in _ARRAYS if name not in data]
    if missing:
        raise DemosError(f"{path} lacks the arrays {', '.join(missing)}")
    try:
        config = from_dict(header["config"])
        if isinstance(config, worlds.GridNavWorld) and config.demonstrator == "expert":
            config = config.config
        return Demonstrations(**{name: data[name] for name in _ARRAYS}, config=config,
                              attempts=header["attempts"], attempt_successes=header["attempt_successes"],
                              attempt_collisions=header["attempt_collisions"])
    except DemosError as error:
        raise DemosError(f"{path}: {error}") from None
    except (ValueError, KeyError, TypeError, WorldError) as error:
        raise DemosError(f"{path}: invalid header or config: {error}") from None


# -- imitation's trajectories ----------------------------------------------------------------------------


def to_trajectories(demos: Demonstrations) -> list[Any]:
    """`imitation.data.types.TrajectoryWithRew` per episode (obs has one more row than acts; float rewards)."""
    from imitation.data.types import TrajectoryWithRew  # optional dependency: imitation

    trajectories = []
    terminated = demos.episode_terminated()
    for e, (start, length) in enumerate(zip(demos.episode_starts, demos.episode_lengths)):
        rows = slice(start, start + length)
        obs = np.concatenate([demos.observations[rows], demos.final_observations[e:e + 1]])
        trajectories.append(TrajectoryWithRew(
            obs=obs, acts=demos.actions[rows].copy(), infos=None,
            terminal=bool(terminated[e]),
            rews=demos.rewards[rows].astype(np.float32),
        ))
    return trajectories


def from_trajectories(trajectories: Sequence[Any], config: GridNavConfig | World) -> Demonstrations:
    """Demonstrations from imitation trajectories recorded in `config`'s world (rewards default to 0): a
    `GridNavConfig`, or a GridNav world such as a `Demonstrations.config` with another demonstrator.

    Success and collision come from the trajectory's `infos` (`success`, `collision` keys, as rilnav's env
    reports them) when it has them, else from its rewards: terminal with a final reward above
    `reward_step + reward_goal / 2` is success; terminal otherwise is a collision, or, in a world where a
    collision does not end the episode, a step that paid `reward_step + reward_collision` is one. Trajectories
    do not say which map they were played on, so `map_seeds` are 0 and the episodes cannot be replayed.
    """
    if not trajectories:
        raise DemosError("no trajectories to convert")
    world, config = config, (config.config if isinstance(config, worlds.GridNavWorld) else config)
    if not isinstance(config, GridNavConfig):
        raise DemosError(f"from_trajectories reads outcomes by a GridNav world's rewards; got {type(config).__name__}")
    observations, actions, rewards, finals, success, collision, starts = [], [], [], [], [], [], []
    offset = 0
    for number, trajectory in enumerate(trajectories):
        obs, acts = np.asarray(trajectory.obs), np.asarray(trajectory.acts)
        if len(obs) != len(acts) + 1 or len(acts) == 0:
            raise DemosError(f"trajectory {number}: obs must have one more row than acts (got {len(obs)} and "
                             f"{len(acts)}), and acts at least one")
        rews = getattr(trajectory, "rews", None)
        rews = np.zeros(len(acts)) if rews is None else np.asarray(rews, dtype=np.float64)
        last = float(rews[-1]) if len(rews) else 0.0
        starts.append(offset)
        offset += len(acts)
        observations.append(obs[:-1])
        finals.append(obs[-1:])
        actions.append(acts)
        rewards.append(rews)
        infos = getattr(trajectory, "infos", None)
        if infos is not None and len(infos) and isinstance(infos[-1], dict) and "success" in infos[-1]:
            won = bool(infos[-1]["success"])
            hit = any(bool(info.get("collision", False)) for info in infos)
        else:  # no infos: read the outcome from the rewards
            won = bool(trajectory.terminal) and last > config.reward_step + 0.5 * config.reward_goal
            if config.collision_ends_episode:
                hit = bool(trajectory.terminal) and not won
            else:  # the agent went on after each collision: look for a step that paid the collision reward
                hit = config.reward_collision != 0 and bool(
                    np.isclose(rews, config.reward_step + config.reward_collision).any())
        success.append(won)
        collision.append(hit and not (won and config.collision_ends_episode))
    e = len(trajectories)
    return Demonstrations(
        observations=np.concatenate(observations), actions=np.concatenate(actions),
        rewards=np.concatenate(rewards), episode_starts=np.array(starts), final_observations=np.concatenate(finals),
        episode_success=np.array(success), episode_collision=np.array(collision),
        map_seeds=np.zeros(e, dtype=np.uint64), map_episodes=np.zeros(e, dtype=np.int64), config=world,
    )
