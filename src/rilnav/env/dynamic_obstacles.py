"""MiniGrid's Dynamic-Obstacles, natively: its rules (minigrid 3.3 `DynamicObstaclesEnv`) as Numba kernels over a
batched state of NumPy arrays, with GridNav's counter-based randomness (what env i does is a pure function of its
seed and its own counters, so a batch of B is exactly B single envs).

Coordinates are MiniGrid's (x, y): x the column, y the row, (0, 0) the top-left wall; directions 0 east, 1 south,
2 west, 3 north. A step, for each env (MiniGrid's `DynamicObstaclesEnv.step`, then `MiniGridEnv.step`):
  0. an action >= 3 is turned into 0 (left), as MiniGrid's `if action >= self.action_space.n: action = 0`;
  1. `not_clear`: the cell in front of the agent holds a wall or a ball (the goal does not count);
  2. each ball in turn draws cells of the 3x3 box around it (clipped to the grid) uniformly, up to 101 draws
     (`place_obj(..., max_tries=100)`), rejecting any cell that is not empty (a wall, the goal, a ball, its own
     cell) or is the agent's; it moves to the first cell accepted, and stays if none is;
  3. the step count grows by one; left / right turn; forward moves onto the front cell if it is now empty or the
     goal, and the goal terminates with reward 1 - 0.9 * steps / max_steps;
  4. truncated = steps >= max_steps (also on a terminating step, as MiniGrid);
  5. forward with `not_clear` is a collision: reward -1, terminated (the agent has still moved if the ball left).
Reset: walls around, the goal at (size-2, size-2), the agent at its start (or a uniform free cell and direction),
then the balls on distinct uniform free cells that are not the agent's (MiniGrid's sequential `place_obj`).
The observation is MiniGrid's 7x7 egocentric `gen_obs` image (`see_through_walls=True`: no occlusion), each
cell's (type, colour, state) divided by 10 and flattened as `rilnav.worlds.minigrid.scaled_flat` does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numba import njit

from rilnav.env.core import as_seeds
from rilnav.env.counter_rng import draw_key, key_below
from rilnav.env.dynamic_obstacles_config import VIEW_SIZE, DynamicObstaclesConfig

STREAM_LAYOUT = 3
"""Counter-based draws of a reset (counter 0; index 0 the agent's cell, 1 its direction, 2 + j ball j's cell)."""
STREAM_BALLS = 4
"""Draws of the balls' moves (counter = the step of the episode; index = ball * DRAWS + try)."""
DRAWS = 101
"""Draws a ball gets per move: MiniGrid's `place_obj` raises only when `num_tries > max_tries` (100)."""
EMPTY, WALL, GOAL, BALL = 0, 1, 2, 3
"""Cell codes of the state's `cells` map (the agent is not in it, as in MiniGrid's grid)."""
ENCODING = np.array([[1, 0, 0], [2, 5, 0], [8, 1, 0], [6, 2, 0]], dtype=np.uint8)
"""MiniGrid's (OBJECT_TO_IDX, COLOR_TO_IDX, state) of each cell code: empty, grey wall, green goal, blue ball."""
IMAGE_SCALE = 10.0
"""What `rilnav.worlds.minigrid.scaled_flat` divides the image by."""
CELL_VALUES = (ENCODING.astype(np.float64) / IMAGE_SCALE).astype(np.float32)
CELL_VALUES.flags.writeable = False
OBS_SIZE = VIEW_SIZE * VIEW_SIZE * 3
LEFT, RIGHT, FORWARD = 0, 1, 2
TERMINATED, TRUNCATED, SUCCESS, COLLISION = range(4)
"""Rows of a step's (4, B) bool flags."""
N_ACTIONS = 3
DIR_DX = np.array([1, 0, -1, 0], dtype=np.int32)  # MiniGrid's DIR_TO_VEC
DIR_DY = np.array([0, 1, 0, -1], dtype=np.int32)

_SIZE, _BALLS, _MAX_STEPS, _RANDOM, _START_X, _START_Y, _START_DIR = range(7)


@dataclass(frozen=True)
class Params:
    """The kernels' packed view of a config (one int64 array instead of seven arguments)."""

    config: DynamicObstaclesConfig
    iparams: np.ndarray
    """(7,) int64: size, balls, max_steps, random start, start x, start y, start direction (do not change)."""


@lru_cache(maxsize=64)
def make_params(config: DynamicObstaclesConfig) -> Params:
    start = config.agent_start_pos or (0, 0)
    iparams = np.array([config.size, config.balls, config.step_limit, config.random_start, start[0], start[1],
                        config.agent_start_dir], dtype=np.int64)
    return Params(config, iparams)  # left writable: Numba's dispatch of a read-only array costs 0.3 us a call


STATE_ARRAYS = ("seed", "episode", "steps", "agent", "direction", "balls")
"""The arrays that are the state (`DynamicObstaclesState.arrays`); `cells` is derived from them."""


@dataclass(frozen=True)
class DynamicObstaclesState:
    """The batched state of B envs; row i is env i. `cells` is the grid MiniGrid keeps (walls, goal, balls), kept
    in step with `balls` by the kernels (`rebuild_cells` makes it again from the other arrays)."""

    params: Params = field(repr=False, compare=False)
    seed: np.ndarray
    """(B,) uint64."""
    episode: np.ndarray
    """(B,) int64: 0 after a seeded reset, +1 at every later reset."""
    steps: np.ndarray
    """(B,) int32: MiniGrid's `step_count`."""
    agent: np.ndarray
    """(B, 2) int32: the agent's (x, y)."""
    direction: np.ndarray
    """(B,) int32: the agent's direction (0 east, 1 south, 2 west, 3 north)."""
    balls: np.ndarray
    """(B, K, 2) int32: each ball's (x, y), in MiniGrid's `obstacles` order (the order they move in)."""
    cells: np.ndarray
    """(B, size, size) uint8, indexed [i, y, x]: EMPTY, WALL, GOAL or BALL."""

    @property
    def batch_size(self) -> int:
        return int(self.seed.shape[0])

    @property
    def config(self) -> DynamicObstaclesConfig:
        return self.params.config

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The state's arrays in `STATE_ARRAYS` order."""
        return self.seed, self.episode, self.steps, self.agent, self.direction, self.balls

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The kernels' argument order: the state's arrays, then `cells`."""
        return (*self.arrays(), self.cells)

    def copy(self) -> DynamicObstaclesState:
        return DynamicObstaclesState(self.params, *(array.copy() for array in self.kernel_arrays()))

    def select(self, index: int | slice | np.ndarray) -> DynamicObstaclesState:
        """The sub-batch at `index` (an int gives a batch of one), as copies."""
        if isinstance(index, (int, np.integer)):
            index = slice(int(index), int(index) + 1)
        return DynamicObstaclesState(self.params, *(array[index].copy() for array in self.kernel_arrays()))


def empty_state(config: DynamicObstaclesConfig, batch: int) -> DynamicObstaclesState:
    """Zeroed arrays for `batch` envs (not a valid state until reset or `rebuild_cells`)."""
    size, k = config.size, config.balls
    return DynamicObstaclesState(
        make_params(config), seed=np.zeros(batch, dtype=np.uint64), episode=np.zeros(batch, dtype=np.int64),
        steps=np.zeros(batch, dtype=np.int32), agent=np.zeros((batch, 2), dtype=np.int32),
        direction=np.zeros(batch, dtype=np.int32), balls=np.zeros((batch, k, 2), dtype=np.int32),
        cells=np.zeros((batch, size, size), dtype=np.uint8))


# ---------------------------------------------------------------------------------------------------
# The rules (Numba kernels). Each `_*_env` function handles env i of the batch.
# ---------------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _below(key, index, n):
    """`key_below` as int64 (Numba would make its uint64 plus an int64 a float)."""
    return np.int64(key_below(key, index, n))


@njit(cache=True, nogil=True)
def _walls_and_goal(i, size, cells):
    """MiniGrid's `_gen_grid` before the agent and the balls: `wall_rect` around, the goal at (size-2, size-2)."""
    cells[i] = EMPTY
    for v in range(size):
        cells[i, 0, v] = WALL
        cells[i, size - 1, v] = WALL
        cells[i, v, 0] = WALL
        cells[i, v, size - 1] = WALL
    cells[i, size - 2, size - 2] = GOAL


@njit(cache=True, nogil=True)
def _reset_env(i, ip, seed, episode, steps, agent, direction, balls, cells, free):
    """Lay out episode `episode[i]` of env i. `free` is scratch of size**2 cells (y * size + x)."""
    size, k = ip[_SIZE], ip[_BALLS]
    steps[i] = 0
    _walls_and_goal(i, size, cells)
    n = 0
    for y in range(1, size - 1):
        for x in range(1, size - 1):
            if cells[i, y, x] == EMPTY:
                free[n] = y * size + x
                n += 1
    key = draw_key(seed[i], STREAM_LAYOUT, episode[i], 0)
    if ip[_RANDOM]:  # place_agent(): a uniform empty cell, then a uniform direction
        slot = _below(key, 0, n)
        direction[i] = _below(key, 1, 4)
    else:
        slot = 0
        while free[slot] != ip[_START_Y] * size + ip[_START_X]:
            slot += 1
        direction[i] = ip[_START_DIR]
    agent[i, 0], agent[i, 1] = free[slot] % size, free[slot] // size
    n -= 1
    free[slot] = free[n]
    for j in range(k):  # place_obj(Ball()) in turn: distinct uniform empty cells, not the agent's
        pick = j + _below(key, 2 + j, n - j)
        free[j], free[pick] = free[pick], free[j]
        x, y = free[j] % size, free[j] // size
        balls[i, j, 0], balls[i, j, 1] = x, y
        cells[i, y, x] = BALL


@njit(cache=True, nogil=True)
def _move_balls(i, size, k, key, ax, ay, balls, cells):
    """Every ball in turn: rejection sampling in its clipped 3x3 box, 101 draws at most; the old cell is cleared
    only when a new one was found."""
    for b in range(k):
        ox, oy = balls[i, b, 0], balls[i, b, 1]
        low_x, low_y = max(ox - 1, 0), max(oy - 1, 0)
        span_x, span_y = min(low_x + 3, size) - low_x, min(low_y + 3, size) - low_y
        for attempt in range(DRAWS):
            r = _below(key, b * DRAWS + attempt, span_x * span_y)
            x, y = low_x + r // span_y, low_y + r % span_y
            if cells[i, y, x] != EMPTY or (x == ax and y == ay):
                continue
            cells[i, y, x] = BALL
            cells[i, oy, ox] = EMPTY
            balls[i, b, 0], balls[i, b, 1] = x, y
            break


@njit(cache=True, nogil=True)
def _step_env(i, ip, action, seed, episode, steps, agent, direction, balls, cells, reward, flags):
    """Advance env i by one step (the rules in this module's docstring); flags[:, i] = terminated, truncated,
    success, collision."""
    size, k, max_steps = ip[_SIZE], ip[_BALLS], ip[_MAX_STEPS]
    if action >= N_ACTIONS:
        action = LEFT
    ax, ay, d = agent[i, 0], agent[i, 1], direction[i]
    fx, fy = ax + DIR_DX[d], ay + DIR_DY[d]
    before = cells[i, fy, fx]
    not_clear = before == WALL or before == BALL
    _move_balls(i, size, k, draw_key(seed[i], STREAM_BALLS, episode[i], steps[i]), ax, ay, balls, cells)
    count = steps[i] + 1
    steps[i] = count
    r, done, reached = 0.0, False, False
    if action == LEFT:
        direction[i] = (d + 3) % 4
    elif action == RIGHT:
        direction[i] = (d + 1) % 4
    else:
        now = cells[i, fy, fx]
        if now == EMPTY or now == GOAL:
            agent[i, 0], agent[i, 1] = fx, fy
        if now == GOAL:
            done, reached = True, True
            r = 1 - 0.9 * (count / max_steps)
    hit = action == FORWARD and not_clear
    if hit:
        r, done = -1.0, True
    reward[i] = r
    flags[TERMINATED, i] = done
    flags[TRUNCATED, i] = count >= max_steps
    flags[SUCCESS, i] = reached
    flags[COLLISION, i] = hit


@njit(cache=True, nogil=True)
def _observe_env(i, agent, direction, cells, out):
    """MiniGrid's `gen_obs` image of env i, scaled and flattened: view cell (vx, vy) at out[(vx * 7 + vy) * 3 + c],
    the agent at (3, 6) looking towards vy = 0, cells off the grid as walls, the agent's own cell empty."""
    size = cells.shape[1]
    ax, ay, d = agent[i, 0], agent[i, 1], direction[i]
    fx, fy = DIR_DX[d], DIR_DY[d]
    rx, ry = -fy, fx  # MiniGrid's right_vec
    half = VIEW_SIZE // 2
    for vx in range(VIEW_SIZE):
        for vy in range(VIEW_SIZE):
            ahead, aside = VIEW_SIZE - 1 - vy, vx - half
            x, y = ax + fx * ahead + rx * aside, ay + fy * ahead + ry * aside
            code = WALL
            if 0 <= x < size and 0 <= y < size:
                code = cells[i, y, x]
            if ahead == 0 and aside == 0:
                code = EMPTY
            base = (vx * VIEW_SIZE + vy) * 3
            out[i, base] = CELL_VALUES[code, 0]
            out[i, base + 1] = CELL_VALUES[code, 1]
            out[i, base + 2] = CELL_VALUES[code, 2]


@njit(cache=True, nogil=True)
def _reset_kernel(ip, mask, seed, episode, steps, agent, direction, balls, cells, obs, observe):
    """Reset the envs where `mask` (and write their observations into `obs` when `observe`)."""
    free = np.empty(cells.shape[1] * cells.shape[2], dtype=np.int64)
    for i in range(seed.shape[0]):
        if mask[i]:
            _reset_env(i, ip, seed, episode, steps, agent, direction, balls, cells, free)
            if observe:
                _observe_env(i, agent, direction, cells, obs)


@njit(cache=True, nogil=True)
def _first_bad_action(actions, active, autoreset):
    """-1, or -2 - i for the first env i that would step with a negative action (MiniGrid's "Unknown action")."""
    for i in range(actions.shape[0]):
        if active[i] and not autoreset[i] and actions[i] < 0:
            return -2 - i
    return -1


@njit(cache=True, nogil=True)
def _step_one(i, ip, actions, autoreset, seed, episode, steps, agent, direction, balls, cells, reward, flags, free):
    """Env i's step, or its next episode where `autoreset` (reward 0, not done); returns the reset scratch (made on
    the first reset)."""
    reward[i] = 0.0
    flags[TERMINATED, i], flags[TRUNCATED, i], flags[SUCCESS, i], flags[COLLISION, i] = False, False, False, False
    if autoreset[i]:
        if free.shape[0] == 0:
            free = np.empty(cells.shape[1] * cells.shape[2], dtype=np.int64)
        episode[i] += 1
        _reset_env(i, ip, seed, episode, steps, agent, direction, balls, cells, free)
    else:
        _step_env(i, ip, actions[i], seed, episode, steps, agent, direction, balls, cells, reward, flags)
    return free


@njit(cache=True, nogil=True)
def _step_kernel(ip, actions, active, autoreset, seed, episode, steps, agent, direction, balls, cells,
                 reward, flags, obs, observe):
    """Step the envs where `active`; those in `autoreset` start their next episode instead (reward 0, not done);
    the others' outcomes are zero. Writes the observations of the envs it touched when `observe`.
    Returns -1, or -2 - i for a negative action of env i (checked before anything changes)."""
    failed = _first_bad_action(actions, active, autoreset)
    if failed != -1:
        return failed
    free = actions[:0]  # reset scratch, made on the first reset (an empty view allocates nothing)
    for i in range(seed.shape[0]):
        if not active[i]:
            reward[i] = 0.0
            flags[:, i] = False
            continue
        free = _step_one(i, ip, actions, autoreset, seed, episode, steps, agent, direction, balls, cells, reward,
                         flags, free)
        if observe:
            _observe_env(i, agent, direction, cells, obs)
    return -1


@njit(cache=True, nogil=True)
def _vector_step_kernel(ip, actions, autoreset, seed, episode, steps, agent, direction, balls, cells, reward, flags,
                        obs):
    """`_step_kernel` for a vector env: every env, observed, and `autoreset` set to the envs whose episode ended
    (NEXT_STEP autoreset). Fewer arguments: at one env, Numba's per-argument dispatch is most of a step's cost."""
    for i in range(seed.shape[0]):
        if not autoreset[i] and actions[i] < 0:
            return -2 - i
    free = actions[:0]
    for i in range(seed.shape[0]):
        was_reset = autoreset[i]
        free = _step_one(i, ip, actions, autoreset, seed, episode, steps, agent, direction, balls, cells, reward,
                         flags, free)
        autoreset[i] = (not was_reset) and (flags[TERMINATED, i] or flags[TRUNCATED, i])
        _observe_env(i, agent, direction, cells, obs)
    return -1


@njit(cache=True, nogil=True)
def _observe_kernel(mask, agent, direction, cells, out):
    for i in range(agent.shape[0]):
        if mask[i]:
            _observe_env(i, agent, direction, cells, out)


@njit(cache=True, nogil=True)
def _rebuild_cells_kernel(ip, agent, balls, cells):
    """Make `cells` from the agent and the balls; returns -1, or the first env whose agent or balls are not on
    distinct free cells inside the walls (a ball may not be on the goal or the agent's cell)."""
    size, k = ip[_SIZE], ip[_BALLS]
    for i in range(agent.shape[0]):
        _walls_and_goal(i, size, cells)
        ax, ay = agent[i, 0], agent[i, 1]
        if not (1 <= ax <= size - 2 and 1 <= ay <= size - 2):
            return i
        for b in range(k):
            x, y = balls[i, b, 0], balls[i, b, 1]
            if not (1 <= x <= size - 2 and 1 <= y <= size - 2) or cells[i, y, x] != EMPTY or (x == ax and y == ay):
                return i
            cells[i, y, x] = BALL
    return -1


# ---------------------------------------------------------------------------------------------------
# Python API: pure functions, and in-place variants for callers that own their buffers.
# ---------------------------------------------------------------------------------------------------


def reset(config: DynamicObstaclesConfig, seeds: np.ndarray | list[int],
          episodes: np.ndarray | list[int] | None = None) -> DynamicObstaclesState:
    """A new batch: env i lays out episode `episodes[i]` (default 0) of seed `seeds[i]`."""
    seed = as_seeds(seeds)
    state = empty_state(config, seed.shape[0])
    state.seed[:] = seed
    if episodes is not None:
        state.episode[:] = episodes
    reset_inplace(state, np.ones(seed.shape[0], dtype=np.bool_))
    return state


def reset_inplace(state: DynamicObstaclesState, mask: np.ndarray, obs: np.ndarray | None = None) -> None:
    """Lay out the current episode (`state.episode`) of the envs where `mask`; their observations into `obs`."""
    out = obs if obs is not None else _NO_OBS
    _reset_kernel(state.params.iparams, mask, *state.kernel_arrays(), out, obs is not None)


_NO_OBS = np.zeros((0, OBS_SIZE), dtype=np.float32)


@dataclass(frozen=True)
class StepResult:
    """Per-env outcome of one batched step (views of one (4, B) flags array)."""

    reward: np.ndarray
    """(B,) float64: MiniGrid's reward (1 - 0.9 * steps / max_steps at the goal, -1 on a collision, else 0)."""
    flags: np.ndarray = field(repr=False)
    """(4, B) bool: the rows below."""

    @property
    def terminated(self) -> np.ndarray:
        """(B,) bool: reached the goal, or collided."""
        return self.flags[TERMINATED]

    @property
    def truncated(self) -> np.ndarray:
        """(B,) bool: the step count reached max_steps (MiniGrid sets it on a terminating step too)."""
        return self.flags[TRUNCATED]

    @property
    def success(self) -> np.ndarray:
        """(B,) bool: reached the goal on this step."""
        return self.flags[SUCCESS]

    @property
    def collision(self) -> np.ndarray:
        """(B,) bool: moved forward while a wall or a ball stood in front."""
        return self.flags[COLLISION]


def check_actions(actions: np.ndarray, batch: int) -> np.ndarray:
    """Shape and dtype checks; the kernel refuses negative values (MiniGrid's "Unknown action")."""
    values = np.asarray(actions)
    if values.shape != (batch,):
        raise ValueError(f"actions must have shape ({batch},), got {values.shape}")
    if values.dtype != np.int64:
        if not np.issubdtype(values.dtype, np.integer):
            raise ValueError(f"actions must be integers >= 0 (0 left, 1 right, 2 forward; >= 3 acts as left), "
                             f"got dtype {values.dtype}")
        values = values.astype(np.int64)
    return values


def step_arrays(state: DynamicObstaclesState, actions: np.ndarray, active: np.ndarray, autoreset: np.ndarray,
                obs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`step_inplace`'s work with every mask given: (reward (B,), flags (4, B))."""
    batch = state.batch_size
    if type(actions) is not np.ndarray or actions.dtype != np.int64 or actions.shape != (batch,):
        actions = check_actions(actions, batch)
    reward, flags = np.empty(batch), np.empty((4, batch), dtype=np.bool_)
    failed = _step_kernel(state.params.iparams, actions, active, autoreset, state.seed, state.episode, state.steps,
                          state.agent, state.direction, state.balls, state.cells, reward, flags,
                          _NO_OBS if obs is None else obs, obs is not None)
    if failed != -1:
        _raise_bad_action(actions, failed)
    return reward, flags


class Stepper:
    """A vector env's hot path: one kernel call per step (step, NEXT_STEP autoreset, observations) on a state's
    arrays, bound once; `autoreset` holds the envs whose episode ended on the last step. At one env the call's
    argument checking is most of the cost, so everything it needs is made here and kept writable."""

    def __init__(self, state: DynamicObstaclesState, obs: np.ndarray) -> None:
        self.state, self.obs = state, obs
        batch = state.batch_size
        self.autoreset = np.zeros(batch, dtype=np.bool_)
        self._shape, self._flags_shape = (batch,), (4, batch)
        self._ip, self._arrays = state.params.iparams, state.kernel_arrays()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(reward (B,), flags (4, B)) of one step of every env; the observations are in `obs`."""
        if type(actions) is not np.ndarray or actions.dtype is not _INT64 or actions.shape != self._shape:
            actions = check_actions(actions, self._shape[0])
        reward, flags = np.empty(self._shape), np.empty(self._flags_shape, _BOOL)
        failed = _vector_step_kernel(self._ip, actions, self.autoreset, *self._arrays, reward, flags, self.obs)
        if failed != -1:
            _raise_bad_action(actions, failed)
        return reward, flags


_INT64, _BOOL = np.dtype(np.int64), np.dtype(np.bool_)


def _raise_bad_action(actions: np.ndarray, failed: int) -> None:
    bad = -2 - failed
    raise ValueError(f"action {actions[bad]} of env {bad} is invalid: allowed 0 left, 1 right, 2 forward "
                     "(MiniGrid turns any action >= 3 into left)")


def step_inplace(state: DynamicObstaclesState, actions: np.ndarray, autoreset: np.ndarray | None = None,
                 active: np.ndarray | None = None, obs: np.ndarray | None = None) -> StepResult:
    """Advance the envs where `active` (default all) in place; those in `autoreset` start their next episode
    instead. With `obs`, the observations of the envs touched are written there in the same kernel call."""
    batch = state.batch_size
    active = np.ones(batch, dtype=np.bool_) if active is None else active
    autoreset = np.zeros(batch, dtype=np.bool_) if autoreset is None else autoreset
    return StepResult(*step_arrays(state, actions, active, autoreset, obs))


def step(state: DynamicObstaclesState, actions: np.ndarray
         ) -> tuple[DynamicObstaclesState, StepResult]:
    """Pure step: the new state and the outcome; `state` is left unchanged."""
    new_state = state.copy()
    return new_state, step_inplace(new_state, actions)


def observe_into(state: DynamicObstaclesState, out: np.ndarray, mask: np.ndarray | None = None) -> None:
    """Write the (B, 147) float32 observations of the envs where `mask` (default all) into `out`."""
    if mask is None:
        mask = np.ones(state.batch_size, dtype=np.bool_)
    _observe_kernel(mask, state.agent, state.direction, state.cells, out)


def observe(state: DynamicObstaclesState) -> np.ndarray:
    """(B, 147) float32: every env's observation."""
    out = np.empty((state.batch_size, OBS_SIZE), dtype=np.float32)
    observe_into(state, out)
    return out


def rebuild_cells(state: DynamicObstaclesState) -> None:
    """Make `state.cells` again from the agent and the balls (after the arrays were set from elsewhere); a
    `ValueError` names the first env whose positions are not a Dynamic-Obstacles state."""
    failed = _rebuild_cells_kernel(state.params.iparams, state.agent, state.balls, state.cells)
    if failed >= 0:
        size = state.config.size
        raise ValueError(f"env {failed}'s agent {state.agent[failed].tolist()} and balls "
                         f"{state.balls[failed].tolist()} are not on distinct cells inside the walls of a "
                         f"{size}x{size} grid off the goal {list(state.config.goal)}")


def episode_bytes(config: DynamicObstaclesConfig) -> int:
    """Bytes one env of a batch holds (its cells, balls, observation, step results), for memory estimates."""
    return config.size**2 + 8 * config.balls + 4 * OBS_SIZE + 64


# ---------------------------------------------------------------------------------------------------
# A picture (NumPy only), in MiniGrid's colours.
# ---------------------------------------------------------------------------------------------------

COLOURS = np.array([[0, 0, 0], [100, 100, 100], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
"""RGB of each cell code (MiniGrid's COLORS: grey walls, green goal, blue balls on black)."""
AGENT_COLOUR = np.array([255, 0, 0], dtype=np.uint8)


def rgb_frame(state: DynamicObstaclesState, index: int = 0, tile: int = 16) -> np.ndarray:
    """(size * tile, size * tile, 3) uint8: env `index`'s cells, balls as discs, the agent as a red triangle
    pointing its way."""
    cells = state.cells[index]
    frame = np.repeat(np.repeat(COLOURS[cells], tile, axis=0), tile, axis=1)
    v, u = np.mgrid[0:tile, 0:tile]
    centre = (tile - 1) / 2
    disc = (u - centre) ** 2 + (v - centre) ** 2 <= (0.31 * tile) ** 2
    for y, x in zip(*np.nonzero(cells == BALL), strict=True):
        block = frame[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile]
        block[:] = 0
        block[disc] = COLOURS[BALL]
    ax, ay, d = (int(v) for v in (*state.agent[index], state.direction[index]))
    ahead = (u - centre) * DIR_DX[d] + (v - centre) * DIR_DY[d]  # along the agent's direction
    aside = np.abs((u - centre) * DIR_DY[d] - (v - centre) * DIR_DX[d])
    triangle = (ahead >= -0.4 * tile) & (aside <= (0.4 * tile - ahead) * 0.6)
    frame[ay * tile:(ay + 1) * tile, ax * tile:(ax + 1) * tile][triangle] = AGENT_COLOUR
    return frame
