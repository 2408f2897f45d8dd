"""The native Dynamic-Obstacles world (rilnav.env.dynamic_obstacles) against MiniGrid's own env.

Alignment (as EnvPool's minigrid_align_test): the native state is put into MiniGrid's `DynamicObstaclesEnv`, both
are stepped with the same action, and MiniGrid is made to draw the ball moves the native step drew (its
`np_random` is replaced, for that step, by a stand-in that answers MiniGrid's own `integers(low, high)` calls with
the native destinations and checks that MiniGrid asks for the same 3x3 box); everything MiniGrid then computes
itself (rejections, not_clear, the agent's move, rewards, termination, truncation, the image) must equal the
native step's. Distributions (ball moves, initial maps) are compared by chi-square tests on fixed seeds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("minigrid")

import gymnasium  # noqa: E402
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX  # noqa: E402
from minigrid.core.grid import Grid  # noqa: E402
from minigrid.core.world_object import Ball, Goal  # noqa: E402
from minigrid.envs import DynamicObstaclesEnv  # noqa: E402
from scipy.stats import chi2_contingency  # noqa: E402

from rilnav.env import dynamic_obstacles as core  # noqa: E402
from rilnav.env.dynamic_obstacles_config import (  # noqa: E402
    REGISTERED,
    DynamicObstaclesConfig,
    env_id_config,
    minigrid_id,
    native_id,
)
from rilnav.expert.dynamic_obstacles_planner import NativeDynamicObstaclesExpert  # noqa: E402
from rilnav.expert.minigrid_planner import expert_action  # noqa: E402
from rilnav.worlds import WorldError, from_dict, make  # noqa: E402
from rilnav.worlds.dynamic_obstacles import DynamicObstaclesWorld, native_dynamic_obstacles  # noqa: E402
from rilnav.worlds.minigrid import scaled_flat  # noqa: E402

LEFT, RIGHT, FORWARD = 0, 1, 2


# ---------------------------------------------------------------------------------------------------
# Putting a native state into MiniGrid's env, and making MiniGrid draw the native ball moves
# ---------------------------------------------------------------------------------------------------


def minigrid_env(config: DynamicObstaclesConfig) -> DynamicObstaclesEnv:
    env = DynamicObstaclesEnv(**config.minigrid_kwargs())
    env.reset(seed=0)
    return env


def put_state(env: DynamicObstaclesEnv, state: core.DynamicObstaclesState, i: int = 0) -> None:
    """Env i of a native batch as MiniGrid's state: its grid (walls, goal, balls in order), agent, step count."""
    size = env.width
    env.grid = Grid(size, size)
    env.grid.wall_rect(0, 0, size, size)
    env.grid.set(size - 2, size - 2, Goal())
    env.obstacles = []
    for x, y in state.balls[i]:
        ball = Ball()
        env.put_obj(ball, int(x), int(y))
        env.obstacles.append(ball)
    env.agent_pos = (int(state.agent[i, 0]), int(state.agent[i, 1]))
    env.agent_dir = int(state.direction[i])
    env.step_count = int(state.steps[i])


class ForcedDraws:
    """A stand-in for MiniGrid's `np_random` during one step: answers each `integers(low, high)` call with the next
    planned value after checking (low, high); problems are recorded (MiniGrid's step swallows exceptions)."""

    def __init__(self, planned: list[tuple[int, int, int]]) -> None:
        self.planned, self.problems = list(planned), []

    def integers(self, low, high):
        if not self.planned:
            self.problems.append(f"an unplanned draw integers({low}, {high})")
            raise RuntimeError("unplanned draw")
        want_low, want_high, value = self.planned.pop(0)
        if (int(low), int(high)) != (want_low, want_high):
            self.problems.append(f"integers({low}, {high}) asked, ({want_low}, {want_high}) expected")
        return value


def planned_draws(old: np.ndarray, new: np.ndarray, size: int) -> list[tuple[int, int, int]]:
    """MiniGrid's (low, high, value) draws that move each ball from `old` to `new`: one (x, y) pair if it moved;
    101 draws of its own (occupied) cell if it stayed, so that MiniGrid's place_obj gives up as the native did."""
    draws = []
    for (ox, oy), (nx, ny) in zip(old.tolist(), new.tolist(), strict=True):
        low_x, low_y = max(ox - 1, 0), max(oy - 1, 0)
        box_x, box_y = (low_x, min(low_x + 3, size)), (low_y, min(low_y + 3, size))
        tries = [(nx, ny)] if (nx, ny) != (ox, oy) else [(ox, oy)] * core.DRAWS
        for x, y in tries:
            draws += [(*box_x, x), (*box_y, y)]
    return draws


def minigrid_step(env: DynamicObstaclesEnv, action: int, old_balls: np.ndarray, new_balls: np.ndarray):
    """MiniGrid's step with the native ball moves forced; its (obs, reward, terminated, truncated)."""
    real, forced = env.np_random, ForcedDraws(planned_draws(old_balls, new_balls, env.width))
    env.np_random = forced
    try:
        obs, reward, terminated, truncated, _ = env.step(action)
    finally:
        env.np_random = real
    assert forced.problems == [] and forced.planned == [], forced.problems or f"{len(forced.planned)} draws unused"
    return obs, reward, terminated, truncated


def minigrid_balls(env: DynamicObstaclesEnv) -> list[list[int]]:
    return [[int(v) for v in ball.cur_pos] for ball in env.obstacles]


def image_of(env: DynamicObstaclesEnv) -> np.ndarray:
    return scaled_flat(env.gen_obs()["image"])


# ---------------------------------------------------------------------------------------------------
# Alignment
# ---------------------------------------------------------------------------------------------------


def align(config: DynamicObstaclesConfig, steps: int, seed: int, planner_share: float = 0.3,
          compare_planners_every: int = 1) -> dict[str, int]:
    """Step the native env and MiniGrid's in lockstep for `steps` steps (episodes reset natively and put into
    MiniGrid); assert equal observations, rewards, flags, positions and planner actions. Returns event counts."""
    rng = np.random.default_rng(seed)
    env, planner = minigrid_env(config), NativeDynamicObstaclesExpert(config.size)
    episode, events = 0, dict.fromkeys(("goal", "collision", "truncated", "goal_on_the_last_step",
                                        "moved_into_freed_cell", "high_action", "steps"), 0)
    state = core.reset(config, [seed])
    put_state(env, state)
    assert_same(core.observe(state)[0], image_of(env))
    for t in range(steps):
        planned = int(planner.act_state(state)[0])
        if t % compare_planners_every == 0:
            assert planned == expert_action(env), f"planners differ at step {t}"
        action = planned if rng.random() < planner_share else int(rng.choice(7, p=[.2, .2, .45, .05, .04, .03, .03]))
        old_balls, old_agent = state.balls[0].copy(), state.agent[0].copy()
        result = core.step_inplace(state, np.array([action]))
        obs, reward, terminated, truncated = minigrid_step(env, action, old_balls, state.balls[0])
        assert_same(core.observe(state)[0], scaled_flat(obs["image"]))
        assert (float(reward), bool(terminated), bool(truncated)) == (
            result.reward[0], result.terminated[0], result.truncated[0]), f"step {t}, action {action}"
        assert [int(v) for v in env.agent_pos] == state.agent[0].tolist() and env.agent_dir == state.direction[0]
        assert minigrid_balls(env) == state.balls[0].tolist() and env.step_count == state.steps[0]
        assert result.success[0] == (terminated and reward > 0) and result.collision[0] == (terminated and reward < 0)
        events["steps"] += 1
        events["goal"] += int(result.success[0])
        events["collision"] += int(result.collision[0])
        events["truncated"] += int(truncated)
        events["goal_on_the_last_step"] += int(truncated and result.success[0])
        events["high_action"] += int(action >= 3)
        events["moved_into_freed_cell"] += int(result.collision[0] and (state.agent[0] != old_agent).any())
        if terminated or truncated:
            episode += 1
            state = core.reset(config, [seed], episodes=[episode])
            put_state(env, state)
            assert_same(core.observe(state)[0], image_of(env))
    return events


def assert_same(native: np.ndarray, minigrid: np.ndarray) -> None:
    """Bit-equal observations (np.array_equal first: the full assertion only builds its message on failure)."""
    assert native.dtype == minigrid.dtype == np.float32
    if not np.array_equal(native, minigrid):
        np.testing.assert_array_equal(native, minigrid)


@pytest.mark.parametrize(("name", "steps", "planner_share"),
                         [("5x5", 5000, 0.3), ("6x6", 5000, 0.3), ("8x8", 5000, 0.4), ("16x16", 4000, 0.7)])
def test_native_steps_as_minigrid_does(name, steps, planner_share):
    events = align(DynamicObstaclesConfig(**REGISTERED[name]), steps, seed=len(name) * 100 + steps,
                   planner_share=planner_share)
    assert events["goal"] > 10 and events["collision"] > 10 and events["high_action"] > 50, events
    assert events["moved_into_freed_cell"] > 0, events  # forward at a ball that moved away: moved, and collided


@pytest.mark.parametrize("name", ["Random-5x5", "Random-6x6"])
def test_random_start_ids_step_as_minigrid_does(name):
    events = align(DynamicObstaclesConfig(**REGISTERED[name]), 1500, seed=7)
    assert events["goal"] > 5 and events["collision"] > 5, events


def test_truncation_and_the_last_steps_reward_as_minigrid():
    events = align(DynamicObstaclesConfig(size=5, n_obstacles=2, max_steps=6), 1500, seed=3, planner_share=0.85)
    assert events["truncated"] > 20 and events["goal"] > 20 and events["goal_on_the_last_step"] > 5, events
    events = align(DynamicObstaclesConfig(size=6, n_obstacles=3, agent_start_pos=(2, 3), agent_start_dir=3,
                                          max_steps=40), 800, seed=4)
    assert events["collision"] > 5, events


def test_registered_configs_are_minigrids():
    for name, kwargs in REGISTERED.items():
        env = gymnasium.make(minigrid_id(name)).unwrapped
        config = env_id_config(native_id(name))
        assert config == env_id_config(minigrid_id(name)) == DynamicObstaclesConfig(**kwargs)
        assert (config.size, config.balls, config.step_limit) == (env.width, env.n_obstacles, env.max_steps)
        assert config.agent_start_pos == env.agent_start_pos and env.see_through_walls
        assert config.registered == name and env.agent_view_size == 7 and env.action_space.n == 3
    assert DynamicObstaclesConfig(size=8, n_obstacles=9).balls == DynamicObstaclesEnv(size=8, n_obstacles=9).n_obstacles
    expected = [[OBJECT_TO_IDX[kind], COLOR_TO_IDX[colour], 0]
                for kind, colour in (("empty", "red"), ("wall", "grey"), ("goal", "green"), ("ball", "blue"))]
    expected[0][1] = 0  # an empty cell encodes colour 0
    np.testing.assert_array_equal(core.ENCODING, expected)


def test_a_high_action_turns_left_and_a_negative_one_is_refused():
    config = DynamicObstaclesConfig(size=5, n_obstacles=0)
    state = core.reset(config, [0])
    core.step_inplace(state, np.array([6]))
    assert state.direction[0] == 3  # east, turned left: north
    with pytest.raises(ValueError, match="action -1 of env 0 is invalid"):
        core.step_inplace(state, np.array([-1]))
    with pytest.raises(ValueError, match="must have shape"):
        core.step_inplace(state, np.array([0, 1]))


def boxed_in_state() -> core.DynamicObstaclesState:
    """5x5 with 3 balls: ball 0 in the bottom-left inner corner (1, 3) with every cell of its box taken (walls,
    balls 1 and 2, the agent at (2, 3)): it has nowhere to go."""
    state = core.empty_state(DynamicObstaclesConfig(size=5, n_obstacles=3), 1)
    state.agent[0], state.direction[0] = (2, 3), 2  # facing ball 0
    state.balls[0] = [(1, 3), (1, 2), (2, 2)]
    core.rebuild_cells(state)
    return state


def test_a_boxed_in_ball_stays_as_in_minigrid():
    state = boxed_in_state()
    env = minigrid_env(state.config)
    put_state(env, state)
    before = state.balls[0].copy()
    result = core.step_inplace(state, np.array([FORWARD]))
    assert state.balls[0, 0].tolist() == [1, 3] and (state.balls[0, 1:] != before[1:]).any()
    obs, reward, terminated, _ = minigrid_step(env, FORWARD, before, state.balls[0])  # 101 rejected draws
    assert minigrid_balls(env) == state.balls[0].tolist() and reward == result.reward[0] == -1 and terminated
    assert_same(core.observe(state)[0], scaled_flat(obs["image"]))
    for seed in range(20):  # and MiniGrid's own draws never move it either
        put_state(env, boxed_in_state())
        env.np_random = np.random.default_rng(seed)
        env.step(LEFT)
        assert minigrid_balls(env)[0] == [1, 3]


# ---------------------------------------------------------------------------------------------------
# Distributions: the ball moves and the initial maps, native against MiniGrid's own draws
# ---------------------------------------------------------------------------------------------------


def same_distribution(native: list, minigrid: list, threshold: float = 1e-3) -> float:
    """A chi-square test of homogeneity on the categories seen (those expected fewer than 5 times pooled);
    asserts its p-value is above `threshold` and returns it."""
    keys = sorted(set(native) | set(minigrid))
    table = np.array([[native.count(k) for k in keys], [minigrid.count(k) for k in keys]], dtype=np.float64)
    expected = table.sum(axis=0) * min(table.sum(axis=1)) / table.sum()
    small = expected < 5
    if small.any():
        table = np.column_stack([table[:, ~small], table[:, small].sum(axis=1)])
    if table.shape[1] < 2:
        assert keys == sorted(set(minigrid)), (keys, set(minigrid))
        return 1.0
    p = chi2_contingency(table)[1]
    assert p > threshold, f"p = {p:.2g}: native {table[0].tolist()} vs MiniGrid {table[1].tolist()}"
    return p


def crowded_state() -> core.DynamicObstaclesState:
    """8x8, 4 balls that get in each other's way: ball 0 beside the agent, ball 1 beside ball 0, ball 2 in a
    corner, ball 3 beside the goal."""
    state = core.empty_state(DynamicObstaclesConfig(), 1)
    state.agent[0], state.direction[0] = (2, 2), 0
    state.balls[0] = [(3, 2), (4, 3), (1, 6), (6, 5)]
    core.rebuild_cells(state)
    return state


def test_ball_moves_are_drawn_as_minigrid_draws_them():
    draws = 3000
    start = crowded_state()
    batch = core.DynamicObstaclesState(start.params, np.arange(draws, dtype=np.uint64),
                                       *(np.repeat(a, draws, axis=0) for a in start.kernel_arrays()[1:]))
    core.step_inplace(batch, np.full(draws, LEFT))
    native = [tuple(map(tuple, balls)) for balls in batch.balls.tolist()]
    env, minigrid = minigrid_env(start.config), []
    for seed in range(draws):
        put_state(env, start)
        env.np_random = np.random.default_rng(10_000 + seed)
        env.step(LEFT)
        minigrid.append(tuple(map(tuple, minigrid_balls(env))))
    same_distribution([b[:2] for b in native], [b[:2] for b in minigrid])  # balls 0 and 1 jointly
    for ball in (2, 3):
        same_distribution([b[ball] for b in native], [b[ball] for b in minigrid])
    assert all(b[0] != (2, 2) and b[3] != (6, 6) for b in native)  # never onto the agent or the goal


def test_a_ball_with_one_free_cell_takes_it_as_in_minigrid():
    state = boxed_in_state()
    state.balls[0, 2] = (3, 1)  # frees (2, 2): ball 0's only free cell
    core.rebuild_cells(state)
    draws = 500
    batch = core.DynamicObstaclesState(state.params, np.arange(draws, dtype=np.uint64),
                                       *(np.repeat(a, draws, axis=0) for a in state.kernel_arrays()[1:]))
    core.step_inplace(batch, np.full(draws, LEFT))
    assert (batch.balls[:, 0] == (2, 2)).all()  # 101 draws miss it with probability (8/9)**101 = 7e-6


def initial_maps(config: DynamicObstaclesConfig, maps: int) -> tuple[list, list]:
    """(agent cell, direction, ball cells) of `maps` native and `maps` MiniGrid resets."""
    state = core.reset(config, np.arange(maps))
    native = [(tuple(a), int(d), tuple(map(tuple, b)))
              for a, d, b in zip(state.agent.tolist(), state.direction.tolist(), state.balls.tolist(), strict=True)]
    env, minigrid = DynamicObstaclesEnv(**config.minigrid_kwargs()), []
    for seed in range(maps):
        env.reset(seed=seed)
        agent = tuple(int(v) for v in env.agent_pos)
        minigrid.append((agent, int(env.agent_dir), tuple(map(tuple, minigrid_balls(env)))))
    return native, minigrid


@pytest.mark.parametrize(("name", "maps"), [("8x8", 3000), ("Random-5x5", 3000)])
def test_initial_maps_are_drawn_as_minigrid_draws_them(name, maps):
    config = DynamicObstaclesConfig(**REGISTERED[name])
    native, minigrid = initial_maps(config, maps)
    for part in (0, 1):  # the agent's cell and direction (fixed, or uniform with a random start)
        same_distribution([m[part] for m in native], [m[part] for m in minigrid])
    for ball in (0, config.balls - 1):  # the first and the last ball placed
        same_distribution([m[2][ball] for m in native], [m[2][ball] for m in minigrid])
    occupied = [cell for m in native for cell in (m[0], *m[2])]
    assert all(len({m[0], *m[2]}) == 1 + config.balls for m in native) and config.goal not in occupied


# ---------------------------------------------------------------------------------------------------
# The world: batches, vector envs, snapshots, branches, descriptions, errors
# ---------------------------------------------------------------------------------------------------


def play_vector(envs, seeds, actions: np.ndarray) -> list[tuple]:
    """Every step's (obs, reward, terminated, truncated, success, collision) of a vector env reset with `seeds`."""
    obs, _ = envs.reset(seed=seeds)
    out = [(obs,)]
    for row in actions:
        obs, reward, terminated, truncated, info = envs.step(row)
        assert info["success"].dtype == info["collision"].dtype == np.bool_
        out.append((obs, reward, terminated, truncated, info["success"], info["collision"]))
    return out


def test_a_batch_is_its_single_envs():
    world = native_dynamic_obstacles("rilnav/DynamicObstacles-6x6-v0")
    seeds = [11, 2**63 + 5, 0, 7, 123456789]
    actions = np.random.default_rng(0).choice(4, size=(400, len(seeds)), p=[.25, .25, .45, .05])
    batched = play_vector(world.vector_env(len(seeds)), seeds, actions)
    for i, seed in enumerate(seeds):
        single = play_vector(world.vector_env(1), [seed], actions[:, i:i + 1])
        for whole, alone in zip(batched, single, strict=True):
            for a, b in zip(whole, alone, strict=True):
                np.testing.assert_array_equal(a[i:i + 1], b)
    ends = sum(int(step[2].sum() + step[3].sum()) for step in batched[1:])
    assert ends > 50  # many autoresets happened along the way
    batch = world.episodes(np.array(seeds, dtype=np.uint64))  # an episode batch of the seeds: the same first maps
    np.testing.assert_array_equal(batch.observations(), batched[0][0])


def test_next_step_autoreset_and_the_episode_batch_keeps_finished_envs():
    world = native_dynamic_obstacles("MiniGrid-Dynamic-Obstacles-5x5-v0")
    envs = world.vector_env(1)
    envs.reset(seed=3)
    envs.step(np.array([RIGHT]))  # face south: the third forward at the latest meets the wall (or a ball sooner)
    for _ in range(3):
        obs, reward, terminated, truncated, info = envs.step(np.array([FORWARD]))
        if terminated[0]:
            break
    assert terminated[0] and (info["collision"][0] or info["success"][0])
    obs, reward, terminated, truncated, info = envs.step(np.array([FORWARD]))  # the reset step: its action ignored
    assert reward[0] == 0 and not terminated[0] and not truncated[0] and envs.state.episode[0] == 1
    assert envs.state.steps[0] == 0 and not info["success"][0] and not info["collision"][0]
    np.testing.assert_array_equal(obs, core.observe(core.reset(world.config, [3], episodes=[1])))
    batch = world.episodes(np.array([3, 4]))
    kept = batch.observations()[0].copy()
    batch.step(np.array([FORWARD, LEFT]), np.array([False, True]))
    np.testing.assert_array_equal(batch.observations()[0], kept)
    assert batch.state.steps.tolist() == [0, 1]


def test_snapshot_restore_and_branches_are_deterministic():
    world = native_dynamic_obstacles("rilnav/DynamicObstacles-8x8-v0")
    expert = world.expert()
    batch = world.episodes(world.seeds.test(6))
    for _ in range(3):
        batch.step(expert.act_state(batch.state), np.ones(6, dtype=np.bool_))
    saved_state, saved_obs = world.snapshot(batch), batch.observations().copy()
    outcomes = [batch.step(expert.act_state(batch.state), np.ones(6, dtype=np.bool_)) for _ in range(4)]
    after = batch.observations().copy()
    world.restore(batch, saved_state)
    np.testing.assert_array_equal(batch.observations(), saved_obs)
    again = [batch.step(expert.act_state(batch.state), np.ones(6, dtype=np.bool_)) for _ in range(4)]
    np.testing.assert_array_equal(batch.observations(), after)
    assert all((a.reward == b.reward).all() for a, b in zip(outcomes, again, strict=True))

    world.restore(batch, saved_state)
    saved = world.save_envs(batch, np.array([0, 1, 2, 3, 4, 5]))
    futures = []
    for reseed in ([0] * 6, [5] * 6, [5] * 6, [6] * 6):
        branch = world.branch(saved, np.array(reseed, dtype=np.uint64))
        np.testing.assert_array_equal(branch.observations(), saved_obs)
        for _ in range(6):
            branch.step(np.full(6, LEFT), np.ones(6, dtype=np.bool_))  # only the balls move
        futures.append(branch.state.balls.copy())
    own = batch
    for _ in range(6):
        own.step(np.full(6, LEFT), np.ones(6, dtype=np.bool_))
    np.testing.assert_array_equal(futures[0], own.state.balls)  # reseed 0: the episode's own future
    np.testing.assert_array_equal(futures[1], futures[2])  # equal reseeds, equal futures
    assert (futures[1] != futures[0]).any() and (futures[3] != futures[1]).any()
    with pytest.raises(ValueError, match="at least one saved env"):
        world.branch([], np.array([], dtype=np.uint64))


def test_vector_env_snapshot_restore():
    world = native_dynamic_obstacles("rilnav/DynamicObstacles-16x16-v0")
    envs = world.vector_env(4)
    envs.reset(seed=[1, 2, 3, 4])
    actions = np.random.default_rng(1).integers(0, 3, size=(30, 4))
    for row in actions[:10]:
        envs.step(row)
    snapshot = envs.snapshot()
    later = [envs.step(row) for row in actions[10:]]
    other = world.vector_env(4)
    other.reset(seed=[int(s) for s in snapshot["seed"]])
    other.restore(snapshot)
    for row, expected in zip(actions[10:], later, strict=True):
        got = other.step(row)
        for a, b in zip(got[:4], expected[:4], strict=True):
            np.testing.assert_array_equal(a, b)
    bad = dict(snapshot, balls=np.zeros_like(snapshot["balls"]))  # every ball in the corner wall
    with pytest.raises(ValueError, match="not on distinct cells inside the walls"):
        other.restore(bad)
    with pytest.raises(ValueError, match="has shape"):
        other.restore(dict(snapshot, steps=snapshot["steps"][:2]))


def test_descriptions_round_trip():
    worlds = [native_dynamic_obstacles(native_id(name)) for name in REGISTERED]
    worlds += [make("rilnav/DynamicObstacles-16x16-v0", max_steps=256),
               DynamicObstaclesWorld(DynamicObstaclesConfig(size=7, n_obstacles=2, agent_start_pos=(3, 2),
                                                            agent_start_dir=1, max_steps=50))]
    for world in worlds:
        data = json.loads(json.dumps(world.to_dict()))
        assert data["kind"] == "dynamic-obstacles"
        again = from_dict(data)
        assert isinstance(again, DynamicObstaclesWorld) and again == world and again.config == world.config
        assert again.describe() == world.describe() and again.max_steps == world.config.step_limit
    assert worlds[-2].max_steps == 256 and worlds[3].name == "rilnav/DynamicObstacles-Random-6x6-v0"
    assert native_dynamic_obstacles("MiniGrid-Dynamic-Obstacles-8x8-v0") == make("rilnav/DynamicObstacles-8x8-v0")
    assert make("rilnav/DynamicObstacles-8x8-v0").describe() == (
        "Dynamic-Obstacles 8x8 (native, MiniGrid's rules), 4 balls, start (1, 1) facing 0, 256 steps, "
        "flattened 7x7 image")
    frame = worlds[2].frame(worlds[2].episodes(np.array([0])), 0)
    assert frame.shape == (16 * 6, 16 * 6, 3) and frame.dtype == np.uint8


def test_the_minigrid_id_still_runs_on_minigrid():
    from rilnav.worlds.minigrid import MiniGridWorld

    world = make("MiniGrid-Dynamic-Obstacles-8x8-v0")
    assert isinstance(world, MiniGridWorld) and world.observation_space == make(
        "rilnav/DynamicObstacles-8x8-v0").observation_space


@pytest.mark.parametrize(("fields", "message"), [
    ({"size": 3}, "size=3 is out of range: allowed 4..256"),
    ({"size": "8"}, "size='8' is not an integer"),
    ({"n_obstacles": -1}, "n_obstacles=-1 is out of range"),
    ({"size": 4, "n_obstacles": 3}, "gives 3 balls, more than the 2 free cells"),
    ({"agent_start_pos": (0, 1)}, r"agent_start_pos=\(0, 1\) is not inside the walls"),
    ({"agent_start_pos": (6, 6)}, "is the goal's cell"),
    ({"agent_start_pos": "11"}, "must be two integers"),
    ({"agent_start_dir": 4}, "agent_start_dir=4 is out of range: allowed 0..3"),
    ({"max_steps": 0}, "max_steps=0 is out of range"),
])
def test_bad_configs_are_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        DynamicObstaclesConfig(**fields)


def test_bad_descriptions_and_ids_are_refused():
    with pytest.raises(WorldError, match="unknown Dynamic-Obstacles field.*colour"):
        from_dict({"kind": "dynamic-obstacles", "size": 8, "colour": "red"})
    with pytest.raises(WorldError, match="size=2 is out of range"):
        from_dict({"kind": "dynamic-obstacles", "size": 2})
    with pytest.raises(WorldError, match="is not a Dynamic-Obstacles id"):
        make("rilnav/DynamicObstacles-7x7-v0")
    with pytest.raises(WorldError, match="unknown Dynamic-Obstacles field.*see_through_walls"):
        make("rilnav/DynamicObstacles-8x8-v0", see_through_walls=False)
    with pytest.raises(ValueError, match="num_envs=0"):
        make("rilnav/DynamicObstacles-8x8-v0").vector_env(0)


# ---------------------------------------------------------------------------------------------------
# A policy acts the same in both: success rates agree within their 95% interval
# ---------------------------------------------------------------------------------------------------

FRONT = (3 * 7 + 5) * 3
"""Where the observation holds the type of the cell in front of the agent: view cell (vx, vy) = (3, 5)."""


class FrontPolicy:
    """Forward when the front cell is empty or the goal, else turn right: safe, wanders to the goal."""

    def act(self, observations: np.ndarray) -> np.ndarray:
        kind = np.rint(observations[:, FRONT] * 10)
        return np.where((kind == 1) | (kind == 8), FORWARD, RIGHT).astype(np.int64)


class BallBlindPolicy:
    """Forward unless a wall is in front, else turn right: runs into balls."""

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.where(np.rint(observations[:, FRONT] * 10) == 2, RIGHT, FORWARD).astype(np.int64)


def agree(native: float, minigrid: float, n: int) -> bool:
    """Two shares of n episodes each are within the 95% normal interval of their difference."""
    return abs(native - minigrid) <= 1.96 * np.sqrt((native * (1 - native) + minigrid * (1 - minigrid)) / n) + 1e-12


def test_policies_do_as_well_in_both_worlds():
    from rilnav.rollout import policy_choice, rollout

    maps = 300
    native_world = make("rilnav/DynamicObstacles-8x8-v0", max_steps=32)
    minigrid_world = make("MiniGrid-Dynamic-Obstacles-8x8-v0", max_steps=32)
    seeds = native_world.seeds.test(maps)
    assert native_world.max_steps == minigrid_world.max_steps == 32
    rates = {}
    for label, native_policy, minigrid_policy in (("expert", native_world.expert(), minigrid_world.expert()),
                                                  ("front", FrontPolicy(), FrontPolicy()),
                                                  ("ball-blind", BallBlindPolicy(), BallBlindPolicy())):
        native = rollout(native_world, seeds, policy_choice(native_policy)).summary()
        minigrid = rollout(minigrid_world, seeds, policy_choice(minigrid_policy)).summary()
        rates[label] = (native.success_rate, minigrid.success_rate, native.collision_rate, minigrid.collision_rate)
        assert agree(native.success_rate, minigrid.success_rate, maps), (label, rates[label])
        assert agree(native.collision_rate, minigrid.collision_rate, maps), (label, rates[label])
    print(rates)
    assert rates["expert"][0] > 0.95 and 0.2 < rates["front"][0] < 0.9 and rates["ball-blind"][2] > 0.2, rates


def test_numba_loads_when_the_world_is_first_stepped():
    import subprocess
    import sys

    code = ("import sys\nfrom rilnav.worlds import from_dict, make\n"
            "world = from_dict(make('rilnav/DynamicObstacles-8x8-v0').to_dict())\nworld.describe()\n"
            "print('numba' in sys.modules)\nworld.episodes([0])\nprint('numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "True"]


def test_vector_env_actions_any_integer_array_and_refuses_bad_ones():
    world = native_dynamic_obstacles("rilnav/DynamicObstacles-8x8-v0")
    envs = [world.vector_env(3) for _ in range(3)]
    for env in envs:
        env.reset(seed=5)
    outs = [envs[0].step(np.array([2, 1, 0])), envs[1].step([2, 1, 0]), envs[2].step(np.array([2, 1, 3], np.int32))]
    for out in outs[1:]:
        for a, b in zip(out[:4], outs[0][:4], strict=True):
            np.testing.assert_array_equal(a, b)  # action 3 acts as 0 (left), as in MiniGrid
    with pytest.raises(ValueError, match="action -2 of env 1 is invalid"):
        envs[0].step(np.array([0, -2, 0]))
    with pytest.raises(ValueError, match=r"must have shape \(3,\)"):
        envs[0].step(np.array([0, 1]))
    with pytest.raises(ValueError, match="must be integers"):
        envs[0].step(np.array([0.0, 1.0, 2.0]))
    with pytest.raises(RuntimeError, match="call reset"):
        world.vector_env(1).step(np.array([0]))
