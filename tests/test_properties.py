"""Property tests of the environment core over drawn configs and seeds (docs/environment.md, "One step").

Every property is checked on random maps after reset and over random-action steps (with autoreset of the
environments whose episode ended). Hypothesis runs derandomized and without an example database, so the
file tests the same examples on every run.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rilnav.env import core
from rilnav.env.config import MAX_OBSTACLE_FRACTION, GridNavConfig
from rilnav.env.counter_rng import STREAM_MOVERS, draw_below
from rilnav.env.spaces import observation_space

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # 0 up, 1 down, 2 left, 3 right


def fixed(max_examples: int):
    return settings(max_examples=max_examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@st.composite
def configs(draw) -> GridNavConfig:
    height = draw(st.integers(2, 12))
    width = draw(st.integers(2, 12))
    cells = height * width
    n_agents = draw(st.integers(0, min(6, cells - 2)))
    most = min(int(MAX_OBSTACLE_FRACTION * cells), cells - 2 - n_agents)
    n_obstacles = draw(st.one_of(st.integers(0, most), st.just(most)))  # often as dense as allowed
    min_goal_distance = draw(st.integers(1, height + width - 2))
    rewards = st.floats(-5, 5, allow_nan=False, allow_infinity=False)
    return GridNavConfig(
        height=height,
        width=width,
        n_agents=n_agents,
        n_obstacles=n_obstacles,
        min_goal_distance=min_goal_distance,
        obs_mode=draw(st.sampled_from(["grid", "egocentric"])),
        view_size=draw(st.sampled_from([1, 3, 5, 7])),
        collision_ends_episode=draw(st.booleans()),
        wall_is_obstacle=draw(st.booleans()),
        max_steps=draw(st.integers(1, 40)),
        reward_goal=draw(st.one_of(st.just(1.0), rewards)),
        reward_collision=draw(st.one_of(st.just(-1.0), rewards)),
        reward_step=draw(st.one_of(st.just(-0.01), rewards)),
    )


seeds = st.integers(0, 2**64 - 1)


def seed_array(values) -> np.ndarray:
    return np.array(values, dtype=np.uint64)


# ---------------------------------------------------------------------------------------------------
# Helpers: an independent BFS, the expected observations, the state invariants
# ---------------------------------------------------------------------------------------------------


def bfs_reachable(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> bool:
    height, width = blocked.shape
    seen = {start}
    queue = deque([start])
    while queue:
        row, col = queue.popleft()
        if (row, col) == goal:
            return True
        for dr, dc in MOVES:
            nxt = (row + dr, col + dc)
            if 0 <= nxt[0] < height and 0 <= nxt[1] < width and not blocked[nxt] and nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return False


def expected_observation(cfg: GridNavConfig, state: core.EnvState, i: int) -> np.ndarray:
    height, width = cfg.height, cfg.width
    agent, goal = tuple(state.agent[i]), tuple(state.goal[i])
    if cfg.obs_mode == "grid":
        planes = np.zeros((4, height, width), dtype=np.uint8)
        planes[0] = state.obstacles[i]
        for row, col in state.others[i]:
            planes[1, row, col] = 1
        planes[2][goal] = 1
        planes[3][agent] = 1
        return planes
    view, half = cfg.view_size, cfg.view_size // 2
    window = np.zeros((3, view, view), dtype=np.float32)
    for dr in range(view):
        for dc in range(view):
            row, col = agent[0] - half + dr, agent[1] - half + dc
            inside = 0 <= row < height and 0 <= col < width
            window[0, dr, dc] = 1.0 if (not inside or state.obstacles[i, row, col]) else 0.0
            if inside:
                window[1, dr, dc] = float(any(row == r and col == c for r, c in state.others[i]))
                window[2, dr, dc] = float((row, col) == goal)
    offset = np.array([(goal[0] - agent[0]) / (height - 1), (goal[1] - agent[1]) / (width - 1)], dtype=np.float32)
    return np.concatenate([window.reshape(-1), offset])


def check_observations(cfg: GridNavConfig, state: core.EnvState) -> None:
    obs = core.observe(state)
    space = observation_space(cfg)
    assert obs.shape == (state.batch_size, *space.shape)
    for i in range(state.batch_size):
        assert space.contains(obs[i]), (cfg, obs[i])
        np.testing.assert_array_equal(obs[i], expected_observation(cfg, state, i))


def check_state(cfg: GridNavConfig, state: core.EnvState) -> None:
    height, width = cfg.height, cfg.width
    for i in range(state.batch_size):
        obstacles = state.obstacles[i]
        assert obstacles.shape == (height, width)
        agent, goal = tuple(int(v) for v in state.agent[i]), tuple(int(v) for v in state.goal[i])
        assert 0 <= agent[0] < height and 0 <= agent[1] < width, agent
        assert 0 <= goal[0] < height and 0 <= goal[1] < width, goal
        assert not obstacles[agent], "agent on an obstacle"
        assert not obstacles[goal], "goal on an obstacle"
        movers = [tuple(int(v) for v in m) for m in state.others[i]]
        assert len(movers) == cfg.n_agents
        for mover in movers:
            assert 0 <= mover[0] < height and 0 <= mover[1] < width, mover
            assert not obstacles[mover], "mover on an obstacle"
            assert mover != goal, "mover on the goal"
        assert len(set(movers)) == len(movers), f"movers share a cell: {movers}"
        assert 0 <= state.steps[i] <= cfg.max_steps


def check_fresh_map(cfg: GridNavConfig, state: core.EnvState, i: int) -> None:
    """What every freshly laid out random map satisfies."""
    obstacles = state.obstacles[i]
    start, goal = tuple(int(v) for v in state.agent[i]), tuple(int(v) for v in state.goal[i])
    assert start != goal
    assert abs(start[0] - goal[0]) + abs(start[1] - goal[1]) >= cfg.min_goal_distance
    assert int(obstacles.sum()) == cfg.n_obstacles
    assert bfs_reachable(obstacles, start, goal), "goal not reachable from the start"
    assert all(tuple(int(v) for v in m) != start for m in state.others[i]), "a mover starts on the agent"
    assert state.steps[i] == 0


def run(state: core.EnvState, actions: np.ndarray):
    """Step with autoreset of the envs whose episode ended: a list of (before, after, reward, terminated,
    truncated, info, autoreset, actions) per step."""
    history = []
    done = np.zeros(state.batch_size, dtype=bool)
    for t in range(actions.shape[0]):
        new_state, reward, terminated, truncated, info = core.step(state, actions[t], autoreset=done)
        history.append((state, new_state, reward, terminated, truncated, info, done, actions[t]))
        done = (terminated | truncated) & ~done
        state = new_state
    return history


# ---------------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------------


@fixed(500)
@given(cfg=configs(), seed_list=st.lists(seeds, min_size=1, max_size=4), episode=st.integers(0, 2**20))
def test_reset_lays_out_valid_maps(cfg, seed_list, episode):
    params = core.make_params(cfg)
    state = core.reset(params, seed_array(seed_list), np.full(len(seed_list), episode))
    assert np.array_equal(state.seed, seed_array(seed_list))
    assert (state.episode == episode).all()
    check_state(cfg, state)
    for i in range(state.batch_size):
        check_fresh_map(cfg, state, i)
    check_observations(cfg, state)


@fixed(300)
@given(cfg=configs(), seed_list=st.lists(seeds, min_size=1, max_size=3), action_seed=st.integers(0, 2**32))
def test_steps_keep_the_invariants_and_follow_the_reward_and_ending_rules(cfg, seed_list, action_seed):
    params = core.make_params(cfg)
    state = core.reset(params, seed_array(seed_list))
    batch = state.batch_size
    actions = np.random.default_rng(action_seed).integers(0, 4, size=(60, batch))
    for before, after, reward, terminated, truncated, info, autoreset, acts in run(state, actions):
        check_state(cfg, after)
        check_observations(cfg, after)
        for i in range(batch):
            if autoreset[i]:
                assert after.episode[i] == before.episode[i] + 1
                check_fresh_map(cfg, after, i)
                assert reward[i] == 0.0 and not terminated[i] and not truncated[i]
                continue
            success, collision = bool(info["success"][i]), bool(info["collision"][i])
            cause = int(info["collision_cause"][i])
            assert collision == (cause != 0) and 0 <= cause < len(core.COLLISION_CAUSES)
            assert not (success and collision)
            assert reward[i] == cfg.reward_step + cfg.reward_goal * success + cfg.reward_collision * collision
            assert bool(terminated[i]) == (success or (collision and cfg.collision_ends_episode))
            assert after.steps[i] == before.steps[i] + 1 and info["steps"][i] == after.steps[i]
            assert bool(truncated[i]) == (not terminated[i] and after.steps[i] == cfg.max_steps)
            assert after.episode[i] == before.episode[i]
            # The map is static within an episode.
            assert np.array_equal(after.obstacles[i], before.obstacles[i])
            assert np.array_equal(after.goal[i], before.goal[i])
            # The agent: back on its previous cell after a collision, otherwise one cell in the action's
            # direction, or in place when that cell is off the grid.
            previous = tuple(int(v) for v in before.agent[i])
            now = tuple(int(v) for v in after.agent[i])
            dr, dc = MOVES[int(acts[i])]
            target = (previous[0] + dr, previous[1] + dc)
            off_grid = not (0 <= target[0] < cfg.height and 0 <= target[1] < cfg.width)
            into_obstacle = not off_grid and bool(before.obstacles[i][target])
            moved_to = previous if off_grid or into_obstacle else target
            movers_before = [tuple(int(v) for v in m) for m in before.others[i]]
            movers_after = [tuple(int(v) for v in m) for m in after.others[i]]
            met_a_mover = moved_to in movers_after or any(
                moved_to != previous and old == moved_to and new == previous
                for old, new in zip(movers_before, movers_after))
            if into_obstacle:
                assert cause == core.COLLISION_CAUSES.index("obstacle")
            elif off_grid and cfg.wall_is_obstacle:
                assert cause == core.COLLISION_CAUSES.index("wall")
            else:
                # Sharing a cell with a mover after the moves, or swapping with one, is the only collision left.
                assert cause == (core.COLLISION_CAUSES.index("agent") if met_a_mover else 0)
            assert now == (previous if collision else moved_to)
            assert success == (now == tuple(int(v) for v in after.goal[i]))
            # Each mover stays, or takes one step in the direction its counter-based draw gives.
            for m in range(cfg.n_agents):
                direction = draw_below(before.seed[i], STREAM_MOVERS, int(before.episode[i]), int(before.steps[i]),
                                       m, 4)
                old = tuple(int(v) for v in before.others[i, m])
                new = tuple(int(v) for v in after.others[i, m])
                assert new in (old, (old[0] + MOVES[direction][0], old[1] + MOVES[direction][1]))


@fixed(100)
@given(cfg=configs(), seed=seeds, action_seed=st.integers(0, 2**32))
def test_the_same_seed_gives_the_same_trajectory(cfg, seed, action_seed):
    params = core.make_params(cfg)
    actions = np.random.default_rng(action_seed).integers(0, 4, size=(50, 1))
    first = core.reset(params, seed_array([seed]))
    second = core.reset(core.make_params(cfg), seed_array([seed]))
    assert_states_equal(first, second)
    kept = first.copy()
    a = run(first, actions)
    b = run(second, actions)
    assert_states_equal(first, kept)  # `step` is pure: its input state is left alone
    for (_, s1, r1, te1, tr1, i1, *_), (_, s2, r2, te2, tr2, i2, *_) in zip(a, b):
        assert_states_equal(s1, s2)
        assert np.array_equal(r1, r2) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        for key in i1:
            assert np.array_equal(i1[key], i2[key]), key
        assert np.array_equal(core.observe(s1), core.observe(s2))


@fixed(100)
@given(cfg=configs(), seed_list=st.lists(seeds, min_size=2, max_size=5), action_seed=st.integers(0, 2**32))
def test_env_i_of_a_batch_equals_a_batch_of_one_with_its_seed(cfg, seed_list, action_seed):
    params = core.make_params(cfg)
    batch = len(seed_list)
    actions = np.random.default_rng(action_seed).integers(0, 4, size=(50, batch))
    together = run(core.reset(params, seed_array(seed_list)), actions)
    for i, seed in enumerate(seed_list):
        alone = run(core.reset(params, seed_array([seed])), actions[:, i:i + 1])
        for (_, s_b, r_b, te_b, tr_b, info_b, *_), (_, s_1, r_1, te_1, tr_1, info_1, *_) in zip(together, alone):
            assert_states_equal(s_b.select(i), s_1)
            assert r_b[i] == r_1[0] and te_b[i] == te_1[0] and tr_b[i] == tr_1[0]
            for key in info_b:
                assert info_b[key][i] == info_1[key][0], key
            assert np.array_equal(core.observe(s_b)[i], core.observe(s_1)[0])


def assert_states_equal(a: core.EnvState, b: core.EnvState) -> None:
    for name in ("seed", "episode", "steps", "agent", "goal", "others", "obstacles"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
