"""The batched core's API: purity, reset/step/observe signatures, autoreset, map generation limits."""

import numpy as np
import pytest

from rilnav import GridNavConfig
from rilnav.env import core


def test_step_is_pure_and_returns_a_new_state():
    state = core.reset(GridNavConfig(), [1, 2, 3])
    before = state.copy()
    new_state, reward, terminated, truncated, info = core.step(state, np.array([0, 1, 3]))
    for old, kept in zip(state.arrays(), before.arrays(), strict=True):
        assert np.array_equal(old, kept)
    assert new_state is not state and (new_state.steps == 1).all()
    assert reward.shape == terminated.shape == truncated.shape == (3,)
    assert set(info) == {"success", "collision", "collision_cause", "steps"}


def test_reset_accepts_a_config_or_params_and_episode_numbers():
    config = GridNavConfig()
    by_config = core.reset(config, [5, 5], episodes=[0, 1])
    by_params = core.reset(core.make_params(config), [5, 5], episodes=[0, 1])
    assert np.array_equal(by_config.obstacles, by_params.obstacles)
    assert not np.array_equal(by_config.obstacles[0], by_config.obstacles[1])  # episodes differ


def test_autoreset_starts_the_next_episode_of_that_env_only():
    state = core.reset(GridNavConfig(), [9, 10])
    expected_next = core.reset(GridNavConfig(), [9], episodes=[1])
    new_state, reward, terminated, truncated, _ = core.step(state, np.array([0, 0]), np.array([True, False]))
    assert new_state.episode.tolist() == [1, 0] and new_state.steps.tolist() == [0, 1]
    assert np.array_equal(new_state.obstacles[0], expected_next.obstacles[0])
    assert reward[0] == 0 and not terminated[0] and not truncated[0]


def test_observe_matches_shapes_and_dtypes():
    state = core.reset(GridNavConfig(), [0, 1])
    assert core.observe(state).shape == (2, 4, 10, 10) and core.observe(state).dtype == np.uint8
    ego = core.reset(GridNavConfig(obs_mode="egocentric", view_size=3), [0])
    assert core.observe(ego).shape == (1, 29) and core.observe(ego).dtype == np.float32


def test_select_gives_a_batch_of_one():
    state = core.reset(GridNavConfig(), [4, 5, 6])
    one = state.select(1)
    assert one.batch_size == 1 and one.seed[0] == 5
    assert np.array_equal(one.obstacles[0], state.obstacles[1])


def test_farthest_goal_distance_puts_start_and_goal_in_opposite_corners():
    config = GridNavConfig(height=6, width=7, n_obstacles=5, min_goal_distance=11)
    state = core.reset(config, np.arange(50))
    corners = {(0, 0), (0, 6), (5, 0), (5, 6)}
    for agent, goal in zip(state.agent, state.goal, strict=True):
        assert tuple(agent) in corners and tuple(goal) in corners
        assert abs(agent - goal).sum() == 11


def test_large_grids_reset_quickly():
    state = core.reset(GridNavConfig(height=300, width=300, n_obstacles=20_000, n_agents=50), [0, 1])
    assert state.obstacles.sum(axis=(1, 2)).tolist() == [20_000, 20_000]


def test_an_impossible_world_raises_a_clear_error():
    # One row, start and goal at the two ends: any obstacle blocks every path.
    config = GridNavConfig(height=1, width=10, n_obstacles=4, n_agents=0, min_goal_distance=9)
    with pytest.raises(ValueError, match="no map with a reachable goal.*lower n_obstacles"):
        core.reset(config, [0])


def test_seeds_span_the_whole_uint64_range():
    state = core.reset(GridNavConfig(), [1, 2**63, 2**64 - 1])
    assert state.seed.tolist() == [1, 2**63, 2**64 - 1]


@pytest.mark.parametrize("seeds, message", [([], "non-empty"), ([-1], ">= 0"), ([1.5], "integers"),
                                            ([2**64], "< 2\\*\\*64"), (np.array([-3]), ">= 0"),
                                            (np.array([0.5]), "integers")])
def test_bad_seeds(seeds, message):
    with pytest.raises(ValueError, match=message):
        core.reset(GridNavConfig(), seeds)


def test_random_maps_are_uniform_enough_over_start_cells():
    state = core.reset(GridNavConfig(n_obstacles=0, n_agents=0), np.arange(20_000))
    counts = np.bincount(state.agent[:, 0] * 10 + state.agent[:, 1], minlength=100)
    assert counts.min() > 140 and counts.max() < 270  # 200 expected per cell


def test_an_invalid_action_anywhere_in_the_batch_changes_nothing():
    state = core.reset(GridNavConfig(), [0, 1, 2])
    before = state.copy()
    with pytest.raises(ValueError, match="action 9 of env 2"):
        core.step_inplace(state, np.array([0, 1, 9]))
    for now, then in zip(state.arrays(), before.arrays(), strict=True):
        assert np.array_equal(now, then)
