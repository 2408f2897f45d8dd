"""The expert: a shortest-path planner on the static obstacles that re-plans around the moving agents.

Each step, for each env of a batch (a Numba kernel over the batched core state):
1. the static distance field (BFS from the goal around the obstacles) is computed once per map and cached;
2. the *risky* cells are those a moving agent occupies or could enter on its next move (a neighbour that is
   in the grid, not an obstacle and not the goal: moving agents never enter the goal);
3. each action's collision probability is computed exactly for one step under the movers' uniform random
   moves, treating the movers as independent (a target cell is hit when a mover ends its move there, or
   swaps with the agent; bumping an obstacle, or the wall with `wall_is_obstacle`, is certain collision;
   bumping the wall otherwise is how the agent waits);
4. a re-planned distance field is computed with the risky cells blocked (the goal never is);
5. the action chosen minimises (collision probability, re-planned distance, static distance, action index).
   So the agent takes the shortest path that no mover can touch next step; when the risky cells cut every
   path it stays safe and heads the static way (sidestepping or waiting); **fallback**, when every move is
   risky: the least likely collision, then the shortest way.

`ShortestPathPolicy` is the same kernel told to ignore the movers (the baseline planner in docs/expert.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rilnav.env.config import GridNavConfig
from rilnav.env.core import EnvState, observation_shape
from rilnav.env.reach import COL_DELTA, ROW_DELTA, distance_field

_FAR = 1 << 30


@njit(cache=True, nogil=True)
def _mover_valid_target(r, c, height, width, obstacles_i, goal_row, goal_col):
    return 0 <= r < height and 0 <= c < width and not obstacles_i[r, c] and not (r == goal_row and c == goal_col)


@njit(cache=True, nogil=True)
def _plan_kernel(avoid_movers, wall_is_obstacle, agent, goal, others, obstacles, static, out):
    """Choose each env's action into `out` (B,); `static` (B, H, W) holds the static distance fields."""
    batch, height, width = obstacles.shape
    k = others.shape[1]
    blocked = np.empty((height, width), dtype=np.bool_)
    replanned = np.empty((height, width), dtype=np.int32)
    for i in range(batch):
        row0, col0 = agent[i, 0], agent[i, 1]
        goal_row, goal_col = goal[i, 0], goal[i, 1]
        if avoid_movers and k > 0:
            blocked[:, :] = obstacles[i]
            for m in range(k):
                mr, mc = others[i, m, 0], others[i, m, 1]
                blocked[mr, mc] = True
                for d in range(4):
                    r, c = mr + ROW_DELTA[d], mc + COL_DELTA[d]
                    if _mover_valid_target(r, c, height, width, obstacles[i], goal_row, goal_col):
                        blocked[r, c] = True
            blocked[goal_row, goal_col] = False
            distance_field(blocked, goal_row, goal_col, replanned)
        best_action, best_risk, best_replanned, best_static = 0, 2.0, _FAR, _FAR
        for action in range(4):
            r, c = row0 + ROW_DELTA[action], col0 + COL_DELTA[action]
            risk = 0.0
            if not (0 <= r < height and 0 <= c < width):
                r, c = row0, col0
                if wall_is_obstacle:
                    risk = 1.0
            elif obstacles[i, r, c]:
                risk = 1.0
            if avoid_movers and risk < 1.0 and not (r == goal_row and c == goal_col):
                safe = 1.0
                for m in range(k):
                    mr, mc = others[i, m, 0], others[i, m, 1]
                    stays, hits = 0, 0
                    for d in range(4):
                        tr, tc = mr + ROW_DELTA[d], mc + COL_DELTA[d]
                        if not _mover_valid_target(tr, tc, height, width, obstacles[i], goal_row, goal_col):
                            stays += 1
                        elif tr == r and tc == c:
                            hits += 1  # the mover moves onto the agent's target cell
                        elif mr == r and mc == c and tr == row0 and tc == col0 and (r != row0 or c != col0):
                            hits += 1  # the agent and the mover swap cells
                    if mr == r and mc == c:
                        hits += stays  # the mover stays where the agent arrives
                    safe *= 1.0 - hits / 4.0
                risk = 1.0 - safe
            static_distance = static[i, r, c] if static[i, r, c] >= 0 else _FAR
            replanned_distance = static_distance
            if avoid_movers and k > 0:
                replanned_distance = replanned[r, c] if replanned[r, c] >= 0 else _FAR
            better = risk < best_risk or (risk == best_risk and (
                replanned_distance < best_replanned
                or (replanned_distance == best_replanned and static_distance < best_static)))
            if better:
                best_action, best_risk, best_replanned, best_static = action, risk, replanned_distance, static_distance
        out[i] = best_action


@njit(cache=True, nogil=True)
def _static_fields_kernel(mask, goal, obstacles, static):
    for i in range(goal.shape[0]):
        if mask[i]:
            distance_field(obstacles[i], goal[i, 0], goal[i, 1], static[i])


class ExpertPolicy:
    """The expert planner for a world (see the module docstring); deterministic given the state.

    `act_state(state)` plans on the batched core state; `act(observations)` does the same from `grid`
    observations, which hold the whole state (egocentric ones do not, so they are refused).
    """

    avoid_movers = True

    def __init__(self, config: GridNavConfig) -> None:
        self.config = config
        self._key: np.ndarray | None = None
        self._static: np.ndarray | None = None

    def _static_fields(self, state: EnvState) -> np.ndarray:
        """Static distance fields, computed once per (seed, episode) of each env slot."""
        key = np.stack([state.seed.astype(np.int64), state.episode])
        if self._static is None or self._static.shape != state.obstacles.shape:
            self._static = np.empty(state.obstacles.shape, dtype=np.int32)
            stale = np.ones(state.batch_size, dtype=np.bool_)
        else:
            stale = (key != self._key).any(axis=0)
        if stale.any():
            _static_fields_kernel(stale, state.goal, state.obstacles, self._static)
        self._key = key
        return self._static

    def act_state(self, state: EnvState) -> np.ndarray:
        actions = np.empty(state.batch_size, dtype=np.int64)
        _plan_kernel(self.avoid_movers, self.config.wall_is_obstacle, state.agent, state.goal, state.others,
                     state.obstacles, self._static_fields(state), actions)
        return actions

    def act(self, observations: np.ndarray) -> np.ndarray:
        agent, goal, others, obstacles = state_arrays_from_grid(observations, self.config)
        static = np.empty(obstacles.shape, dtype=np.int32)
        _static_fields_kernel(np.ones(len(goal), dtype=np.bool_), goal, obstacles, static)
        actions = np.empty(len(goal), dtype=np.int64)
        _plan_kernel(self.avoid_movers, self.config.wall_is_obstacle, agent, goal, others, obstacles, static,
                     actions)
        return actions


class ShortestPathPolicy(ExpertPolicy):
    """The plain shortest path on the static obstacles, blind to the moving agents (a baseline)."""

    avoid_movers = False


def state_arrays_from_grid(observations: np.ndarray, config: GridNavConfig
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(agent, goal, others, obstacles) arrays from a batch of `grid` observations."""
    if config.obs_mode != "grid":
        raise ValueError("the expert plans from 'grid' observations or from core states (act_state); "
                         f"obs_mode={config.obs_mode!r} observations do not show the whole map")
    observations = np.asarray(observations)
    expected = observation_shape(config)
    if observations.ndim != 4 or observations.shape[1:] != expected:
        raise ValueError(f"expected a batch of grid observations of shape (B, {', '.join(map(str, expected))}), "
                         f"got {observations.shape}")
    batch, _, height, width = observations.shape
    flat = observations.reshape(batch, 4, height * width)
    agent = np.stack(np.divmod(flat[:, 3].argmax(axis=1), width), axis=1).astype(np.int32)
    goal = np.stack(np.divmod(flat[:, 2].argmax(axis=1), width), axis=1).astype(np.int32)
    env_index, cells = np.nonzero(flat[:, 1])
    counts = np.bincount(env_index, minlength=batch)
    k = config.n_agents
    if (counts != k).any():
        raise ValueError(f"grid observations must show {k} moving agents each, got counts {sorted(set(counts))}")
    others = np.stack(np.divmod(cells.reshape(batch, k), width), axis=2).astype(np.int32)
    obstacles = observations[:, 0].astype(np.bool_)
    return agent, goal, others, np.ascontiguousarray(obstacles)

