"""The MiniGrid Dynamic-Obstacles expert: success on seeded episodes, no colliding action, waiting, determinism."""

import numpy as np
import pytest

pytest.importorskip("minigrid")

import gymnasium as gym  # noqa: E402

from rilnav.expert.minigrid_planner import DynamicObstaclesExpert, expert_action  # noqa: E402

ENV_ID = "MiniGrid-Dynamic-Obstacles-8x8-v0"
FORWARD = 2


def _front_is_clear(env: gym.Env) -> bool:
    """The env's own collision test, done independently of the planner: front cell empty or the goal."""
    u = env.unwrapped
    cell = u.grid.get(*u.front_pos)
    return cell is None or cell.type == "goal"


def _episode(env: gym.Env, seed: int) -> tuple[list[int], float, bool]:
    """Play one seeded episode with the expert; its actions, last reward and whether it reached the goal."""
    expert = DynamicObstaclesExpert()
    env.reset(seed=seed)
    actions, terminated, truncated, reward = [], False, False, 0.0
    while not (terminated or truncated):
        action = int(expert.act_envs([env])[0])
        assert action in (0, 1, 2)
        assert action != FORWARD or _front_is_clear(env), f"seed {seed}: forward into a wall or ball"
        _, reward, terminated, truncated, _ = env.step(action)
        assert reward != -1, f"seed {seed}: collision"
        actions.append(action)
    return actions, float(reward), bool(terminated and reward > 0)


def _env_with_ball_in_front(seed: int = 0) -> gym.Env:
    """An 8x8 env, reset with `seed`, with one ball moved to the cell right in front of the agent."""
    env = gym.make(ENV_ID)
    env.reset(seed=seed)
    u = env.unwrapped
    front = tuple(int(v) for v in u.front_pos)
    occupant = u.grid.get(*front)
    if occupant is None or occupant.type != "ball":
        ball = u.obstacles[0]
        u.grid.set(*ball.cur_pos, None)
        u.grid.set(*front, ball)
        ball.cur_pos = front
    return env


def test_the_expert_succeeds_on_seeded_8x8_episodes_without_a_colliding_action():
    env = gym.make(ENV_ID)
    successes = sum(_episode(env, seed)[2] for seed in range(50))
    assert successes / 50 >= 0.9


def test_the_expert_does_not_step_forward_into_a_ball():
    env = _env_with_ball_in_front()
    assert not _front_is_clear(env)
    assert expert_action(env) != FORWARD
    assert expert_action(env, risk_first=True) != FORWARD


def test_the_expert_does_not_step_forward_into_a_wall():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.unwrapped.agent_dir = 3  # at (1, 1) facing north: the outer wall
    assert expert_action(env) != FORWARD


def test_the_expert_steps_onto_the_goal_in_front():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    u = env.unwrapped
    u.agent_pos, u.agent_dir = (u.width - 3, u.height - 2), 0  # just west of the goal, facing it
    assert expert_action(env) == FORWARD
    _, reward, terminated, _, _ = env.step(FORWARD)
    assert terminated and reward > 0


def test_the_expert_is_deterministic_and_batched():
    env = gym.make(ENV_ID)
    assert _episode(env, 7)[0] == _episode(env, 7)[0]
    envs = [gym.make(ENV_ID) for _ in range(3)]
    for seed, e in enumerate(envs):
        e.reset(seed=seed)
    actions = DynamicObstaclesExpert().act_envs(envs)
    assert actions.dtype == np.int64 and actions.shape == (3,)
    assert actions.tolist() == [expert_action(e) for e in envs]
