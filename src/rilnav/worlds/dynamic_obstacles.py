"""MiniGrid's Dynamic-Obstacles as a native world: MiniGrid's rules and observations (`rilnav.env.dynamic_obstacles`)
on a batched Numba core, with GridNav's counter-based randomness, so batches, vector envs, snapshots and branches
cost what GridNav's do instead of a Python env per episode.

The observations are those a `MiniGridWorld` of the same id gives (147 float32 values in [0, 1]), and so are the
action space (left, right, forward), the rewards and the reading (success: the goal; collision: forward into a wall
or a ball), so a policy trained in one acts in the other. What differs is only the random stream: the same seed
lays out a different map than MiniGrid's, drawn from the same distribution (docs/environment.md).
The kernels are imported on first use (`episodes`, `vector_env`, `expert`), not with this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rilnav.env.dynamic_obstacles_config import VIEW_SIZE, DynamicObstaclesConfig, env_id_config, native_id
from rilnav.memory import Need, require_memory
from rilnav.worlds.base import StepOutcome, World, WorldError

if TYPE_CHECKING:
    from rilnav.env.dynamic_obstacles import DynamicObstaclesState  # start-up: annotations only, no Numba

OBS_SIZE = VIEW_SIZE * VIEW_SIZE * 3
N_ACTIONS = 3


def _kernels():
    """The Numba core, imported when a world is first stepped."""
    from rilnav.env import dynamic_obstacles  # start-up: Numba loads when a world is first stepped

    return dynamic_obstacles


class DynamicObstaclesEpisodes:
    """A batch of native Dynamic-Obstacles episodes; only the envs asked to step do (finished ones keep their last
    observation)."""

    def __init__(self, config: DynamicObstaclesConfig, seeds: np.ndarray | None = None,
                 state: DynamicObstaclesState | None = None) -> None:
        core = _kernels()
        self.state = core.reset(config, seeds) if state is None else state
        self.size = self.state.batch_size
        self._obs = core.observe(self.state)

    def observations(self) -> np.ndarray:
        return self._obs

    def step(self, actions: np.ndarray, active: np.ndarray) -> StepOutcome:
        result = _kernels().step_inplace(self.state, np.asarray(actions, dtype=np.int64),
                                         active=np.asarray(active, dtype=np.bool_), obs=self._obs)
        return StepOutcome(result.reward, result.terminated, result.truncated, result.success, result.collision)

    def restore(self, snapshot: DynamicObstaclesState) -> None:
        """Put back a copy of the state taken earlier (`DynamicObstaclesWorld.snapshot`)."""
        for target, source in zip(self.state.kernel_arrays(), snapshot.kernel_arrays(), strict=True):
            target[...] = source
        _kernels().observe_into(self.state, self._obs)


def _seed_from(np_random: np.random.Generator) -> int:
    return int(np_random.integers(0, 2**63, dtype=np.int64))


class DynamicObstaclesVectorEnv(VectorEnv):
    """B native Dynamic-Obstacles envs stepped together with NEXT_STEP autoreset: the step after an episode ends
    returns the next episode's first observation with reward 0 (its action ignored). Info: bool `success` and
    `collision`, each with its `_key` mask. `reset(seed=s)` seeds env i with s + i (or a list, one
    seed an env); a later `reset()` starts each env's next episode of its seed."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: DynamicObstaclesConfig | None = None, copy: bool = True,
                 render_mode: str | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is unknown: allowed rgb_array or None")
        self.config = config or DynamicObstaclesConfig()
        self.num_envs, self.copy, self.render_mode = int(num_envs), copy, render_mode
        self._core = _kernels()
        require_memory([Need("the envs", self.num_envs * (self._core.episode_bytes(self.config) + 3 * 4 * OBS_SIZE),
                             "num_envs")], f"{self.num_envs} Dynamic-Obstacles envs")
        self.single_observation_space = observation_space()
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._stepper = None
        self._obs = np.zeros((self.num_envs, OBS_SIZE), dtype=np.float32)
        self._every = np.ones(self.num_envs, dtype=np.bool_)
        self._every.flags.writeable = False

    @property
    def state(self) -> DynamicObstaclesState:
        """The batched state; read it, don't change it."""
        if self._stepper is None:
            raise RuntimeError("call reset() before using the environment")
        return self._stepper.state

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        is_list = isinstance(seed, (list, tuple, np.ndarray))
        super().reset(seed=(int(np.asarray(seed).flat[0]) if is_list and np.size(seed) else
                            None if is_list else seed))
        if seed is not None:
            seeds = list(seed) if is_list else [int(seed) + i for i in range(self.num_envs)]
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} ints, got {seed!r}")
        elif self._stepper is None:
            seeds = [_seed_from(self.np_random) + i for i in range(self.num_envs)]
        else:
            seeds = None
        if seeds is not None:
            self._stepper = self._core.Stepper(self._core.reset(self.config, seeds), self._obs)
        else:
            self.state.episode[:] += 1
            self._core.reset_inplace(self.state, self._every)
        self._stepper.autoreset[:] = False
        self._core.observe_into(self.state, self._obs)
        return self._observations(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One kernel call steps, autoresets and observes every env (the single env's cost is mostly this call)."""
        if self._stepper is None:
            raise RuntimeError("call reset() before using the environment")
        reward, flags = self._stepper.step(actions)
        infos = {"success": flags[2], "_success": self._every, "collision": flags[3], "_collision": self._every}
        # flags rows: terminated, truncated, success, collision (rilnav.env.dynamic_obstacles.TERMINATED, ...)
        return self._obs.copy() if self.copy else self._obs, reward, flags[0], flags[1], infos

    def _observations(self) -> np.ndarray:
        return self._obs.copy() if self.copy else self._obs

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of the state's arrays and the pending-autoreset flags (training checkpoints); `restore` puts
        them back."""
        arrays = dict(zip(self._core.STATE_ARRAYS, (a.copy() for a in self.state.arrays()), strict=True))
        return {**arrays, "autoreset": self._stepper.autoreset.copy()}

    def restore(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """Set the envs' state from a `snapshot` (checked against these envs); returns the observations."""
        current = self.snapshot()
        for name, now in current.items():
            given = np.asarray(arrays.get(name))
            if given.shape != now.shape or given.dtype != now.dtype:
                raise ValueError(f"env state array {name!r} has shape {given.shape} {given.dtype}, these envs need "
                                 f"{now.shape} {now.dtype}")
        if (np.asarray(arrays["steps"]) < 0).any() or (np.asarray(arrays["episode"]) < 0).any() or \
                not np.isin(arrays["direction"], np.arange(4)).all():
            raise ValueError("env state arrays 'steps' and 'episode' must not be negative, 'direction' in 0..3")
        candidate = self.state.copy()
        for target, name in zip(candidate.arrays(), self._core.STATE_ARRAYS, strict=True):
            target[...] = arrays[name]
        self._core.rebuild_cells(candidate)  # refuses positions that are not a state
        for target, source in zip(self.state.kernel_arrays(), candidate.kernel_arrays(), strict=True):
            target[...] = source
        self._stepper.autoreset[...] = arrays["autoreset"]
        self._core.observe_into(self.state, self._obs)
        return self._observations()

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        return tuple(self._core.rgb_frame(self.state, i) for i in range(self.num_envs))


def observation_space() -> spaces.Box:
    """MiniGridWorld's: the 7x7x3 image flattened and scaled into [0, 1]."""
    return spaces.Box(0.0, 1.0, shape=(OBS_SIZE,), dtype=np.float32)


class DynamicObstaclesWorld(World):
    """MiniGrid's Dynamic-Obstacles in `config`, on the native batched core, with the native expert planner."""

    def __init__(self, config: DynamicObstaclesConfig | None = None) -> None:
        config = DynamicObstaclesConfig() if config is None else config
        if not isinstance(config, DynamicObstaclesConfig):
            raise ValueError(f"config must be a DynamicObstaclesConfig, got {type(config).__name__}")
        self.config = config
        registered = config.registered
        self.name = native_id(registered) if registered else f"dynamic-obstacles {config.size}x{config.size}"

    @property
    def observation_space(self) -> spaces.Box:
        return observation_space()

    @property
    def action_space(self) -> spaces.Discrete:
        return spaces.Discrete(N_ACTIONS)

    @property
    def max_steps(self) -> int:
        return self.config.step_limit

    def episodes(self, seeds: np.ndarray) -> DynamicObstaclesEpisodes:
        return DynamicObstaclesEpisodes(self.config, seeds)

    def vector_env(self, num_envs: int) -> DynamicObstaclesVectorEnv:
        return DynamicObstaclesVectorEnv(num_envs, self.config)

    def vector_state(self, envs: DynamicObstaclesVectorEnv) -> DynamicObstaclesState:
        return envs.state

    def expert(self):
        from rilnav.expert.dynamic_obstacles_planner import NativeDynamicObstaclesExpert  # start-up: Numba

        return NativeDynamicObstaclesExpert(self.config.size)

    def snapshot(self, batch: DynamicObstaclesEpisodes) -> DynamicObstaclesState:
        return batch.state.copy()

    def restore(self, batch: DynamicObstaclesEpisodes, snapshot: DynamicObstaclesState) -> None:
        batch.restore(snapshot)

    def save_envs(self, batch: DynamicObstaclesEpisodes, rows: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        arrays = batch.state.kernel_arrays()
        return [tuple(array[row].copy() for array in arrays) for row in np.asarray(rows)]

    def branch(self, saved: Sequence[tuple[np.ndarray, ...]], reseed: np.ndarray) -> DynamicObstaclesEpisodes:
        """The saved envs, stacked; a nonzero reseed replaces an env's seed by a mix of it and the reseed, which
        re-draws the balls' moves from here on (GridNav's rule: the map is laid out; nothing else reads the seed
        before the episode ends)."""
        if not len(saved):
            raise ValueError("branch needs at least one saved env")
        arrays = [np.stack(column) for column in zip(*saved, strict=True)]
        reseed = np.asarray(reseed, dtype=np.uint64)
        if reseed.shape != (len(saved),):
            raise ValueError(f"reseed must hold one value per saved env ({len(saved)}), got shape {reseed.shape}")
        from rilnav.env.counter_rng import GOLDEN, mix  # start-up: counter_rng loads Numba

        fresh = reseed != 0
        arrays[0][fresh] = mix(arrays[0][fresh] ^ mix(reseed[fresh] * GOLDEN))
        core = _kernels()
        state = core.DynamicObstaclesState(core.make_params(self.config), *arrays)
        return DynamicObstaclesEpisodes(self.config, state=state)

    def frame(self, batch: DynamicObstaclesEpisodes, index: int) -> np.ndarray:
        return _kernels().rgb_frame(batch.state, index)

    @property
    def episode_bytes(self) -> int:
        return 2 * 4 * OBS_SIZE + self.config.size**2 + 8 * self.config.balls + 64

    def check(self) -> None:
        """Every config that validates lays out maps; nothing to try."""

    def to_dict(self) -> dict[str, Any]:
        return self.config.to_dict() | self.file_fields()

    def environment(self) -> dict[str, Any]:
        return self.config.to_dict()

    def describe(self) -> str:
        c = self.config
        start = "random start" if c.random_start else f"start {c.agent_start_pos} facing {c.agent_start_dir}"
        return (f"Dynamic-Obstacles {c.size}x{c.size} (native, MiniGrid's rules), {c.balls} balls, {start}, "
                f"{c.step_limit} steps, flattened 7x7 image")

    @property
    def observation_name(self) -> str:
        return "flattened 7x7 MiniGrid images"


def native_dynamic_obstacles(env_id: str = "rilnav/DynamicObstacles-8x8-v0", **kwargs: Any) -> DynamicObstaclesWorld:
    """The native world of a Dynamic-Obstacles id, MiniGrid's ("MiniGrid-Dynamic-Obstacles-8x8-v0") or rilnav's
    ("rilnav/DynamicObstacles-8x8-v0"), with MiniGrid's constructor arguments in `kwargs` (e.g. max_steps=256)."""
    try:
        return DynamicObstaclesWorld(env_id_config(env_id, kwargs))
    except ValueError as error:
        raise WorldError(str(error)) from None


__all__ = ["DynamicObstaclesEpisodes", "DynamicObstaclesVectorEnv", "DynamicObstaclesWorld",
           "native_dynamic_obstacles"]
