"""GridNavEnv: Gymnasium and Stable-Baselines3 checkers, registration, seeding, and input checks."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import rilnav
from rilnav import GridNavConfig
from rilnav.env.gym_env import GridNavEnv

OBS_MODES = ["grid", "egocentric"]


@pytest.mark.parametrize("obs_mode", OBS_MODES)
@pytest.mark.filterwarnings("ignore:.*not having a spec")  # the registered-id test below covers render modes
def test_gymnasium_check_env(obs_mode):
    gym_check_env(GridNavEnv(obs_mode=obs_mode, render_mode="ansi"), skip_render_check=False)


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_gymnasium_check_env_on_the_registered_id(obs_mode):
    env = gymnasium.make("rilnav/GridNav-v0", obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker finds nothing to warn about
        gym_check_env(env.unwrapped)


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_stable_baselines3_check_env(obs_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3 warns that 10x10 planes are too small for its NatureCNN
        sb3_check_env(GridNavEnv(obs_mode=obs_mode), warn=True)


def test_make_accepts_fields_or_a_config():
    env = gymnasium.make("rilnav/GridNav-v0", height=6, width=8, n_agents=1)
    assert env.observation_space.shape == (4, 6, 8)
    env = gymnasium.make("rilnav/GridNav-v0", config=GridNavConfig(obs_mode="egocentric", view_size=3))
    assert env.observation_space.shape == (3 * 9 + 2,)
    with pytest.raises(ValueError, match="unknown config field"):
        gymnasium.make("rilnav/GridNav-v0", colour="red")


@pytest.mark.parametrize("config", [GridNavConfig(obs_mode="egocentric", n_agents=2), GridNavConfig(layout="A.X\n..G\no..")])
def test_a_spec_made_with_a_config_survives_its_json_round_trip(config):
    from gymnasium.envs.registration import EnvSpec

    spec = EnvSpec.from_json(gymnasium.make("rilnav/GridNav-v0", config=config).spec.to_json())
    assert gymnasium.make(spec).unwrapped.config == config


def test_spaces():
    env = GridNavEnv()
    assert env.action_space == gymnasium.spaces.Discrete(4)
    assert env.observation_space.dtype == np.uint8
    assert env.observation_space.low.min() == 0 and env.observation_space.high.max() == 1
    ego = GridNavEnv(obs_mode="egocentric")
    assert ego.observation_space.dtype == np.float32


def _trajectory(env, seed, steps=300):
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        out.append((obs, reward, terminated, truncated, info["collision_cause"]))
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


def _equal(a, b):
    if isinstance(a, tuple):
        return all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b


def test_same_seed_same_trajectory_and_other_seed_differs():
    first = _trajectory(GridNavEnv(), seed=7)
    again = _trajectory(GridNavEnv(), seed=7)
    assert all(_equal(a, b) for a, b in zip(first, again, strict=True))
    other = _trajectory(GridNavEnv(), seed=8)
    assert not np.array_equal(first[0], other[0])


def test_unseeded_reset_moves_to_the_next_episode():
    env = GridNavEnv()
    env.reset(seed=3)
    _, info = env.reset()
    assert info == {"seed": 3, "episode": 1}
    fresh = GridNavEnv()
    fresh.reset(seed=3)
    fresh.reset()
    assert np.array_equal(env.state.obstacles, fresh.state.obstacles)


def test_info_keys_and_types():
    env = GridNavEnv()
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(0)
    assert set(info) == {"success", "collision", "collision_cause", "steps"}
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert info["collision_cause"] in ("none", "obstacle", "agent", "wall") and info["steps"] == 1


@pytest.mark.parametrize("action", [4, -1, 1.0, "up", None, True, np.array([1, 2])])
def test_bad_actions_raise_instead_of_being_mapped(action):
    env = GridNavEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_numpy_actions_are_accepted():
    env = GridNavEnv()
    env.reset(seed=0)
    env.step(np.int64(1))
    env.step(np.array(2))
    env.step(np.array([3]))


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        GridNavEnv().step(0)


def test_unknown_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        GridNavEnv(render_mode="pixels")


def test_layout_world_always_starts_the_same():
    layout = "A...\n.X.o\n...G"
    env = GridNavEnv(layout=layout, render_mode="ansi")
    env.reset(seed=1)
    assert env.render() == layout
    env.reset(seed=2)
    assert env.render() == layout


def test_version_is_exposed():
    assert rilnav.__version__.count(".") == 2


def test_reset_option_episode_replays_a_map():
    env = GridNavEnv()
    env.reset(seed=4)
    env.reset()
    second_map = env.state.obstacles.copy()
    env.reset()
    _, info = env.reset(options={"episode": 1})
    assert info["episode"] == 1 and np.array_equal(env.state.obstacles, second_map)
    with pytest.raises(ValueError, match="episode"):
        env.reset(options={"episode": -1})
