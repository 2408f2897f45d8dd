"""The gate analysis: its slopes, cluster-bootstrap intervals and shares on hand-made samples, and the whole
analysis and the map figure on a tiny GridNav world with untrained networks (fixed seeds, deterministic)."""

import json

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents.base.networks import POLICY_HIDDEN, Q_HIDDEN, PolicyNetwork, QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.integration.gate import Gate, IntegratedPolicy
from rilnav.experiments.gate_analysis import (GateAnalysis, analyse_from_samples, analyse_gate, cell_weights,
                                              cluster_slope, gate_map_figure)
from rilnav.rollout import policy_choice, rollout
from rilnav.seeds import test_seeds as make_test_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
TINY = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=3, obs_mode="egocentric", max_steps=25))


def _samples(weights, near=None, episodes=None, rl=None, il=None, taken=None):
    """Hand-made samples: everything not given is a harmless default (confidence varies, all actions 0)."""
    n = len(weights)
    zeros = np.zeros(n, dtype=np.int64)
    return analyse_from_samples(
        weights=np.asarray(weights, dtype=np.float64), confidence=np.linspace(0.3, 0.9, n),
        rl_actions=zeros if rl is None else np.asarray(rl), il_actions=zeros if il is None else np.asarray(il),
        actions=zeros if taken is None else np.asarray(taken),
        episodes=np.arange(n) % 5 if episodes is None else np.asarray(episodes), near=near)


def test_a_weight_rising_by_a_tenth_per_near_agent_has_slope_one_tenth():
    rng = np.random.default_rng(0)
    near = rng.integers(0, 4, size=200)
    episodes = np.repeat(np.arange(20), 10)
    exact = _samples(0.2 + 0.1 * near, near=near, episodes=episodes)
    assert exact.crowding_slope == pytest.approx(0.1)
    low, high = exact.crowding_interval
    assert low - 1e-9 <= 0.1 <= high + 1e-9 and low > 0
    # with noise shared within an episode: the OLS slope, and an interval like a plain per-episode bootstrap's
    noisy_w = 0.2 + 0.1 * near + rng.normal(0, 0.03, 20)[episodes] + rng.normal(0, 0.03, 200)
    noisy = _samples(noisy_w, near=near, episodes=episodes)
    assert noisy.crowding_slope == pytest.approx(np.polyfit(near, noisy_w, 1)[0])
    picks = np.random.default_rng(5).integers(0, 20, size=(2000, 20))
    reference = [np.polyfit(near[rows], noisy_w[rows], 1)[0]  # episode e holds states 10 e .. 10 e + 9
                 for rows in ((pick[:, None] * 10 + np.arange(10)).ravel() for pick in picks)]
    assert noisy.crowding_interval[0] > 0
    assert noisy.crowding_interval == pytest.approx(tuple(np.quantile(reference, [0.025, 0.975])), abs=2e-3)
    assert noisy == _samples(noisy_w, near=near, episodes=episodes)  # the bootstrap's seed is fixed
    assert noisy.weight_by_near == tuple(
        (level, int((near == level).sum()), pytest.approx(float(noisy_w[near == level].mean()))) for level in range(4))


def test_the_interval_covers_the_true_slope_about_95_percent_of_the_time():
    episodes = np.repeat(np.arange(20), 10)
    covered = 0
    for k in range(100):
        rng = np.random.default_rng(100 + k)
        near = rng.integers(0, 4, 200)
        w = 0.2 + 0.1 * near + rng.normal(0, 0.03, 20)[episodes] + rng.normal(0, 0.03, 200)
        low, high = cluster_slope(near, w, episodes)[1]
        covered += low < 0.1 < high
    assert 85 <= covered <= 100


def test_cluster_bootstrap_treats_an_episode_as_one_draw():
    """Episodes whose w level is random but whose states repeat: resampling states would give a far narrower
    interval than resampling episodes."""
    rng = np.random.default_rng(1)
    x_episode, noise = rng.normal(size=10), rng.normal(size=10)
    episodes = np.repeat(np.arange(10), 50)
    x, y = x_episode[episodes], (0.5 * x_episode + noise)[episodes]
    _, (low, high) = cluster_slope(x, y, episodes)
    _, (state_low, state_high) = cluster_slope(x, y, np.arange(len(x)))
    assert high - low > 3 * (state_high - state_low)


def test_b_constant_weight_has_slope_zero_and_a_constant_regressor_none():
    near = np.array([0, 1, 2, 3, 0, 1, 2, 3])
    fixed = _samples(np.full(8, 0.5), near=near)
    assert fixed.crowding_slope == 0.0 and fixed.crowding_interval == (0.0, 0.0)
    assert fixed.confidence_slope == 0.0 and fixed.confidence_interval == (0.0, 0.0)
    flat = _samples(np.linspace(0, 1, 8), near=np.zeros(8, dtype=np.int64))
    assert flat.crowding_slope is None and flat.crowding_interval is None
    assert flat.weight_by_near == ((0, 8, pytest.approx(0.5)),)
    no_grid = _samples(np.linspace(0, 1, 8))
    assert no_grid.crowding_slope is None and no_grid.weight_by_near is None and no_grid.confidence_slope > 0


def test_c_shares_of_disagreement_and_whom_the_action_follows():
    rl = [0, 1, 2, 3, 0, 1, 2, 3, 0, 0]
    il = [0, 1, 2, 3, 1, 2, 3, 0, 2, 3]  # the last 6 disagree
    taken = [0, 1, 2, 3, 0, 1, 3, 0, 1, 1]  # at them: RL twice, IL twice, a third action twice
    result = _samples(np.linspace(0.1, 0.9, 10), rl=rl, il=il, taken=taken)
    assert result.states == 10 and result.episodes == 5
    assert result.disagreement_share == pytest.approx(0.6)
    assert result.follows_rl_share == pytest.approx(2 / 6) and result.follows_il_share == pytest.approx(2 / 6)
    agree = _samples(np.linspace(0.1, 0.9, 4), rl=[0, 1, 2, 3], il=[0, 1, 2, 3], taken=[0, 1, 2, 3])
    assert agree.disagreement_share == 0.0 and np.isnan(agree.follows_rl_share)
    record = agree.to_dict()
    assert record["follows_rl_share"] is None and json.dumps(record, allow_nan=False)


def test_samples_of_different_lengths_are_refused():
    with pytest.raises(ValueError, match="one length"):
        analyse_from_samples(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))


def test_cell_weights_average_the_decisions_on_each_cell():
    cells = np.array([[0, 0], [0, 1], [0, 0]])
    grid = cell_weights(cells, np.array([0.2, 0.9, 0.4]), (2, 2))
    assert grid[0, 0] == pytest.approx(0.3) and grid[0, 1] == pytest.approx(0.9) and np.isnan(grid[1]).all()


@pytest.fixture(scope="module")
def tiny_policy():
    """An integrated policy of untrained networks with a random gate, so w varies from state to state."""
    torch.manual_seed(0)
    rl = DQNPolicy(QNetwork(TINY), TINY, {}, 0)
    il = BCPolicy(PolicyNetwork(TINY), TINY, {}, 0)
    gate = Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1])
    torch.nn.init.normal_(gate.linear.weight, std=0.3)
    zeros = np.zeros((1, *rl.world.observation_shape), dtype=np.float32)
    gate.standardise_with(torch.cat([rl.features(zeros), il.features(zeros)], dim=1).repeat(2, 1))
    return IntegratedPolicy(rl, il, gate, 0.05)


def test_d_analyse_gate_on_a_tiny_gridnav_world(tiny_policy, tmp_path):
    seeds = make_test_seeds(12)
    result = analyse_gate(tiny_policy, TINY, seeds)
    steps = rollout(TINY, seeds, policy_choice(tiny_policy)).steps
    assert isinstance(result, GateAnalysis)
    assert result.states == int(steps.sum()) and result.episodes == 12
    assert result.weight_by_near is not None and sum(s for _, s, _ in result.weight_by_near) == result.states
    assert 0.0 <= result.disagreement_share <= 1.0 and 0.0 < result.mean_weight < 1.0
    json.dumps(result.to_dict(), allow_nan=False)
    assert analyse_gate(tiny_policy, TINY, seeds) == result  # deterministic

    figure = gate_map_figure(tmp_path / "gate_map.png", tiny_policy, TINY, int(seeds[0]))
    data = figure.read_bytes()
    assert figure == tmp_path / "gate_map.png" and data.startswith(b"\x89PNG\r\n\x1a\n")
    again = gate_map_figure(tmp_path / "again.png", tiny_policy, TINY, int(seeds[0]))
    assert again.read_bytes()[:8] == data[:8] and again.stat().st_size > 1000


def test_a_fixed_weight_has_slope_zero_on_a_real_world(tiny_policy):
    fixed = IntegratedPolicy(tiny_policy.rl, tiny_policy.il, tiny_policy.gate, 0.05, fixed_weight=0.5)
    result = analyse_gate(fixed, TINY, make_test_seeds(6))
    assert result.mean_weight == pytest.approx(0.5) and result.confidence_slope == 0.0
    assert result.crowding_slope in (0.0, None)  # None only if no moving agent ever came near


def test_the_map_refuses_a_world_without_a_grid(tmp_path):
    from rilnav.worlds import GymWorld

    with pytest.raises(ValueError, match="needs a GridNav world"):
        gate_map_figure(tmp_path / "x.png", None, GymWorld("CartPole-v1"), 0)
    assert not (tmp_path / "x.png").exists()


def test_outside_gridnav_the_crowding_fields_are_none():
    from rilnav.worlds import GymWorld

    world = GymWorld("CartPole-v1")
    torch.manual_seed(0)
    policy = IntegratedPolicy(DQNPolicy(QNetwork(world), world, {}, 0), BCPolicy(PolicyNetwork(world), world, {}, 0),
                              Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), 0.05)
    result = analyse_gate(policy, world, world.seeds.test(3))
    assert result.crowding_slope is None and result.crowding_interval is None and result.weight_by_near is None
    assert result.states > 0 and result.confidence_slope == 0.0  # the untrained gate's w is 0.5 everywhere
