"""The grid world's dynamics, once: pure functions over an explicit batched state of NumPy arrays.

`reset`, `step` and `observe` are pure (they return new arrays and leave their inputs alone); the
`*_inplace` variants do the same work into arrays the caller owns, for the vector env's hot loop. The
rules themselves live in the Numba kernels below (`_reset_env`, `_step_env`, `_observe_*_env`), applied
to each environment of the batch in turn, so a batch of B is exactly B single environments.

A step, for each environment (docs/environment.md, "One step"):
  1. the agent moves; off the grid it stays put (a "wall" collision only with `wall_is_obstacle`);
     into an obstacle it collides and is put back;
  2. every moving agent, in index order, draws a direction and moves unless the target cell is off the
     grid, an obstacle, the goal, or the current cell of another moving agent;
  3. the agent collides with a moving agent when they share a cell or swapped cells;
  4. reaching the goal without a collision is success (so success and collision exclude each other);
     after a collision the agent stands on its previous cell;
  5. reward = reward_step + reward_goal * success + reward_collision * collision;
     terminated = success or (collision and collision_ends_episode);
     truncated = not terminated and steps == max_steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numba import njit

from rilnav.env.config import GridNavConfig, wall_lines
from rilnav.env.counter_rng import STREAM_MAP, STREAM_MOVERS, draw_key, key_below
from rilnav.env.reach import COL_DELTA, ROW_DELTA, is_reachable_with
from rilnav.seeds import as_seeds

ACTIONS = ("up", "down", "left", "right")
COLLISION_CAUSES = ("none", "obstacle", "agent", "wall")
"""`info["collision_cause"]` codes: index into this tuple."""
CAUSE_NONE, CAUSE_OBSTACLE, CAUSE_AGENT, CAUSE_WALL = range(4)
MAX_MAP_ATTEMPTS = 10_000
"""Random layouts tried per reset before giving up on finding one whose goal is reachable."""
GRID_CHANNELS = ("obstacles", "agents", "goal", "self")
EGO_CHANNELS = ("obstacles", "agents", "goal")

# Integer parameters, packed for the kernels (one array argument instead of eleven).
_H, _W, _N_OBST, _K, _MAX_STEPS, _ENDS, _WALL, _USE_LAYOUT, _VIEW, _MIN_DIST, _ROOMS = range(11)
_N_IPARAMS = 11
# Float parameters.
_R_GOAL, _R_COLL, _R_STEP = range(3)


@dataclass(frozen=True)
class EnvParams:
    """Everything static about a world, precomputed once from its config for the kernels."""

    config: GridNavConfig
    iparams: np.ndarray
    """(11,) int64 packed integer parameters."""
    fparams: np.ndarray
    """(3,) float64: reward_goal, reward_collision, reward_step."""
    template: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    """The fixed layout as a batch of one: agent (1, 2), goal (1, 2), others (1, K, 2), obstacles (1, H, W); with
    the rooms generator, obstacles holds its walls (every door closed)."""
    doors: np.ndarray
    """(S, 4) int64, rooms generator only: per wall between two rooms, the cell (row, col) of the first place a
    door may be, how many places there are (the door is drawn among them), and 1 if the wall runs along a row."""
    pair_cumulative: np.ndarray
    """(H*W,) int64: cumulative count of valid (start, goal) pairs by start cell, for uniform sampling."""


@dataclass(frozen=True)
class EnvState:
    """The batched state of B environments; row i is environment i. The arrays are the only thing that
    changes; `params` (the world) is shared and static."""

    params: EnvParams = field(repr=False, compare=False)
    """The world these environments live in."""
    seed: np.ndarray
    """(B,) uint64: each environment's seed."""
    episode: np.ndarray
    """(B,) int64: episode counter (0 after a seeded reset, +1 at every later reset)."""
    steps: np.ndarray
    """(B,) int32: steps taken in the current episode."""
    agent: np.ndarray
    """(B, 2) int32: the agent's (row, col)."""
    goal: np.ndarray
    """(B, 2) int32: the goal's (row, col)."""
    others: np.ndarray
    """(B, K, 2) int32: the moving agents' (row, col)."""
    obstacles: np.ndarray
    """(B, H, W) bool: static obstacles."""

    @property
    def batch_size(self) -> int:
        return int(self.seed.shape[0])

    @property
    def config(self) -> GridNavConfig:
        return self.params.config

    def arrays(self) -> tuple[np.ndarray, ...]:
        """seed, episode, steps, agent, goal, others, obstacles: the kernels' argument order."""
        return self.seed, self.episode, self.steps, self.agent, self.goal, self.others, self.obstacles

    def copy(self) -> EnvState:
        """A deep copy of the arrays (the pure functions use it so their input state is never changed)."""
        return EnvState(self.params, *(array.copy() for array in self.arrays()))

    def select(self, index: int | slice | np.ndarray) -> EnvState:
        """The sub-batch at `index` (an int gives a batch of one), as copies."""
        if isinstance(index, (int, np.integer)):
            index = slice(int(index), int(index) + 1)
        return EnvState(self.params, *(array[index].copy() for array in self.arrays()))


def _pair_counts(height: int, width: int, min_distance: int) -> np.ndarray:
    """For each start cell, how many cells lie at Manhattan distance >= min_distance (O(H*W*H), no H*W square)."""
    cols = np.arange(width)
    counts = np.empty((height, width), dtype=np.int64)
    for row in range(height):
        needed = min_distance - np.abs(np.arange(height) - row)  # per goal row: column distance still needed
        t = needed[None, :]
        c = cols[:, None]
        per_row = np.where(t <= 0, width, np.maximum(0, c - t + 1) + np.maximum(0, width - (c + t)))
        counts[row] = per_row.sum(axis=1)
    return counts.ravel()


@lru_cache(maxsize=64)
def make_params(config: GridNavConfig) -> EnvParams:
    """Precompute the kernels' view of `config`."""
    height, width, k = config.height, config.width, config.n_agents
    iparams = np.zeros(_N_IPARAMS, dtype=np.int64)
    iparams[[_H, _W, _N_OBST, _K, _MAX_STEPS]] = height, width, config.n_obstacles, k, config.max_steps
    iparams[_ENDS] = config.collision_ends_episode
    iparams[_WALL] = config.wall_is_obstacle
    iparams[_USE_LAYOUT] = config.parsed_layout is not None
    iparams[_VIEW] = config.view_size
    iparams[_MIN_DIST] = config.min_goal_distance
    fparams = np.array([config.reward_goal, config.reward_collision, config.reward_step], dtype=np.float64)
    agent, goal = np.zeros((1, 2), dtype=np.int32), np.zeros((1, 2), dtype=np.int32)
    others = np.zeros((1, k, 2), dtype=np.int32)
    obstacles = np.zeros((1, height, width), dtype=np.bool_)
    layout = config.parsed_layout
    doors = np.zeros((0, 4), dtype=np.int64)
    if layout is not None:
        agent[0], goal[0] = layout.start, layout.goal
        others[0] = np.array(layout.movers, dtype=np.int32).reshape(k, 2)
        obstacles[0] = layout.obstacle_mask()
    elif config.generator == "rooms":
        iparams[_ROOMS] = 1
        obstacles[0], doors = _room_walls(height, width, config.room_size)
    pair_cumulative = np.cumsum(_pair_counts(height, width, config.min_goal_distance))
    for array in (iparams, fparams, agent, goal, others, obstacles, pair_cumulative, doors):
        array.flags.writeable = False
    return EnvParams(config, iparams, fparams, (agent, goal, others, obstacles), doors=doors,
                     pair_cumulative=pair_cumulative)


def _room_walls(height: int, width: int, room_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The rooms generator's walls (every door closed) and its door places (`EnvParams.doors`)."""
    rows, cols = wall_lines(height, room_size), wall_lines(width, room_size)
    walls = np.zeros((height, width), dtype=np.bool_)
    walls[list(rows), :] = True
    walls[:, list(cols)] = True
    row_bands = list(zip((0, *(r + 1 for r in rows)), (*rows, height)))  # [first, end) of each band of rooms
    col_bands = list(zip((0, *(c + 1 for c in cols)), (*cols, width)))
    doors = [(first, col, end - first, 0) for col in cols for first, end in row_bands]  # walls down a column
    doors += [(row, first, end - first, 1) for row in rows for first, end in col_bands]  # walls along a row
    return walls, np.array(doors, dtype=np.int64).reshape(-1, 4)


def _as_params(world: GridNavConfig | EnvParams) -> EnvParams:
    if isinstance(world, EnvParams):
        return world
    if isinstance(world, GridNavConfig):
        return make_params(world)
    raise ValueError(f"expected a GridNavConfig or EnvParams, got {type(world).__name__}")


def _empty_state(params: EnvParams, batch: int) -> EnvState:
    c = params.config
    height, width, k = c.height, c.width, c.n_agents
    return EnvState(
        params=params,
        seed=np.zeros(batch, dtype=np.uint64),
        episode=np.zeros(batch, dtype=np.int64),
        steps=np.zeros(batch, dtype=np.int32),
        agent=np.zeros((batch, 2), dtype=np.int32),
        goal=np.zeros((batch, 2), dtype=np.int32),
        others=np.zeros((batch, k, 2), dtype=np.int32),
        obstacles=np.zeros((batch, height, width), dtype=np.bool_),
    )


# ---------------------------------------------------------------------------------------------------
# The rules (Numba kernels). Each `_*_env` function handles environment i of the batch.
# ---------------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _reset_env(i, ip, pair_cumulative, doors, seed, episode, steps, agent, goal, others, obstacles,
               t_agent, t_goal, t_others, t_obstacles, shuffle, seen, queue):
    """Lay out episode `episode[i]` of env i: the fixed layout, or a random map with a reachable goal.

    `shuffle`, `seen` and `queue` are scratch from `_scratch` (no allocation per reset)."""
    steps[i] = 0
    if ip[_USE_LAYOUT]:
        agent[i] = t_agent[0]
        goal[i] = t_goal[0]
        others[i] = t_others[0]
        obstacles[i] = t_obstacles[0]
        return True
    if ip[_ROOMS]:
        return _reset_rooms_env(i, ip, doors, seed, episode, agent, goal, others, obstacles, t_obstacles,
                                shuffle, seen, queue)
    height, width, n_obstacles, k = ip[_H], ip[_W], ip[_N_OBST], ip[_K]
    cells = height * width
    n_pairs = pair_cumulative[cells - 1]
    for attempt in range(MAX_MAP_ATTEMPTS):
        key = draw_key(seed[i], STREAM_MAP, episode[i], attempt)
        # (start, goal): uniform over the pairs at least min_goal_distance apart.
        pick = key_below(key, 0, n_pairs)
        start = np.searchsorted(pair_cumulative, pick, side="right")
        rank = pick - (pair_cumulative[start - 1] if start > 0 else 0)
        start_row, start_col = start // width, start % width
        goal_cell = -1
        for cell in range(cells):
            if abs(cell // width - start_row) + abs(cell % width - start_col) >= ip[_MIN_DIST]:
                if rank == 0:
                    goal_cell = cell
                    break
                rank -= 1
        # Obstacles and movers: a partial Fisher-Yates shuffle of the other cells.
        for cell in range(cells):
            shuffle[cell] = cell
        shuffle[start], shuffle[cells - 1] = shuffle[cells - 1], shuffle[start]
        goal_slot = start if goal_cell == cells - 1 else goal_cell  # where the first swap left it
        shuffle[goal_slot], shuffle[cells - 2] = shuffle[cells - 2], shuffle[goal_slot]
        free = cells - 2
        for j in range(n_obstacles + k):
            swap = j + key_below(key, j + 1, free - j)
            shuffle[j], shuffle[swap] = shuffle[swap], shuffle[j]
        obstacles[i] = False
        for j in range(n_obstacles):
            obstacles[i, shuffle[j] // width, shuffle[j] % width] = True
        goal_row, goal_col = goal_cell // width, goal_cell % width
        if not is_reachable_with(obstacles[i], start_row, start_col, goal_row, goal_col, seen, queue):
            continue
        agent[i, 0], agent[i, 1] = start_row, start_col
        goal[i, 0], goal[i, 1] = goal_row, goal_col
        for j in range(k):
            cell = shuffle[n_obstacles + j]
            others[i, j, 0], others[i, j, 1] = cell // width, cell % width
        return True
    return False


@njit(cache=True, nogil=True)
def _reset_rooms_env(i, ip, doors, seed, episode, agent, goal, others, obstacles, t_obstacles, shuffle, seen, queue):
    """A rooms map: the walls, one door per wall at a random place along it, then start, goal, `n_obstacles` more
    obstacles and the movers on distinct free cells (a partial Fisher-Yates shuffle); the goal at least
    `min_goal_distance` from the start and reachable from it, else the next attempt."""
    height, width, n_obstacles, k = ip[_H], ip[_W], ip[_N_OBST], ip[_K]
    n_doors = doors.shape[0]
    for attempt in range(MAX_MAP_ATTEMPTS):
        key = draw_key(seed[i], STREAM_MAP, episode[i], attempt)
        obstacles[i] = t_obstacles[0]
        for d in range(n_doors):
            place = key_below(key, d, doors[d, 2])
            if doors[d, 3]:  # a wall along a row: the door moves along the columns
                obstacles[i, doors[d, 0], doors[d, 1] + place] = False
            else:
                obstacles[i, doors[d, 0] + place, doors[d, 1]] = False
        free = 0
        for cell in range(height * width):
            if not obstacles[i, cell // width, cell % width]:
                shuffle[free] = cell
                free += 1
        picks = 2 + n_obstacles + k
        for j in range(picks):
            swap = j + key_below(key, n_doors + j, free - j)
            shuffle[j], shuffle[swap] = shuffle[swap], shuffle[j]
        start_row, start_col = shuffle[0] // width, shuffle[0] % width
        goal_row, goal_col = shuffle[1] // width, shuffle[1] % width
        if abs(goal_row - start_row) + abs(goal_col - start_col) < ip[_MIN_DIST]:
            continue
        for j in range(n_obstacles):
            obstacles[i, shuffle[2 + j] // width, shuffle[2 + j] % width] = True
        if not is_reachable_with(obstacles[i], start_row, start_col, goal_row, goal_col, seen, queue):
            continue
        agent[i, 0], agent[i, 1] = start_row, start_col
        goal[i, 0], goal[i, 1] = goal_row, goal_col
        for j in range(k):
            cell = shuffle[2 + n_obstacles + j]
            others[i, j, 0], others[i, j, 1] = cell // width, cell % width
        return True
    return False


@njit(cache=True, nogil=True)
def _step_env(i, ip, fp, action, seed, episode, steps, agent, goal, others, obstacles,
              reward, terminated, truncated, success, cause):
    """Advance env i by one step with the agent's `action` (the rules in this module's docstring)."""
    height, width, k = ip[_H], ip[_W], ip[_K]
    row0, col0 = agent[i, 0], agent[i, 1]
    row, col = row0 + ROW_DELTA[action], col0 + COL_DELTA[action]
    hit = CAUSE_NONE
    if row < 0 or row >= height or col < 0 or col >= width:
        row, col = row0, col0
        if ip[_WALL]:
            hit = CAUSE_WALL
    elif obstacles[i, row, col]:
        hit = CAUSE_OBSTACLE
        row, col = row0, col0
    goal_row, goal_col = goal[i, 0], goal[i, 1]
    step_index = steps[i]
    key = draw_key(seed[i], STREAM_MOVERS, episode[i], step_index)
    swapped = False
    for m in range(k):
        direction = key_below(key, m, 4)
        old_row, old_col = others[i, m, 0], others[i, m, 1]
        new_row, new_col = old_row + ROW_DELTA[direction], old_col + COL_DELTA[direction]
        if new_row < 0 or new_row >= height or new_col < 0 or new_col >= width:
            continue
        if obstacles[i, new_row, new_col] or (new_row == goal_row and new_col == goal_col):
            continue
        taken = False
        for other in range(k):
            if other != m and others[i, other, 0] == new_row and others[i, other, 1] == new_col:
                taken = True
                break
        if taken:
            continue
        others[i, m, 0], others[i, m, 1] = new_row, new_col
        if old_row == row and old_col == col and new_row == row0 and new_col == col0 and (row, col) != (row0, col0):
            swapped = True
    if hit == CAUSE_NONE:
        if swapped:
            hit = CAUSE_AGENT
        else:
            for m in range(k):
                if others[i, m, 0] == row and others[i, m, 1] == col:
                    hit = CAUSE_AGENT
                    break
    collided = hit != CAUSE_NONE
    if collided:
        row, col = row0, col0
    reached = (not collided) and row == goal_row and col == goal_col
    agent[i, 0], agent[i, 1] = row, col
    steps[i] = step_index + 1
    reward[i] = fp[_R_STEP] + (fp[_R_GOAL] if reached else 0.0) + (fp[_R_COLL] if collided else 0.0)
    done = reached or (collided and ip[_ENDS] != 0)
    terminated[i] = done
    truncated[i] = (not done) and steps[i] >= ip[_MAX_STEPS]
    success[i] = reached
    cause[i] = hit


@njit(cache=True, nogil=True)
def _scratch(obstacles):
    """Work arrays for `_reset_env`, allocated once per kernel call."""
    height, width = obstacles.shape[1], obstacles.shape[2]
    shuffle = np.empty(height * width, dtype=np.int64)
    seen = np.empty((height, width), dtype=np.bool_)
    queue = np.empty(height * width, dtype=np.int32)
    return shuffle, seen, queue


@njit(cache=True, nogil=True)
def _reset_kernel(ip, pair_cumulative, doors, mask, seed, episode, steps, agent, goal, others, obstacles,
                  t_agent, t_goal, t_others, t_obstacles):
    """Reset the envs where `mask`; returns the first env whose map could not be laid out, or -1."""
    shuffle, seen, queue = _scratch(obstacles)
    for i in range(seed.shape[0]):
        if mask[i] and not _reset_env(i, ip, pair_cumulative, doors, seed, episode, steps, agent, goal, others,
                                      obstacles, t_agent, t_goal, t_others, t_obstacles, shuffle, seen, queue):
            return i
    return -1


@njit(cache=True, nogil=True)
def _step_kernel(ip, fp, pair_cumulative, doors, actions, autoreset, seed, episode, steps, agent, goal, others,
                 obstacles, t_agent, t_goal, t_others, t_obstacles, reward, terminated, truncated, success,
                 cause):
    """Step every env; those in `autoreset` start their next episode instead (reward 0, not done).

    Returns -1, or the first env whose map could not be laid out, or -2 - i for an invalid action of env i
    (checked before anything changes)."""
    for i in range(seed.shape[0]):
        if not autoreset[i] and (actions[i] < 0 or actions[i] > 3):
            return -2 - i
    shuffle, seen, queue = _scratch(obstacles)
    for i in range(seed.shape[0]):
        if autoreset[i]:
            episode[i] += 1
            if not _reset_env(i, ip, pair_cumulative, doors, seed, episode, steps, agent, goal, others, obstacles,
                              t_agent, t_goal, t_others, t_obstacles, shuffle, seen, queue):
                return i
            reward[i] = 0.0
            terminated[i] = False
            truncated[i] = False
            success[i] = False
            cause[i] = CAUSE_NONE
        else:
            _step_env(i, ip, fp, actions[i], seed, episode, steps, agent, goal, others, obstacles,
                      reward, terminated, truncated, success, cause)
    return -1


@njit(cache=True, nogil=True)
def _observe_grid_kernel(mask, agent, goal, others, obstacles, out):
    """Write the (4, H, W) uint8 planes (obstacles, agents, goal, self) of the envs where `mask`."""
    for i in range(agent.shape[0]):
        if not mask[i]:
            continue
        out[i] = 0
        out[i, 0] = obstacles[i]
        for m in range(others.shape[1]):
            out[i, 1, others[i, m, 0], others[i, m, 1]] = 1
        out[i, 2, goal[i, 0], goal[i, 1]] = 1
        out[i, 3, agent[i, 0], agent[i, 1]] = 1


@njit(cache=True, nogil=True)
def _observe_egocentric_kernel(view, mask, agent, goal, others, obstacles, out):
    """Write the egocentric vectors: 3 view x view planes (obstacles or outside, agents, goal), then the
    goal's offset (d_row / (H-1), d_col / (W-1)), for the envs where `mask`."""
    height, width = obstacles.shape[1], obstacles.shape[2]
    half = view // 2
    plane = view * view
    for i in range(agent.shape[0]):
        if not mask[i]:
            continue
        out[i] = 0.0
        row0, col0 = agent[i, 0] - half, agent[i, 1] - half
        for dr in range(view):
            for dc in range(view):
                r, c = row0 + dr, col0 + dc
                if r < 0 or r >= height or c < 0 or c >= width or obstacles[i, r, c]:
                    out[i, dr * view + dc] = 1.0
        for m in range(others.shape[1]):
            dr, dc = others[i, m, 0] - row0, others[i, m, 1] - col0
            if 0 <= dr < view and 0 <= dc < view:
                out[i, plane + dr * view + dc] = 1.0
        dr, dc = goal[i, 0] - row0, goal[i, 1] - col0
        if 0 <= dr < view and 0 <= dc < view:
            out[i, 2 * plane + dr * view + dc] = 1.0
        out[i, 3 * plane] = (goal[i, 0] - agent[i, 0]) / max(height - 1, 1)
        out[i, 3 * plane + 1] = (goal[i, 1] - agent[i, 1]) / max(width - 1, 1)


# ---------------------------------------------------------------------------------------------------
# Python API: pure functions, and in-place variants for callers that own their buffers.
# ---------------------------------------------------------------------------------------------------


def observation_shape(config: GridNavConfig) -> tuple[int, ...]:
    """Shape of one environment's observation in the config's `obs_mode`."""
    if config.obs_mode == "grid":
        return (len(GRID_CHANNELS), config.height, config.width)
    return (len(EGO_CHANNELS) * config.view_size**2 + 2,)


def observation_dtype(config: GridNavConfig) -> np.dtype:
    return np.dtype(np.uint8 if config.obs_mode == "grid" else np.float32)


def episode_bytes(config: GridNavConfig) -> int:
    """Bytes one env of a batch holds: its state (the obstacle map, the movers), its observation, its step
    results, and the expert planner's distance field; for memory estimates of batches (`rilnav.memory`)."""
    obs = int(np.prod(observation_shape(config))) * observation_dtype(config).itemsize
    cells = config.height * config.width
    return obs + 5 * cells + 8 * config.n_agents + 64


def _raise_map_failure(state: EnvState, failed: int) -> None:
    if failed >= 0:
        c = state.config
        raise ValueError(  # a world that cannot make maps is a bad config value
            f"no map with a reachable goal found in {MAX_MAP_ATTEMPTS} attempts for seed {state.seed[failed]}, "
            f"episode {state.episode[failed]} ({c.height}x{c.width}, n_obstacles={c.n_obstacles}, "
            f"min_goal_distance={c.min_goal_distance}): lower n_obstacles or min_goal_distance"
        )


def reset(world: GridNavConfig | EnvParams, seeds: np.ndarray | list[int],
          episodes: np.ndarray | list[int] | None = None) -> EnvState:
    """A new batch in `world`: env i lays out episode `episodes[i]` (default 0) of seed `seeds[i]`."""
    params = _as_params(world)
    seed = as_seeds(seeds)
    state = _empty_state(params, seed.shape[0])
    state.seed[:] = seed
    if episodes is not None:
        state.episode[:] = episodes
    reset_inplace(state, np.ones(seed.shape[0], dtype=np.bool_))
    return state


def reset_inplace(state: EnvState, mask: np.ndarray) -> None:
    """Lay out the current episode (`state.episode`) of the envs where `mask`, in place."""
    params = state.params
    failed = _reset_kernel(params.iparams, params.pair_cumulative, params.doors, mask, *state.arrays(),
                           *params.template)
    _raise_map_failure(state, failed)


@dataclass(frozen=True)
class StepResult:
    """Per-env outcome of one batched step."""

    reward: np.ndarray
    """(B,) float64: the sum of the configured reward terms."""
    terminated: np.ndarray
    """(B,) bool: reached the goal, or collided with `collision_ends_episode`."""
    truncated: np.ndarray
    """(B,) bool: hit `max_steps` without terminating."""
    success: np.ndarray
    """(B,) bool: reached the goal on this step."""
    collision_cause: np.ndarray
    """(B,) int8: index into `COLLISION_CAUSES` (0 = no collision)."""

    @property
    def collision(self) -> np.ndarray:
        return self.collision_cause != CAUSE_NONE

    def info(self, state: EnvState) -> dict[str, np.ndarray]:
        """The step's `info` arrays: success, collision, collision_cause, steps."""
        return {
            "success": self.success,
            "collision": self.collision,
            "collision_cause": self.collision_cause,
            "steps": state.steps.copy(),
        }


def _check_actions(actions: np.ndarray, batch: int) -> np.ndarray:
    """Shape and dtype checks; the kernel checks the values (0..3) before it changes anything."""
    values = np.asarray(actions)
    if values.shape != (batch,):
        raise ValueError(f"actions must have shape ({batch},), got {values.shape}")
    if values.dtype != np.int64:
        if not np.issubdtype(values.dtype, np.integer):
            raise ValueError(f"actions must be integers 0..3 ({', '.join(ACTIONS)}), got dtype {values.dtype}")
        values = values.astype(np.int64)
    return values


def step_inplace(state: EnvState, actions: np.ndarray, autoreset: np.ndarray | None = None) -> StepResult:
    """Advance `state` in place; envs in `autoreset` start their next episode instead of stepping."""
    batch = state.batch_size
    actions = _check_actions(actions, batch)
    if autoreset is None:
        autoreset = np.zeros(batch, dtype=np.bool_)
    result = StepResult(
        reward=np.empty(batch, dtype=np.float64),
        terminated=np.empty(batch, dtype=np.bool_),
        truncated=np.empty(batch, dtype=np.bool_),
        success=np.empty(batch, dtype=np.bool_),
        collision_cause=np.empty(batch, dtype=np.int8),
    )
    params = state.params
    failed = _step_kernel(params.iparams, params.fparams, params.pair_cumulative, params.doors, actions, autoreset,
                          *state.arrays(), *params.template, result.reward, result.terminated, result.truncated,
                          result.success, result.collision_cause)
    if failed <= -2:
        bad = -2 - failed
        raise ValueError(f"action {actions[bad]} of env {bad} is invalid: allowed 0..3 ({', '.join(ACTIONS)})")
    _raise_map_failure(state, failed)
    return result


def step(state: EnvState, actions: np.ndarray, autoreset: np.ndarray | None = None
         ) -> tuple[EnvState, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Pure step: `(new_state, reward, terminated, truncated, info)`; `state` is left unchanged.

    Envs in `autoreset` (bool (B,)) start their next episode instead of stepping (reward 0, not done).
    """
    new_state = state.copy()
    result = step_inplace(new_state, actions, autoreset)
    return new_state, result.reward, result.terminated, result.truncated, result.info(new_state)


def observe_into(state: EnvState, out: np.ndarray, mask: np.ndarray | None = None) -> None:
    """Write the observations of the envs where `mask` (default all) into `out` (B, *observation_shape)."""
    if mask is None:
        mask = np.ones(state.batch_size, dtype=np.bool_)
    config = state.config
    if config.obs_mode == "grid":
        _observe_grid_kernel(mask, state.agent, state.goal, state.others, state.obstacles, out)
    else:
        _observe_egocentric_kernel(config.view_size, mask, state.agent, state.goal, state.others,
                                   state.obstacles, out)


def observe(state: EnvState) -> np.ndarray:
    """Pure observation of every env: (B, *observation_shape) in the config's `obs_mode`."""
    config = state.config
    out = np.empty((state.batch_size, *observation_shape(config)), dtype=observation_dtype(config))
    observe_into(state, out)
    return out
