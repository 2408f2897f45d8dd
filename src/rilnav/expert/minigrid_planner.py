"""An expert planner for MiniGrid's Dynamic-Obstacles envs: BFS over (x, y, direction) states towards the goal.

Collision semantics (minigrid 3.3 DynamicObstaclesEnv.step): 1. note whether the front cell holds a wall or ball
(the goal does not count); 2. move each ball in turn to a uniformly drawn empty cell of its 8-neighbourhood (not
its own cell, a wall, the goal, a ball or the agent's cell; it stays put if 100 draws fail); 3. apply the action.
Collision (reward -1, terminated) iff the action is forward and step 1 found a wall or ball, even if it has moved
away; a ball entering the front cell in step 2 only blocks the move. Balls never enter the agent's cell, so turns
are always safe and forward is safe iff the front cell is empty or the goal now: the planner never does otherwise.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from functools import lru_cache

import gymnasium
import numpy as np

LEFT, RIGHT, FORWARD = 0, 1, 2
ACTIONS = (FORWARD, LEFT, RIGHT)  # tie-break order: move before turning
DIR_DX = (1, 0, -1, 0)  # MiniGrid's DIR_TO_VEC: 0 east, 1 south, 2 west, 3 north
DIR_DY = (0, 1, 0, -1)
UNREACHABLE = np.iinfo(np.int32).max
# The 8-neighbourhood a ball may move into (place_obj in the 3x3 box around it, its own cell excluded).
BALL_MOVES = tuple((dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0))


def _static_map(env: gymnasium.Env) -> tuple[np.ndarray, tuple[int, int]]:
    """The cells no one can ever enter (walls and other solid non-ball objects) as a (W, H) mask, and the goal."""
    walls = np.zeros((env.width, env.height), dtype=bool)
    goal = None
    for x in range(env.width):
        for y in range(env.height):
            cell = env.grid.get(x, y)
            if cell is None or cell.type == "ball":
                continue
            if cell.type == "goal":
                goal = (x, y)
            elif not cell.can_overlap():
                walls[x, y] = True
    if goal is None:
        raise ValueError("the grid has no goal square")
    return walls, goal


def _ball_cells(env: gymnasium.Env) -> list[tuple[int, int]]:
    """Where the moving obstacles are now."""
    return [(int(ball.cur_pos[0]), int(ball.cur_pos[1])) for ball in env.obstacles]


def _ball_reach(env: gymnasium.Env, walls: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Cells a ball occupies now or could enter on its next move: where a forward step may be blocked."""
    reach = np.zeros_like(walls)
    agent = (int(env.agent_pos[0]), int(env.agent_pos[1]))
    for bx, by in _ball_cells(env):
        reach[bx, by] = True
        for dx, dy in BALL_MOVES:
            x, y = bx + dx, by + dy
            if 0 <= x < env.width and 0 <= y < env.height and not walls[x, y] and (x, y) not in (goal, agent):
                reach[x, y] = True
    return reach


def _distance_to_goal(blocked: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Fewest actions from each (dir, x, y) state to the goal, never stepping into a blocked cell (backward BFS)."""
    width, height = blocked.shape
    dist = np.full((4, width, height), UNREACHABLE, dtype=np.int32)
    queue: deque[tuple[int, int, int]] = deque()
    for d in range(4):
        dist[d, goal[0], goal[1]] = 0
        queue.append((d, goal[0], goal[1]))
    while queue:
        d, x, y = queue.popleft()
        step = dist[d, x, y] + 1
        predecessors = [((d + 1) % 4, x, y), ((d - 1) % 4, x, y)]  # a left / right turn leads here
        px, py = x - DIR_DX[d], y - DIR_DY[d]  # a forward step from (px, py) leads here
        if 0 <= px < width and 0 <= py < height and not blocked[px, py]:
            predecessors.append((d, px, py))
        for state in predecessors:
            if dist[state] == UNREACHABLE:
                dist[state] = step
                queue.append(state)
    return dist


@lru_cache(maxsize=64)
def _static_distance(walls_bytes: bytes, shape: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """The walls-only distance field, cached per map (the walls never change within an episode)."""
    return _distance_to_goal(np.frombuffer(walls_bytes, dtype=bool).reshape(shape), goal)


def _front(env: gymnasium.Env) -> tuple[int, int]:
    """The cell in front of the agent."""
    d = int(env.agent_dir)
    return int(env.agent_pos[0]) + DIR_DX[d], int(env.agent_pos[1]) + DIR_DY[d]


def is_safe(env: gymnasium.Env, action: int) -> bool:
    """Whether `action` cannot collide: turns always; forward iff the front cell is empty or the goal now."""
    if action != FORWARD:
        return True
    cell = env.unwrapped.grid.get(*_front(env.unwrapped))
    return cell is None or cell.type == "goal"


def _next_state(env: gymnasium.Env, action: int) -> tuple[int, int, int]:
    """The (dir, x, y) state `action` aims for (the forward step may still be blocked by a ball)."""
    d, x, y = int(env.agent_dir), int(env.agent_pos[0]), int(env.agent_pos[1])
    if action == LEFT:
        return (d - 1) % 4, x, y
    if action == RIGHT:
        return (d + 1) % 4, x, y
    fx, fy = _front(env)
    return d, fx, fy


def _best_actions(env: gymnasium.Env, actions: list[int], field: np.ndarray) -> list[int]:
    """The actions whose aimed-for state is closest to the goal in `field`, in their given order."""
    values = [int(field[_next_state(env, a)]) for a in actions]
    return [a for a, v in zip(actions, values, strict=True) if v == min(values)]


def expert_action(env: gymnasium.Env, risk_first: bool = False) -> int:
    """One safe action for one env, chosen lexicographically over three distance fields: walls only, then
    avoiding every cell a ball can reach next step, then around the balls where they are now (ties: forward,
    left, right). Balls only ever block a step, so the walls-only way is first (with safe waiting by turning);
    `risk_first` puts the ball-reach field first (longer episodes, see benchmarks/minigrid_expert.py)."""
    env = env.unwrapped
    walls, goal = _static_map(env)
    balls_now = walls.copy()
    for bx, by in _ball_cells(env):
        balls_now[bx, by] = True
    fields = [
        lambda: _static_distance(walls.tobytes(), walls.shape, goal),
        lambda: _distance_to_goal(walls | _ball_reach(env, walls, goal), goal),
        lambda: _distance_to_goal(balls_now, goal),
    ]
    if risk_first:
        fields = [fields[1], fields[2], fields[0]]
    candidates = [a for a in ACTIONS if is_safe(env, a)]
    for make_field in fields:  # computed lazily: only while several actions are still tied
        if len(candidates) == 1:
            break
        candidates = _best_actions(env, candidates, make_field())
    return candidates[0]


class DynamicObstaclesExpert:
    """The expert for a batch of MiniGrid Dynamic-Obstacles envs (see `expert_action`); stateless, deterministic."""

    def __init__(self, risk_first: bool = False) -> None:
        self.risk_first = risk_first

    def act_envs(self, envs: Sequence[gymnasium.Env]) -> np.ndarray:
        """One action (0 left, 1 right, 2 forward) per env, as int64."""
        return np.array([expert_action(env, self.risk_first) for env in envs], dtype=np.int64)


__all__ = ["DynamicObstaclesExpert", "expert_action", "is_safe"]
