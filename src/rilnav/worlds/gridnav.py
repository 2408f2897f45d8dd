"""GridNav as a world: the native fast path on the batched core (bit for bit what the core computes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces as gym_spaces

from rilnav.env import core, spaces
from rilnav.env.config import GridNavConfig
from rilnav.env.counter_rng import GOLDEN, mix
from rilnav.env.symmetry import Symmetries, mirror_symmetries
from rilnav.env.render import rgb_frame
from rilnav.env.vector import GridNavVectorEnv
from rilnav.expert.noisy import NoisyPolicy
from rilnav.expert.planner import ExpertPolicy, ShortestPathPolicy
from rilnav.worlds.base import DEMONSTRATOR_FIELDS, DEMONSTRATORS, StepOutcome, World  # noqa: F401 (re-exported)


class GridNavEpisodes:
    """A batch of GridNav episodes on the core state; observations are computed once per step, when asked."""

    def __init__(self, config: GridNavConfig, seeds: np.ndarray, state: core.EnvState | None = None) -> None:
        self.state = core.reset(config, seeds) if state is None else state
        self.size = self.state.batch_size
        self._obs = np.empty((self.size, *core.observation_shape(config)), dtype=core.observation_dtype(config))
        self._fresh = False

    def observations(self) -> np.ndarray:
        if not self._fresh:
            core.observe_into(self.state, self._obs)
            self._fresh = True
        return self._obs

    def step(self, actions: np.ndarray, active: np.ndarray) -> StepOutcome:
        result = core.step_inplace(self.state, np.asarray(actions, dtype=np.int64))
        self._fresh = False
        return StepOutcome(result.reward, result.terminated, result.truncated, result.success, result.collision)

    def restore(self, snapshot: core.EnvState) -> None:
        """Put back a copy of the state taken earlier (`GridNavWorld.snapshot`)."""
        for target, source in zip(self.state.arrays(), snapshot.arrays(), strict=True):
            target[...] = source
        self._fresh = False


class GridNavWorld(World):
    """rilnav's grid world (docs/environment.md) in the configuration `config`, with its demonstrator."""

    def __init__(self, config: GridNavConfig, demonstrator: str = "expert", demo_noise: float = 0.25) -> None:
        if not isinstance(config, GridNavConfig):
            raise ValueError(f"config must be a GridNavConfig, got {type(config).__name__}")
        if demonstrator not in DEMONSTRATORS:
            raise ValueError(f"demonstrator={demonstrator!r} is unknown: allowed {', '.join(DEMONSTRATORS)}")
        if isinstance(demo_noise, bool) or not isinstance(demo_noise, (int, float)) or not 0 <= demo_noise <= 1:
            raise ValueError(f"demo_noise={demo_noise!r} must be a number between 0 and 1")
        self.config = config
        self.demonstrator, self.demo_noise = demonstrator, float(demo_noise)
        self.name = "gridnav" if config.layout is None else "gridnav (fixed map)"
        self.encoder = "recentred-planes" if config.obs_mode == "grid" else "auto"
        self.collision_ends_episode = config.collision_ends_episode

    @property
    def observation_space(self) -> gym_spaces.Box:
        return spaces.observation_space(self.config)

    @property
    def action_space(self) -> gym_spaces.Discrete:
        return spaces.action_space()

    @property
    def max_steps(self) -> int:
        return self.config.max_steps

    def episodes(self, seeds: np.ndarray) -> GridNavEpisodes:
        return GridNavEpisodes(self.config, seeds)

    def vector_env(self, num_envs: int) -> GridNavVectorEnv:
        return GridNavVectorEnv(num_envs=num_envs, config=self.config)

    def vector_state(self, envs: GridNavVectorEnv) -> core.EnvState:
        return envs.state

    def expert(self):
        if self.demonstrator == "blind":
            return ShortestPathPolicy(self.config)
        if self.demonstrator == "noisy":
            return NoisyPolicy(ExpertPolicy(self.config), self.demo_noise)
        return ExpertPolicy(self.config)

    def planner(self):
        return ExpertPolicy(self.config)

    def symmetries(self) -> Symmetries:
        return mirror_symmetries(self.config)

    def snapshot(self, batch: GridNavEpisodes) -> core.EnvState:
        return batch.state.copy()

    def restore(self, batch: GridNavEpisodes, snapshot: core.EnvState) -> None:
        batch.restore(snapshot)

    def save_envs(self, batch: GridNavEpisodes, rows: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        arrays = batch.state.arrays()
        return [tuple(array[row].copy() for array in arrays) for row in np.asarray(rows)]

    def branch(self, saved: list[tuple[np.ndarray, ...]], reseed: np.ndarray) -> GridNavEpisodes:
        """The saved envs, stacked; a nonzero reseed replaces an env's seed by a mix of it and the reseed, which
        re-draws the moving agents' steps from here on (the map is already laid out; nothing else reads it)."""
        if not len(saved):
            raise ValueError("branch needs at least one saved env")
        arrays = [np.stack(column) for column in zip(*saved, strict=True)]
        reseed = np.asarray(reseed, dtype=np.uint64)
        fresh = reseed != 0
        arrays[0][fresh] = mix(arrays[0][fresh] ^ mix(reseed[fresh] * GOLDEN))
        state = core.EnvState(core.make_params(self.config), *arrays)
        return GridNavEpisodes(self.config, arrays[0], state=state)

    def frame(self, batch: GridNavEpisodes, index: int) -> np.ndarray:
        return rgb_frame(batch.state, index)

    @property
    def episode_bytes(self) -> int:
        return core.episode_bytes(self.config)

    def check(self) -> None:
        core.reset(self.config, [0])  # a world that cannot make a map is refused here, before any output exists

    @property
    def observation_name(self) -> str:
        return f"{self.config.obs_mode} observations"

    def to_dict(self) -> dict[str, Any]:
        """The config's fields, and the demonstrator where it is not the expert (so an expert world's identity is
        its config alone, as before demonstrators existed)."""
        values = self.config.to_dict()
        if self.demonstrator != "expert":
            values["demonstrator"] = self.demonstrator
        if self.demonstrator == "noisy":
            values["demo_noise"] = self.demo_noise
        return values | self.file_fields()

    def environment(self) -> dict[str, Any]:
        return self.config.to_dict()

    def describe(self) -> str:
        c = self.config
        rooms = f", rooms of {c.room_size}" if c.generator == "rooms" and c.layout is None else ""
        demos = {"expert": "", "blind": ", mover-blind demonstrator",
                 "noisy": f", demonstrator {self.demo_noise:.0%} random"}[self.demonstrator]
        if self.demonstrations is not None:
            demos = f", demonstrations from {Path(self.demonstrations.path).name}"
        return (f"GridNav {c.height}x{c.width}{rooms}, {c.n_obstacles} obstacles, {c.n_agents} moving agents, "
                f"{c.obs_mode}{demos}")

