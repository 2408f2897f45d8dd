"""Real clients: Stable-Baselines3 trainers and Gymnasium wrappers run on rilnav's envs."""

import gymnasium
import numpy as np
import pytest
import torch

import rilnav  # noqa: F401


@pytest.mark.parametrize("obs_mode", ["grid", "egocentric"])
def test_stable_baselines3_dqn_trains_on_the_env(obs_mode):
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    env = gymnasium.make("rilnav/GridNav-v0", obs_mode=obs_mode)
    model = DQN("MlpPolicy", env, learning_starts=50, buffer_size=1000, seed=0, device="cpu")
    model.learn(total_timesteps=300)
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(int(action))


def test_stable_baselines3_sees_the_grid_planes_as_zero_one_values_not_an_image():
    from stable_baselines3.common.preprocessing import is_image_space, preprocess_obs

    env = gymnasium.make("rilnav/GridNav-v0")
    obs, _ = env.reset(seed=0)
    assert not is_image_space(env.observation_space)  # so MlpPolicy does not divide by 255
    seen = preprocess_obs(torch.as_tensor(obs[None]), env.observation_space)
    assert torch.equal(seen, torch.as_tensor(obs[None]).float())


def test_stable_baselines3_ppo_on_a_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    vec = make_vec_env("rilnav/GridNav-v0", n_envs=2, seed=0, env_kwargs={"obs_mode": "egocentric"})
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)


def test_gymnasium_vector_wrappers_record_episode_statistics():
    vec = gymnasium.make_vec("rilnav/GridNav-v0", num_envs=8, vectorization_mode="vector_entry_point")
    vec = gymnasium.wrappers.vector.RecordEpisodeStatistics(vec)
    vec.reset(seed=0)
    finished = 0
    rng = np.random.default_rng(0)
    for _ in range(100):
        _, _, _, _, info = vec.step(rng.integers(0, 4, size=8))
        if "episode" in info:
            finished += int(info["_episode"].sum())
    assert finished > 0


def test_gymnasium_make_max_episode_steps_is_a_time_limit_on_top_of_max_steps():
    """gymnasium.make keeps max_episode_steps for its own TimeLimit wrapper (the env never sees it): a shorter
    limit truncates there, a longer one needs max_steps (docs/environment.md)."""

    def episode_length(env):
        env.reset(seed=0)
        for step in range(1, 1000):
            _, _, terminated, truncated, _ = env.step(0)  # up: on the top row it stays put, never the goal
            if truncated:
                return step
            assert not terminated
        return None

    layout = "A...\n....\n...G"
    assert episode_length(gymnasium.make("rilnav/GridNav-v0", layout=layout, max_episode_steps=7)) == 7
    assert episode_length(gymnasium.make("rilnav/GridNav-v0", layout=layout, max_episode_steps=250)) == 100
    assert episode_length(gymnasium.make("rilnav/GridNav-v0", layout=layout, max_steps=250)) == 250
    from rilnav.env.gym_env import GridNavEnv
    assert episode_length(GridNavEnv(layout=layout, max_episode_steps=250)) == 250


def test_gymnasium_single_env_wrappers():
    env = gymnasium.make("rilnav/GridNav-v0", max_episode_steps=7)
    env = gymnasium.wrappers.FlattenObservation(env)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (400,)
    for step in range(7):
        _, _, terminated, truncated, _ = env.step(0)
        if terminated:
            break
    assert terminated or truncated
