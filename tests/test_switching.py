"""The crowding mechanism of every integration (`experiments.switching`): the share of RL's action by crowding level
and its slope on hand-made samples, the oracle's shares from its logs, and the record of a real policy."""

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.bc.bc import BCConfig, train_bc
from rilnav.agents.integration.arbitration import ThresholdPolicy
from rilnav.experiments.switching import from_samples, oracle_shares, summary, switching
from rilnav.expert.collect import collect_demonstrations
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=3, obs_mode="egocentric", max_steps=30))


def test_the_share_of_rls_action_by_level_and_its_slope():
    # 40 episodes: with no mover near RL's action is taken 1 time in 4, with one 2 in 4, with 2 or 3 always
    near = np.tile([0, 0, 0, 0, 1, 1, 1, 1, 2, 3], 40)
    took = np.tile([1, 0, 0, 0, 1, 1, 0, 0, 1, 1], 40).astype(bool)
    episodes = np.repeat(np.arange(40), 10)
    found = from_samples(near, took, episodes)
    assert found.disagreements == {"0": 160, "1": 160, "2+": 80}
    assert found.rl_share == {"0": 0.25, "1": 0.5, "2+": 1.0}
    assert found.rl_interval["0"] == pytest.approx((0.25, 0.25))  # every episode alike: no spread between them
    expected = np.polyfit(near, took.astype(float), 1)[0]
    assert found.slope == pytest.approx(expected) and found.slope > 0
    assert found.slope_interval[0] == pytest.approx(expected) == pytest.approx(found.slope_interval[1])


def test_episodes_that_differ_give_a_share_interval_around_the_share():
    rng = np.random.default_rng(0)
    episodes = np.repeat(np.arange(50), 8)
    took = rng.random(400) < np.repeat(rng.random(50), 8)
    found = from_samples(np.zeros(400, dtype=int), took, episodes)
    low, high = found.rl_interval["0"]
    assert low < found.rl_share["0"] < high and high - low > 0.05
    assert found.slope is None and found.slope_interval is None  # the count never varied


def test_the_oracles_shares_sum_its_logs_over_seeds():
    logs = [{"by_near": {"0": [10, 1, 5], "1": [4, 2, 1]}}, {"by_near": {"0": [10, 3, 2], "2+": [5, 5, 0]}}, {}]
    assert oracle_shares(logs) == {"0": 0.2, "1": 0.5, "2+": 1.0}


def test_a_policys_record_counts_its_disagreements_and_summarises_over_seeds():
    demos = collect_demonstrations(SMALL, 100, seed=0)
    network, _ = train_bc(demos, BCConfig(check_learning=False), seed=0)
    torch.manual_seed(1)
    good, bad = BCPolicy(network, SMALL, {}, 0), DQNPolicy(QNetwork(SMALL), SMALL, {}, 0)
    seeds = validation_seeds(60)
    rl_only, il_only = (ThresholdPolicy(bad, good, threshold, SMALL, {}, 0) for threshold in (0.0, float("inf")))
    always, never = switching(rl_only, SMALL, seeds), switching(il_only, SMALL, seeds)
    assert sum(always.disagreements.values()) > 0 and sum(never.disagreements.values()) > 0
    assert set(always.rl_share.values()) == {1.0} and set(never.rl_share.values()) == {0.0}
    table = summary([always.to_dict(), never.to_dict()])
    assert table["rl_share"]["0"]["mean"] == 0.5 and table["slope"]["mean"] == 0.0
