"""Any Gymnasium env as a world: a `Box` observation space and a `Discrete` action space, stepped one env at a
time (the adapter's cost is the env's own). Success and collision are read from the step's `info["success"]` /
`info["collision"]` when the env reports them (or SB3's `info["is_success"]`), otherwise by the adapter's `Reading`
(default: success is a termination with a positive reward, no collisions; `KNOWN_READINGS` for Gymnasium's classic
control envs)."""

from __future__ import annotations

import copy
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from rilnav.worlds.base import StateSnapshot, StepOutcome, World, WorldError

DEFAULT_MAX_STEPS = 10_000
"""Episode cap of an env that declares none (a rollout must end)."""


def terminated_with_reward(reward: float, terminated: bool, truncated: bool, info: dict) -> bool:
    """Success by default: the episode terminated with a positive reward."""
    return bool(terminated and reward > 0)


def terminated_with_penalty(reward: float, terminated: bool, truncated: bool, info: dict) -> bool:
    """A collision in worlds that end an episode with a negative reward on one (MiniGrid's)."""
    return bool(terminated and reward < 0)


def never(reward: float, terminated: bool, truncated: bool, info: dict) -> bool:
    return False


def any_termination(reward: float, terminated: bool, truncated: bool, info: dict) -> bool:
    """Success in envs that terminate only at their goal, whatever the last reward (MountainCar, Acrobot)."""
    return bool(terminated)


def lasted_to_the_limit(reward: float, terminated: bool, truncated: bool, info: dict) -> bool:
    """Success in envs whose termination is the failure (CartPole): the episode reached its step limit."""
    return bool(truncated and not terminated)


@dataclass(frozen=True)
class Reading:
    """How a step's (reward, terminated, truncated, info) says success and collision, when info does not.
    Module-level functions keep a world picklable (worker processes receive it)."""

    success: Callable[[float, bool, bool, dict], bool] = terminated_with_reward
    collision: Callable[[float, bool, bool, dict], bool] = never

    def read(self, reward: float, terminated: bool, truncated: bool, info: dict) -> tuple[bool, bool]:
        reported = "success" if "success" in info else "is_success" if "is_success" in info else None  # SB3's name
        success = info[reported] if reported else self.success(reward, terminated, truncated, info)
        collision = info["collision"] if "collision" in info else \
            self.collision(reward, terminated, truncated, info)
        return bool(success), bool(collision)


KNOWN_READINGS = {"CartPole": Reading(success=lasted_to_the_limit), "MountainCar": Reading(success=any_termination),
                  "Acrobot": Reading(success=any_termination)}
"""Gymnasium's classic-control envs (by id without version), where "terminated with a positive reward" says nothing:
CartPole pays +1 on every step, its fall included; MountainCar pays -1 on every step, its goal's too, and Acrobot 0
at its goal."""


def default_reading(env_id: str) -> Reading:
    """The reading of an env id that comes without one: `KNOWN_READINGS`, else terminated with a positive reward."""
    return KNOWN_READINGS.get(env_id.split("/")[-1].rsplit("-v", 1)[0], Reading())


class OutcomeInfo(gymnasium.Wrapper):
    """Adds bool `success` and `collision` to every step's (and reset's) info, by the world's reading."""

    def __init__(self, env: gymnasium.Env, reading: Reading) -> None:
        super().__init__(env)
        self.reading = reading

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "success": False, "collision": False}

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        success, collision = self.reading.read(float(reward), bool(terminated), bool(truncated), info)
        return obs, reward, terminated, truncated, {**info, "success": success, "collision": collision}


class GymEpisodes:
    """One env per seed, each reset with its seed and stepped while its episode lasts."""

    def __init__(self, world: GymWorld, seeds: np.ndarray) -> None:
        self.world = world
        self.state = [world.make_env() for _ in range(len(seeds))]
        self.size = len(self.state)
        self._obs = np.empty((self.size, *world.observation_shape), dtype=world.observation_dtype)
        for i, (env, seed) in enumerate(zip(self.state, seeds, strict=True)):
            self._obs[i] = env.reset(seed=int(seed))[0]

    @classmethod
    def of_envs(cls, world: GymWorld, envs: list[gymnasium.Env], observations: np.ndarray) -> GymEpisodes:
        """A batch of running envs, as they are (a branch of saved episodes)."""
        batch = cls.__new__(cls)
        batch.world, batch.state, batch.size, batch._obs = world, envs, len(envs), observations
        return batch

    def observations(self) -> np.ndarray:
        return self._obs

    def step(self, actions: np.ndarray, active: np.ndarray) -> StepOutcome:
        n = self.size
        reward, success, collision = np.zeros(n), np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_)
        terminated, truncated = np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_)
        for i in np.flatnonzero(active):
            obs, r, term, trunc, info = self.state[i].step(int(actions[i]))
            self._obs[i] = obs
            reward[i], terminated[i], truncated[i] = float(r), bool(term), bool(trunc)
            success[i], collision[i] = info["success"], info["collision"]
        return StepOutcome(reward, terminated, truncated, success, collision)


class SharedGymEpisodes:
    """`copies` episodes on each seed's map (logical rows copy-major, as `np.tile(seeds, copies)`) in which the
    copies that have taken the same actions share one env; an env is deep-copied when the actions of its copies
    first differ. The outcomes are exactly those of one env per row, because a Gymnasium env's course depends
    only on its seed and its actions (it draws from its own `np_random`, which the copy carries). In Python-
    stepped worlds this saves the steps candidate policies share (`rollout.copies`; docs/BENCHMARKS.md)."""

    def __init__(self, world: GymWorld, seeds: np.ndarray, copies: int) -> None:
        first = GymEpisodes(world, np.asarray(seeds))
        self.world, self.envs, self._shared = world, first.state, first.observations().copy()
        self.env_of = np.tile(np.arange(first.size), copies)
        """Logical row -> its env (an index into `envs` and the shared observations)."""
        self.size = len(self.env_of)

    @property
    def state(self) -> list[gymnasium.Env]:
        return [self.envs[i] for i in self.env_of]

    def observations(self) -> np.ndarray:
        return self._shared[self.env_of]

    def step(self, actions: np.ndarray, active: np.ndarray) -> StepOutcome:
        rows = np.flatnonzero(active)
        self._fork(rows, actions)
        envs = np.unique(self.env_of[rows])
        position = np.zeros(len(self.envs), dtype=np.int64)
        position[envs] = np.arange(len(envs))
        first = np.zeros(len(envs), dtype=np.int64)
        first[position[self.env_of[rows]]] = rows  # a row of each env: after the forks, they all act alike
        batch = GymEpisodes.of_envs(self.world, [self.envs[env] for env in envs], self._shared[envs])
        outcome = batch.step(actions[first], np.ones(len(envs), dtype=np.bool_))
        self._shared[envs] = batch.observations()
        n, at = self.size, position[self.env_of[rows]]
        full = StepOutcome(np.zeros(n), *(np.zeros(n, dtype=np.bool_) for _ in range(4)))
        for name in ("reward", "terminated", "truncated", "success", "collision"):
            getattr(full, name)[rows] = getattr(outcome, name)[at]
        return full

    def _fork(self, rows: np.ndarray, actions: np.ndarray) -> None:
        """Where the copies sharing an env choose different actions, the smallest action keeps the env and each
        other one gets a deep copy of it (made before the env steps)."""
        rows = rows[np.lexsort((actions[rows], self.env_of[rows]))]  # grouped by env, then by action
        env, action = self.env_of[rows], actions[rows]
        first_of_env = np.r_[True, env[1:] != env[:-1]]
        first_of_pair = first_of_env | np.r_[True, action[1:] != action[:-1]]
        starts = np.flatnonzero(first_of_pair & ~first_of_env)  # the (env, action) groups that need a copy
        if not len(starts):
            return
        bounds = np.r_[np.flatnonzero(first_of_pair), len(rows)]
        stops = bounds[np.searchsorted(bounds, starts, side="right")]
        for start, stop in zip(starts, stops, strict=True):
            self.envs.append(copy.deepcopy(self.envs[env[start]]))
            self.env_of[rows[start:stop]] = len(self.envs) - 1
        self._shared = np.concatenate([self._shared, self._shared[env[starts]]])


class GymWorld(World):
    """A registered Gymnasium env id (with `kwargs`) as a world. `wrappers` adapt its observations (e.g. an
    image-only, flattened view); the result must have a `Box` observation and a `Discrete` action space."""

    def __init__(self, env_id: str, kwargs: dict[str, Any] | None = None, *, reading: Reading | None = None,
                 wrappers: tuple[Callable[[gymnasium.Env], gymnasium.Env], ...] = (), name: str | None = None) -> None:
        if env_id not in gymnasium.registry:
            raise WorldError(f"env id {env_id!r} is not registered in Gymnasium (import the package that registers "
                             "it, or check the spelling)")
        self.env_id, self.kwargs = env_id, dict(kwargs or {})
        entry = gymnasium.registry[env_id].entry_point
        self._package = entry.split(":")[0].split(".")[0] if isinstance(entry, str) else None
        """The package whose import registers the id (a worker process that unpickles the world imports it)."""
        self.reading = reading or default_reading(env_id)
        # success says what learning is for where the reading was given or is known; an id's default rule may not
        self.success_meaningful = reading is not None or env_id.split("/")[-1].rsplit("-v", 1)[0] in KNOWN_READINGS
        self.wrappers = wrappers
        self.name = name or env_id
        try:
            probe = self._make_raw()
        except gymnasium.error.DependencyNotInstalled as error:  # e.g. Box2D for LunarLander
            raise WorldError(f"{env_id} cannot be made here: {' '.join(str(error).split())}") from None
        try:
            self._observation_space, self._action_space = probe.observation_space, probe.action_space
            spec_steps = probe.spec.max_episode_steps if probe.spec is not None else None
            self._max_steps = int(spec_steps or getattr(probe.unwrapped, "max_steps", None) or DEFAULT_MAX_STEPS)
        finally:
            probe.close()
        if not isinstance(self._action_space, spaces.Discrete):
            raise WorldError(f"{env_id} has a {type(self._action_space).__name__} action space: rilnav's learners "
                             "need Discrete actions")
        if int(self._action_space.start) != 0:
            raise WorldError(f"{env_id}'s Discrete actions start at {self._action_space.start}: rilnav needs 0..n-1")
        if not isinstance(self._observation_space, spaces.Box):
            raise WorldError(f"{env_id} has a {type(self._observation_space).__name__} observation space: rilnav's "
                             "learners need a Box (wrap the env to give one)")

    def _make_raw(self) -> gymnasium.Env:
        if self.env_id not in gymnasium.registry and self._package is not None:
            importlib.import_module(self._package)
        env = gymnasium.make(self.env_id, **self.kwargs)
        for wrap in self.wrappers:
            env = wrap(env)
        return env

    def make_env(self) -> gymnasium.Env:
        """One env of this world, whose infos carry `success` and `collision`."""
        return OutcomeInfo(self._make_raw(), self.reading)

    @property
    def observation_space(self) -> spaces.Box:
        return self._observation_space

    @property
    def action_space(self) -> spaces.Discrete:
        return self._action_space

    @property
    def max_steps(self) -> int:
        return self._max_steps

    def episodes(self, seeds: np.ndarray) -> GymEpisodes:
        return GymEpisodes(self, np.asarray(seeds))

    def copied_episodes(self, seeds: np.ndarray, copies: int) -> SharedGymEpisodes:
        return SharedGymEpisodes(self, seeds, copies)

    def vector_env(self, num_envs: int) -> SyncVectorEnv:
        return SyncVectorEnv([self.make_env for _ in range(num_envs)], autoreset_mode=AutoresetMode.NEXT_STEP)

    def snapshot(self, batch: GymEpisodes) -> StateSnapshot:
        return StateSnapshot(copy.deepcopy(batch.state), batch.observations().copy())

    def restore(self, batch: GymEpisodes, snapshot: StateSnapshot) -> None:
        batch.state = copy.deepcopy(snapshot.state)
        batch._obs[...] = snapshot.observations

    def save_envs(self, batch: GymEpisodes, rows: np.ndarray) -> list[tuple[gymnasium.Env, np.ndarray]]:
        return [(copy.deepcopy(batch.state[row]), batch.observations()[row].copy()) for row in np.asarray(rows)]

    def branch(self, saved: list[tuple[gymnasium.Env, np.ndarray]], reseed: np.ndarray) -> GymEpisodes:
        """Deep copies of the saved envs; a nonzero reseed gives an env a fresh generator seeded by it (the same
        for every env with that reseed, so equal draws where the env consumes them equally)."""
        envs = [copy.deepcopy(env) for env, _ in saved]
        for env, value in zip(envs, np.asarray(reseed), strict=True):
            if value:
                env.unwrapped.np_random = np.random.default_rng(int(value))
        observations = np.stack([obs for _, obs in saved]) if saved else np.empty((0, *self.observation_shape))
        return GymEpisodes.of_envs(self, envs, observations.astype(self.observation_dtype, copy=False))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "gymnasium", "id": self.env_id, "kwargs": self.kwargs} | self.file_fields()

    def describe(self) -> str:
        return f"{self.env_id} (Gymnasium)"
