"""Interoperability with the real `imitation` library: trajectories out and back, flattening, and BC training."""

import types

import numpy as np
import pytest
import torch

from rilnav.demos import DemosError, from_trajectories, to_trajectories
from rilnav.env import spaces
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import collect_demonstrations
from rilnav.expert.planner import ShortestPathPolicy

imitation_types = pytest.importorskip("imitation.data.types")
rollout = pytest.importorskip("imitation.data.rollout")

ARRAYS = ("observations", "actions", "rewards", "episode_starts", "final_observations", "episode_success",
          "episode_collision")
EGO = GridNavConfig(obs_mode="egocentric")
MIXED = GridNavConfig(n_agents=8, obs_mode="egocentric", max_steps=6)
"""Crowded and short: the blind shortest path gives successes, collisions and truncations."""
GOES_ON = GridNavConfig(n_agents=8, obs_mode="egocentric", max_steps=12, collision_ends_episode=False)
"""Collisions do not end the episode: episodes collide and then reach the goal, or collide and run out of steps."""


@pytest.fixture(scope="module")
def ego_demos():
    return collect_demonstrations(EGO, 20)


@pytest.fixture(scope="module")
def grid_demos():
    return collect_demonstrations(GridNavConfig(), 12)


@pytest.fixture(scope="module")
def mixed_demos():
    d = collect_demonstrations(MIXED, 30, include_failures=True, policy=ShortestPathPolicy(MIXED))
    truncated = ~d.episode_success & ~d.episode_collision
    assert d.episode_success.any() and d.episode_collision.any() and truncated.any()
    return d


@pytest.fixture(scope="module")
def goes_on_demos():
    d = collect_demonstrations(GOES_ON, 60, include_failures=True, policy=ShortestPathPolicy(GOES_ON))
    assert (d.episode_success & d.episode_collision).any()  # collided, went on, reached the goal
    assert (~d.episode_success & d.episode_collision).any()  # collided and ran out of steps: truncated
    return d


@pytest.mark.parametrize("fixture", ["ego_demos", "grid_demos", "mixed_demos", "goes_on_demos"])
def test_to_trajectories_gives_imitation_trajectories(fixture, request):
    d = request.getfixturevalue(fixture)
    trajectories = to_trajectories(d)
    assert len(trajectories) == d.n_episodes
    for e, trajectory in enumerate(trajectories):
        assert isinstance(trajectory, imitation_types.TrajectoryWithRew)
        start, length = d.episode_starts[e], d.episode_lengths[e]
        assert trajectory.obs.shape == (length + 1, *d.observations.shape[1:])
        assert trajectory.obs.dtype == d.observations.dtype
        assert trajectory.acts.shape == (length,) and trajectory.rews.shape == (length,)
        assert trajectory.rews.dtype == np.float32
        assert np.array_equal(trajectory.obs[:-1], d.observations[start:start + length])
        assert np.array_equal(trajectory.obs[-1], d.final_observations[e])
        assert np.array_equal(trajectory.acts, d.actions[start:start + length])
        assert np.allclose(trajectory.rews, d.rewards[start:start + length], atol=1e-6)
        # terminal: the goal, or a collision where a collision ends the episode; else truncated at max_steps
        ends = d.config.collision_ends_episode
        assert trajectory.terminal == bool(d.episode_success[e] or (d.episode_collision[e] and ends))
        assert len(trajectory) == length
    trajectories[0].acts[0] = (trajectories[0].acts[0] + 1) % 4  # a copy: the dataset is untouched
    assert d.actions[0] != trajectories[0].acts[0]


@pytest.mark.parametrize("fixture", ["ego_demos", "grid_demos", "mixed_demos", "goes_on_demos"])
def test_round_trip_through_trajectories(fixture, request):
    d = request.getfixturevalue(fixture)
    back = from_trajectories(to_trajectories(d), d.config)
    for name in ARRAYS:
        x, y = getattr(back, name), getattr(d, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if name == "rewards":  # float32 in imitation
            assert np.allclose(x, y, atol=1e-6), name
        else:
            assert np.array_equal(x, y), name
    assert back.config == d.config and back.obs_mode == d.obs_mode
    assert np.array_equal(back.episode_lengths, d.episode_lengths)
    assert back.attempts == d.n_episodes  # attempt counts are not part of a trajectory


def test_success_and_collision_come_from_infos_when_present(ego_demos):
    trajectory = to_trajectories(ego_demos)[0]
    n = len(trajectory.acts)
    infos = [{"success": False, "collision": False} for _ in range(n)]
    # infos win over the reward-based guess: a terminal success-looking end reported as a collision
    infos[-1] = {"success": False, "collision": True}
    relabelled = imitation_types.TrajectoryWithRew(obs=trajectory.obs, acts=trajectory.acts, infos=np.array(infos),
                                                   terminal=True, rews=trajectory.rews)
    back = from_trajectories([relabelled], EGO)
    assert back.episode_success.tolist() == [False] and back.episode_collision.tolist() == [True]


def test_trajectories_without_rewards_or_with_bad_shapes():
    obs = np.zeros((4, *spaces.observation_space(EGO).shape), dtype=np.float32)
    plain = imitation_types.Trajectory(obs=obs, acts=np.array([0, 1, 3]), infos=None, terminal=False)
    back = from_trajectories([plain], EGO)
    assert back.rewards.tolist() == [0.0, 0.0, 0.0] and not back.episode_success[0] and \
        not back.episode_collision[0]
    with pytest.raises(DemosError, match="no trajectories"):
        from_trajectories([], EGO)
    mismatched = types.SimpleNamespace(obs=obs, acts=np.array([0, 1]), rews=None, infos=None, terminal=False)
    with pytest.raises(DemosError, match="one more row than acts"):
        from_trajectories([mismatched], EGO)
    with pytest.raises(DemosError, match="observations have shape"):  # grid world, egocentric observations
        from_trajectories([plain], GridNavConfig())


def test_flatten_trajectories_accepts_them(mixed_demos):
    d = mixed_demos
    transitions = rollout.flatten_trajectories(to_trajectories(d))
    assert isinstance(transitions, imitation_types.Transitions)
    assert len(transitions) == d.n_transitions
    assert np.array_equal(transitions.obs, d.observations) and np.array_equal(transitions.acts, d.actions)
    last = d.episode_starts + d.episode_lengths - 1
    expected_next = np.concatenate([d.observations[1:], d.final_observations[-1:]])
    expected_next[last] = d.final_observations
    assert np.array_equal(transitions.next_obs, expected_next)
    dones = np.zeros(d.n_transitions, dtype=bool)
    dones[last] = d.episode_success | d.episode_collision  # imitation marks only terminal ends done
    assert np.array_equal(transitions.dones, dones)
    with_rewards = rollout.flatten_trajectories_with_rew(to_trajectories(d))
    assert np.allclose(with_rewards.rews, d.rewards, atol=1e-6)


# imitation 1.0.1 calls float() on a loss tensor that requires grad; torch 2.x warns about it (harmless).
@pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad:UserWarning")
def test_imitation_bc_trains_on_the_demonstrations(ego_demos, tmp_path):
    from imitation.algorithms import bc
    from imitation.util import logger as imitation_logger

    torch.set_num_threads(1)
    torch.manual_seed(0)
    trainer = bc.BC(
        observation_space=spaces.observation_space(EGO), action_space=spaces.action_space(),
        demonstrations=to_trajectories(ego_demos), rng=np.random.default_rng(0), batch_size=32, device="cpu",
        custom_logger=imitation_logger.configure(folder=tmp_path, format_strs=[]),
    )
    before = [p.detach().clone() for p in trainer.policy.parameters()]
    trainer.train(n_batches=8, progress_bar=False, log_interval=1000)
    assert any(not torch.equal(a, b.detach()) for a, b in zip(before, trainer.policy.parameters()))
    actions, _ = trainer.policy.predict(ego_demos.observations[:50], deterministic=True)
    assert actions.shape == (50,) and np.issubdtype(actions.dtype, np.integer)
    assert ((actions >= 0) & (actions <= 3)).all()
    single, _ = trainer.policy.predict(ego_demos.observations[0], deterministic=True)
    assert spaces.action_space().contains(int(single))


def test_round_trip_in_a_world_with_another_demonstrator():
    from rilnav.worlds import catalog

    world = catalog.get("noisy-demos").world
    noisy = collect_demonstrations(world, 5)
    back = from_trajectories(to_trajectories(noisy), noisy.config)
    assert back.config is world and np.array_equal(back.actions, noisy.actions)
    assert np.array_equal(back.episode_success, noisy.episode_success)
