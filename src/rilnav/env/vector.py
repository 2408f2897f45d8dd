"""`GridNavVectorEnv`: the native batched Gymnasium vector env over the core (no Python loop over envs)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rilnav.env import core, render, spaces
from rilnav.env.config import GridNavConfig, config_from_kwargs
from rilnav.env.gym_env import _seed_from, check_render_mode
from rilnav.memory import Need, require_memory

STATE_ARRAYS = ("seed", "episode", "steps", "agent", "goal", "others", "obstacles", "autoreset")
"""The arrays of `GridNavVectorEnv.snapshot`: the core state's, then the pending-autoreset flags."""

VECTOR_RENDER_MODES = ("rgb_array", "ansi")


class GridNavVectorEnv(VectorEnv):
    """B independent grid worlds stepped together; env i seeded with s + i equals `GridNavEnv` seeded s + i.

    Autoreset (`autoreset_mode=`, recorded in `metadata["autoreset_mode"]`):
    - `NEXT_STEP` (default, Gymnasium's): the step after an episode ends returns the next episode's first
      observation with reward 0 and terminated = truncated = False; the action given for it is ignored,
      and that transition must not be learned from.
    - `SAME_STEP`: an env whose episode ends is reset in the same step; the returned observation is the
      new episode's, and `info["final_obs"]` (object array, set where `info["_final_obs"]`) and
      `info["final_info"]` hold the last observation and info of the finished episode.
    - `DISABLED`: no reset; use `reset(options={"reset_mask": mask})`.

    Info arrays (each with its `_key` mask): `success`, `collision`, `collision_cause` (int8 index into
    `rilnav.env.core.COLLISION_CAUSES`), `steps`. `copy=False` returns the internal observation buffer
    (overwritten by the next call) to save a copy per step.
    """

    metadata = {"render_modes": list(VECTOR_RENDER_MODES), "render_fps": 8, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: GridNavConfig | None = None, render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, copy: bool = True,
                 **fields: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
        by_name = AutoresetMode.__members__.get(autoreset_mode) if isinstance(autoreset_mode, str) else None
        try:  # the enum, its value ("NextStep") or its name ("NEXT_STEP")
            self.autoreset_mode = by_name or AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = ", ".join(f"{mode.name} ({mode.value!r})" for mode in AutoresetMode)
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is unknown: allowed {allowed}") from None
        self.config = config_from_kwargs(config, fields)
        self.num_envs = int(num_envs)
        self.render_mode = check_render_mode(render_mode, VECTOR_RENDER_MODES)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.params = core.make_params(self.config)
        self._check_memory()
        self.single_observation_space = spaces.observation_space(self.config)
        self.single_action_space = spaces.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.copy = copy
        self._state: core.EnvState | None = None
        self._obs = np.zeros(self.observation_space.shape, dtype=self.single_observation_space.dtype)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._every_env = np.ones(self.num_envs, dtype=np.bool_)
        self._every_env.flags.writeable = False

    def _check_memory(self) -> None:
        """Refuse, in one line, a batch too large for this machine before its arrays are made: each env holds
        its state and observation, the returned copy and the batched space's low and high bounds."""
        obs = int(np.prod(core.observation_shape(self.config))) * core.observation_dtype(self.config).itemsize
        each = core.episode_bytes(self.config) + 3 * obs
        require_memory([Need("the envs", self.num_envs * each, "num_envs")], f"{self.num_envs} GridNav envs")

    @property
    def state(self) -> core.EnvState:
        """The batched core state; read it, don't change it."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of every array of the envs' state (for training checkpoints); `restore` puts them back."""
        return {**{name: array.copy() for name, array in zip(STATE_ARRAYS, self.state.arrays(), strict=False)},
                "autoreset": self._autoreset.copy()}

    def restore(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """Set the envs' state from a `snapshot` (checked against this env's shapes); returns the observations."""
        state = self.state
        current = self.snapshot()
        for name in STATE_ARRAYS:
            given = np.asarray(arrays.get(name))
            if given.shape != current[name].shape or given.dtype != current[name].dtype:
                raise ValueError(f"env state array {name!r} has shape {given.shape} {given.dtype}, these envs need "
                                 f"{current[name].shape} {current[name].dtype}")
        height, width = self.config.height, self.config.width
        for name in ("agent", "goal", "others"):
            cells = np.asarray(arrays[name]).reshape(-1, 2)
            if cells.size and (cells.min() < 0 or cells[:, 0].max() >= height or cells[:, 1].max() >= width):
                raise ValueError(f"env state array {name!r} holds a cell outside the {height}x{width} grid")
        if np.asarray(arrays["steps"]).min(initial=0) < 0 or np.asarray(arrays["episode"]).min(initial=0) < 0:
            raise ValueError("env state arrays 'steps' and 'episode' must not be negative")
        for target, name in zip(state.arrays(), STATE_ARRAYS, strict=False):
            target[...] = arrays[name]
        self._autoreset[...] = arrays["autoreset"]
        core.observe_into(state, self._obs)
        return self._observations()

    def _observations(self) -> np.ndarray:
        return self._obs.copy() if self.copy else self._obs

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs (or those in `options["reset_mask"]`): a seed s gives env i seed s + i, episode 0;
        no seed starts each env's next episode (seeds drawn from `np_random` on the first reset)."""
        is_list = isinstance(seed, (list, tuple, np.ndarray))
        first_seed = seed
        if is_list:  # Gymnasium seeds the vector env's own generator with one int: use the first
            first_seed = int(np.asarray(seed).flat[0]) if np.size(seed) else None
        super().reset(seed=first_seed)
        mask = self._every_env
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)")
        if seed is not None:
            if is_list:
                seeds = seed if isinstance(seed, np.ndarray) else list(seed)
            else:
                seeds = [int(seed) + i for i in range(self.num_envs)]  # Python ints: no int64 overflow
            if np.shape(seeds) != (self.num_envs,):
                raise ValueError(f"seed must be an int or {self.num_envs} ints, got {seed!r}")
        elif self._state is None:
            seeds = _seed_from(self.np_random) + np.arange(self.num_envs)
        else:
            seeds = None
        if self._state is None:
            self._state = core.reset(self.params, seeds)
        else:
            state = self._state
            if seeds is None:
                state.episode[mask] += 1
            else:
                state.seed[mask] = core.as_seeds(seeds)[mask]
                state.episode[mask] = 0
            core.reset_inplace(state, mask)
        self._autoreset[mask] = False
        core.observe_into(self._state, self._obs, mask)
        return self._observations(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        state = self.state
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            result = core.step_inplace(state, actions, self._autoreset)
            np.logical_or(result.terminated, result.truncated, out=self._autoreset)
            core.observe_into(state, self._obs)
            infos = self._infos(result, state)
        else:
            result = core.step_inplace(state, actions)
            core.observe_into(state, self._obs)
            infos = self._infos(result, state)
            done = result.terminated | result.truncated
            if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
                infos.update(self._final(infos, done))
                state.episode[done] += 1
                core.reset_inplace(state, done)
                core.observe_into(state, self._obs, done)
        return self._observations(), result.reward, result.terminated, result.truncated, infos

    def _infos(self, result: core.StepResult, state: core.EnvState) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for key, value in result.info(state).items():
            infos[key] = value
            infos[f"_{key}"] = self._every_env
        return infos

    def _final(self, infos: dict[str, Any], done: np.ndarray) -> dict[str, Any]:
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = self._obs[i].copy()
        final_info = {key: (value.copy() if not key.startswith("_") else done) for key, value in infos.items()}
        return {"final_obs": final_obs, "_final_obs": done, "final_info": final_info, "_final_info": done}

    def render(self) -> tuple[Any, ...] | None:
        """A frame per env: RGB arrays (`rgb_array`) or text maps (`ansi`)."""
        if self.render_mode is None:
            return None
        draw = render.rgb_frame if self.render_mode == "rgb_array" else render.text_frame
        return tuple(draw(self.state, i) for i in range(self.num_envs))
