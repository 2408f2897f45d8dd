"""The Dynamic-Obstacles expert on the native batched state (`rilnav.env.dynamic_obstacles`): the rules of
`rilnav.expert.minigrid_planner.expert_action`, as one Numba kernel over the batch.

For each env: the safe actions, in the tie-break order forward, left, right (turns always; forward only when the
front cell is empty or the goal now, because a collision is "forward while a wall or ball stands in front");
then, while several remain, those whose aimed-for (direction, x, y) state is nearest the goal by three distance
fields in turn (backward BFS over (direction, x, y)): walls only, then avoiding every cell a ball occupies or can
enter on its next move, then avoiding the balls where they are now. On the same state it chooses what
`minigrid_planner.expert_action` chooses on MiniGrid's env (tests/test_dynamic_obstacles.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rilnav.env.dynamic_obstacles import (DIR_DX, DIR_DY, EMPTY, FORWARD, GOAL, LEFT, RIGHT,
                                          DynamicObstaclesState)

UNREACHABLE = np.iinfo(np.int32).max
ORDER = np.array([FORWARD, LEFT, RIGHT], dtype=np.int64)
"""Candidate actions in tie-break order (move before turning)."""


@njit(cache=True, nogil=True)
def _distance_to_goal(blocked, gx, gy, dist, queue):
    """Fewest actions from each (dir, x, y) to the goal without entering a blocked cell, into `dist` (4, W, H)."""
    width, height = blocked.shape
    dist[:, :, :] = UNREACHABLE
    head, tail = 0, 0
    for d in range(4):
        dist[d, gx, gy] = 0
        queue[tail] = (d * width + gx) * height + gy
        tail += 1
    while head < tail:
        state = queue[head]
        head += 1
        d, rest = state // (width * height), state % (width * height)
        x, y = rest // height, rest % height
        step = dist[d, x, y] + 1
        for turn in (1, 3):  # a left turn from (d + 1) or a right turn from (d - 1) leads here
            pd = (d + turn) % 4
            if dist[pd, x, y] == UNREACHABLE:
                dist[pd, x, y] = step
                queue[tail] = (pd * width + x) * height + y
                tail += 1
        px, py = x - DIR_DX[d], y - DIR_DY[d]  # a forward step from (px, py) leads here
        if 0 <= px < width and 0 <= py < height and not blocked[px, py] and dist[d, px, py] == UNREACHABLE:
            dist[d, px, py] = step
            queue[tail] = (d * width + px) * height + py
            tail += 1


@njit(cache=True, nogil=True)
def _aimed(action, d, x, y):
    """The (dir, x, y) state `action` aims for."""
    if action == LEFT:
        return (d + 3) % 4, x, y
    if action == RIGHT:
        return (d + 1) % 4, x, y
    return d, x + DIR_DX[d], y + DIR_DY[d]


@njit(cache=True, nogil=True)
def _keep_nearest(candidates, count, d, x, y, dist):
    """Keep, in order, the candidates whose aimed-for state has the least distance in `dist`; returns how many."""
    best = UNREACHABLE
    for c in range(count):
        nd, nx, ny = _aimed(candidates[c], d, x, y)
        best = min(best, dist[nd, nx, ny])
    kept = 0
    for c in range(count):
        nd, nx, ny = _aimed(candidates[c], d, x, y)
        if dist[nd, nx, ny] == best:
            candidates[kept] = candidates[c]
            kept += 1
    return kept


@njit(cache=True, nogil=True)
def _plan_kernel(static, agent, direction, balls, cells, out):
    """One action per env into `out`; `static` (4, W, H) is the walls-only distance field (one per world)."""
    batch, size = agent.shape[0], cells.shape[1]
    k = balls.shape[1]
    walls = np.zeros((size, size), dtype=np.bool_)  # [x, y], as MiniGrid's planner indexes: the border
    blocked = np.empty((size, size), dtype=np.bool_)
    dist = np.empty((4, size, size), dtype=np.int32)
    queue = np.empty(4 * size * size, dtype=np.int64)
    candidates = np.empty(3, dtype=np.int64)
    walls[0, :], walls[size - 1, :], walls[:, 0], walls[:, size - 1] = True, True, True, True
    for i in range(batch):
        ax, ay, d = agent[i, 0], agent[i, 1], direction[i]
        gx, gy = size - 2, size - 2
        front = cells[i, ay + DIR_DY[d], ax + DIR_DX[d]]
        count = 0
        for a in ORDER:
            if a != FORWARD or front == EMPTY or front == GOAL:
                candidates[count] = a
                count += 1
        if count > 1:
            count = _keep_nearest(candidates, count, d, ax, ay, static)
        if count > 1:  # around every cell a ball occupies or may enter next step (never the goal or the agent)
            blocked[:, :] = walls
            for b in range(k):
                bx, by = balls[i, b, 0], balls[i, b, 1]
                blocked[bx, by] = True
                for dx in range(-1, 2):
                    for dy in range(-1, 2):
                        nx, ny = bx + dx, by + dy
                        if (0 <= nx < size and 0 <= ny < size and not walls[nx, ny]
                                and not (nx == gx and ny == gy) and not (nx == ax and ny == ay)):
                            blocked[nx, ny] = True
            _distance_to_goal(blocked, gx, gy, dist, queue)
            count = _keep_nearest(candidates, count, d, ax, ay, dist)
        if count > 1:  # around the balls where they are now
            blocked[:, :] = walls
            for b in range(k):
                blocked[balls[i, b, 0], balls[i, b, 1]] = True
            _distance_to_goal(blocked, gx, gy, dist, queue)
            count = _keep_nearest(candidates, count, d, ax, ay, dist)
        out[i] = candidates[0]


def static_field(size: int) -> np.ndarray:
    """The walls-only distance field of a size x size Dynamic-Obstacles room (the walls and goal never change)."""
    walls = np.zeros((size, size), dtype=np.bool_)
    walls[[0, -1], :] = True
    walls[:, [0, -1]] = True
    dist = np.empty((4, size, size), dtype=np.int32)
    _distance_to_goal(walls, size - 2, size - 2, dist, np.empty(4 * size * size, dtype=np.int64))
    return dist


class NativeDynamicObstaclesExpert:
    """The expert for a batch of native Dynamic-Obstacles envs (`act_state(state)`); stateless, deterministic."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._static = static_field(size)

    def act_state(self, state: DynamicObstaclesState) -> np.ndarray:
        """One action (0 left, 1 right, 2 forward) per env, as int64."""
        if state.config.size != self.size:
            raise ValueError(f"this expert plans {self.size}x{self.size} rooms, the state's are "
                             f"{state.config.size}x{state.config.size}")
        actions = np.empty(state.batch_size, dtype=np.int64)
        _plan_kernel(self._static, state.agent, state.direction, state.balls, state.cells, actions)
        return actions


__all__ = ["NativeDynamicObstaclesExpert", "static_field"]
