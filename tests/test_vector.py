"""GridNavVectorEnv: parity with the single env, autoreset modes, make_vec, batch independence."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from rilnav import GridNavConfig
from rilnav.env import core
from rilnav.env.gym_env import GridNavEnv
from rilnav.env.vector import GridNavVectorEnv

B = 16


@pytest.mark.parametrize("obs_mode", ["grid", "egocentric"])
def test_env_i_of_a_batch_equals_a_single_env_with_its_seed(obs_mode):
    config = GridNavConfig(obs_mode=obs_mode, max_steps=25)
    vec = GridNavVectorEnv(num_envs=B, config=config)
    singles = [GridNavEnv(config=config) for _ in range(B)]
    obs, _ = vec.reset(seed=100)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(seed=100 + i)
        assert np.array_equal(obs[i], single_obs)
    rng = np.random.default_rng(0)
    needs_reset = np.zeros(B, dtype=bool)
    episodes_ended = 0
    for _ in range(500):
        actions = rng.integers(0, 4, size=B)
        obs, rewards, terminated, truncated, info = vec.step(actions)
        for i, env in enumerate(singles):
            if needs_reset[i]:  # NEXT_STEP: this step is the reset of env i
                expected_obs, _ = env.reset()
                assert rewards[i] == 0 and not terminated[i] and not truncated[i]
            else:
                expected_obs, reward, term, trunc, single_info = env.step(int(actions[i]))
                assert rewards[i] == reward and terminated[i] == term and truncated[i] == trunc
                assert info["success"][i] == single_info["success"]
                assert core.COLLISION_CAUSES[info["collision_cause"][i]] == single_info["collision_cause"]
            assert np.array_equal(obs[i], expected_obs)
        needs_reset = terminated | truncated
        episodes_ended += int(needs_reset.sum())
    assert episodes_ended > 50  # resets were exercised


def test_make_vec_with_the_vector_entry_point():
    env = gymnasium.make_vec("rilnav/GridNav-v0", num_envs=4, vectorization_mode="vector_entry_point",
                             n_agents=2)
    assert isinstance(env.unwrapped, GridNavVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 4, 10, 10) and obs in env.observation_space
    obs, rewards, terminated, truncated, info = env.step(env.action_space.sample())
    assert rewards.shape == terminated.shape == truncated.shape == (4,)
    assert info["_success"].all()


def test_sync_vector_env_over_the_single_env_agrees_with_the_native_one():
    sync = gymnasium.make_vec("rilnav/GridNav-v0", num_envs=4, vectorization_mode="sync")
    native = GridNavVectorEnv(num_envs=4)
    a, _ = sync.reset(seed=5)
    b, _ = native.reset(seed=5)
    assert np.array_equal(a, b)
    rng = np.random.default_rng(2)
    for _ in range(200):
        actions = rng.integers(0, 4, size=4)
        a, ra, ta, ua, _ = sync.step(actions)
        b, rb, tb, ub, _ = native.step(actions)
        assert np.array_equal(a, b) and np.array_equal(ra, rb) and np.array_equal(ta, tb)
        assert np.array_equal(ua, ub)


def test_same_step_autoreset_returns_final_observation():
    config = GridNavConfig(max_steps=5, n_agents=0)
    vec = GridNavVectorEnv(num_envs=3, config=config, autoreset_mode="SameStep")
    assert vec.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    single = GridNavEnv(config=config)
    vec.reset(seed=0)
    single.reset(seed=0)
    for t in range(5):
        obs, rewards, terminated, truncated, info = vec.step(np.zeros(3, dtype=np.int64))
        single_obs, *_ = single.step(0)
    done = terminated | truncated
    assert done.all() and info["_final_obs"].all()
    assert np.array_equal(info["final_obs"][0], single_obs)
    next_obs, _ = single.reset()
    assert np.array_equal(obs[0], next_obs)
    assert info["final_info"]["steps"][0] == 5 and vec.state.steps[0] == 0


def test_disabled_autoreset_and_reset_mask():
    vec = GridNavVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.DISABLED, max_steps=3)
    vec.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, _ = vec.step(np.array([0, 0]))
    episodes_before = vec.state.episode.copy()
    obs, _ = vec.reset(options={"reset_mask": np.array([True, False])})
    assert vec.state.episode[0] == episodes_before[0] + 1 and vec.state.episode[1] == episodes_before[1]
    assert vec.state.steps[0] == 0


def test_batch_size_does_not_change_what_an_env_does():
    small = GridNavVectorEnv(num_envs=2)
    large = GridNavVectorEnv(num_envs=64)
    small.reset(seed=[11, 12])
    large.reset(seed=np.arange(11, 75))
    rng = np.random.default_rng(3)
    for _ in range(100):
        actions = rng.integers(0, 4, size=64)
        a, *_ = small.step(actions[:2])
        b, *_ = large.step(actions)
        assert np.array_equal(a, b[:2])


def test_copy_false_returns_the_buffer_and_copy_true_a_fresh_array():
    shared = GridNavVectorEnv(num_envs=2, copy=False)
    first, _ = shared.reset(seed=0)
    second, *_ = shared.step(np.array([1, 1]))
    assert first is second
    fresh = GridNavVectorEnv(num_envs=2)
    first, _ = fresh.reset(seed=0)
    second, *_ = fresh.step(np.array([1, 1]))
    assert first is not second


@pytest.mark.parametrize("actions", [np.array([0, 4]), np.array([0.0, 1.0]), np.array([0, 1, 2])])
def test_bad_actions_raise(actions):
    vec = GridNavVectorEnv(num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step(actions)


@pytest.mark.parametrize("kwargs, message", [({"num_envs": 0}, "num_envs"),
                                             ({"autoreset_mode": "Sometimes"}, "autoreset_mode"),
                                             ({"render_mode": "human"}, "render_mode")])
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GridNavVectorEnv(**kwargs)


@pytest.mark.parametrize("spelling", [AutoresetMode.SAME_STEP, "SameStep", "SAME_STEP"])
def test_autoreset_mode_takes_the_enum_its_value_or_its_name(spelling):
    assert GridNavVectorEnv(num_envs=1, autoreset_mode=spelling).autoreset_mode is AutoresetMode.SAME_STEP


def test_render_gives_a_frame_per_env():
    vec = GridNavVectorEnv(num_envs=3, render_mode="ansi")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 3 and all(isinstance(f, str) for f in frames)
    rgb = GridNavVectorEnv(num_envs=2, render_mode="rgb_array")
    rgb.reset(seed=0)
    assert [f.shape for f in rgb.render()] == [(320, 320, 3)] * 2


def test_seeds_up_to_2_64_give_env_i_seed_s_plus_i():
    config = GridNavConfig(max_steps=25)
    vec = GridNavVectorEnv(num_envs=4, config=config)
    top = 2**64 - 4  # the last env gets the largest seed there is
    obs, _ = vec.reset(seed=top)
    for i in range(4):
        single_obs, _ = GridNavEnv(config=config).reset(seed=top + i)
        assert np.array_equal(obs[i], single_obs)
    with pytest.raises(ValueError, match=r"seeds must be >= 0 and < 2\*\*64, got 18446744073709551616"):
        vec.reset(seed=2**64 - 3)
