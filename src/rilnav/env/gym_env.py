"""`GridNavEnv`: the Gymnasium environment, which is the batched core with a batch of one."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from rilnav.env import core, render, spaces
from rilnav.env.config import GridNavConfig, config_from_kwargs

RENDER_MODES = ("human", "rgb_array", "ansi")


def _seed_from(np_random: np.random.Generator) -> int:
    return int(np_random.integers(0, 2**63, dtype=np.int64))


def check_render_mode(render_mode: str | None, allowed: tuple[str, ...]) -> str | None:
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode={render_mode!r} is unknown: allowed {', '.join(allowed)} or None")
    return render_mode


class GridNavEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Navigate from the start to the goal among static obstacles and randomly moving agents.

    ## Actions (`Discrete(4)`)
    | action | move                       |
    |--------|----------------------------|
    | 0      | up (row - 1; row 0 is top) |
    | 1      | down (row + 1)             |
    | 2      | left (col - 1)             |
    | 3      | right (col + 1)            |

    ## Observations
    - `obs_mode="grid"`: `Box(0, 1, (4, H, W), uint8)`, planes obstacles, other agents, goal, self.
    - `obs_mode="egocentric"`: `Box(-1, 1, (3 * V * V + 2,), float32)`: a V x V window centred on the agent
      (planes obstacles - outside the grid reads as obstacle -, other agents, goal), then the goal's offset
      (d_row / (H - 1), d_col / (W - 1)).

    ## Dynamics, each step
    The agent moves (off the grid it stays put; into an obstacle it collides); then each other agent, in
    index order, moves in a random direction unless that cell is off the grid, an obstacle, the goal or
    another moving agent's. The agent collides with another agent when they share a cell or swap cells.
    After a collision the agent stands on its previous cell.

    ## Rewards
    `reward_step` every step, plus `reward_goal` on reaching the goal, plus `reward_collision` on a collision
    (defaults +1, -1, -0.01).

    ## Episode end
    - terminated: the goal is reached (success), or a collision with `collision_ends_episode=True`;
    - truncated: `max_steps` steps (default 100) without termination.

    ## Info
    `success` (bool), `collision` (bool), `collision_cause` ("none", "obstacle", "agent", "wall"), `steps`.

    ## Seeding
    `reset(seed=s)` starts episode 0 of seed s; each later `reset()` starts the seed's next episode;
    `reset(options={"episode": k})` starts episode k of the current seed (to replay a map). What
    happens is a pure function of (seed, episode, step), so env i of `GridNavVectorEnv` seeded with s
    behaves exactly as this env seeded with s + i.

    ## Registered id
    `rilnav/GridNav-v0` (`gymnasium.make` and `gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`);
    keyword arguments are `GridNavConfig` fields, or `config=GridNavConfig(...)`.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 8}

    def __init__(self, config: GridNavConfig | None = None, render_mode: str | None = None, **fields: Any) -> None:
        self.config = config_from_kwargs(config, fields)
        self.render_mode = check_render_mode(render_mode, RENDER_MODES)
        self.params = core.make_params(self.config)
        self.observation_space = spaces.observation_space(self.config)
        self.action_space = spaces.action_space()
        self._state: core.EnvState | None = None
        self._obs = np.zeros((1, *self.observation_space.shape), dtype=self.observation_space.dtype)
        self._actions = np.zeros(1, dtype=np.int64)
        self._window: render.Window | None = None

    @property
    def state(self) -> core.EnvState:
        """The core state (a batch of one); read it, don't change it."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        episode = _episode_option(options)
        if seed is not None or self._state is None:
            env_seed = seed if seed is not None else _seed_from(self.np_random)
            self._state = core.reset(self.params, [env_seed], [episode or 0])
        else:
            self._state.episode[0] = self._state.episode[0] + 1 if episode is None else episode
            core.reset_inplace(self._state, np.ones(1, dtype=np.bool_))
        core.observe_into(self._state, self._obs)
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), {"seed": int(self._state.seed[0]), "episode": int(self._state.episode[0])}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        state = self.state
        self._actions[0] = _action_index(action)
        result = core.step_inplace(state, self._actions)
        core.observe_into(state, self._obs)
        cause = int(result.collision_cause[0])
        info = {
            "success": bool(result.success[0]),
            "collision": cause != core.CAUSE_NONE,
            "collision_cause": core.COLLISION_CAUSES[cause],
            "steps": int(state.steps[0]),
        }
        if self.render_mode == "human":
            self.render()
        return (self._obs[0].copy(), float(result.reward[0]), bool(result.terminated[0]),
                bool(result.truncated[0]), info)

    def render(self) -> np.ndarray | str | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode= to the constructor")
            return None
        if self.render_mode == "ansi":
            return render.text_frame(self.state)
        frame = render.rgb_frame(self.state)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = render.Window(fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None


def _episode_option(options: dict[str, Any] | None) -> int | None:
    """`options={"episode": k}` replays episode k of the seed (the same map again for k = current)."""
    if not options or "episode" not in options:
        return None
    episode = options["episode"]
    if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or episode < 0:
        raise ValueError(f"options['episode']={episode!r} must be an integer >= 0")
    return int(episode)


def _action_index(action: Any) -> int:
    """The action as an int in 0..3; anything else is a `ValueError` (never silently mapped)."""
    if isinstance(action, np.ndarray) and action.size == 1:
        action = action.reshape(())[()]
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action {action!r} is invalid: expected an integer 0..3 ({', '.join(core.ACTIONS)})")
    if not 0 <= action <= 3:
        raise ValueError(f"action {action} is invalid: allowed 0..3 ({', '.join(core.ACTIONS)})")
    return int(action)
