"""Evaluation on fixed seeded test maps: metric definitions, shared maps, disjoint seed ranges."""

import math

import numpy as np
import pytest

from rilnav import GridNavConfig
from rilnav import seeds as seed_ranges
from rilnav.evaluate import EvalResult, evaluate, run_episodes
from rilnav.expert import ExpertPolicy
from rilnav.policy import RandomPolicy
from rilnav.worlds import as_world


class ConstantPolicy:
    def __init__(self, action):
        self.action = action

    def act(self, observations):
        return np.full(len(observations), self.action, dtype=np.int64)


def test_metrics_follow_their_definitions():
    config = GridNavConfig()
    outcomes = run_episodes(RandomPolicy(0), as_world(config), seed_ranges.test_seeds(300))
    result = outcomes.summary()
    assert result.episodes == 300
    assert result.success_rate == outcomes.success.mean()
    assert result.collision_rate == outcomes.collided.mean()
    assert result.average_reward == pytest.approx(outcomes.returns.mean())
    assert result.time_to_goal_steps == pytest.approx(outcomes.steps[outcomes.success].mean())
    assert result.timeout_rate == outcomes.truncated.mean()
    assert not (outcomes.success & outcomes.collided).any()
    assert ((outcomes.steps >= 1) & (outcomes.steps <= config.max_steps)).all()


def test_a_policy_that_only_bumps_the_wall_times_out_with_a_known_return():
    # In a corridor whose top edge is the wall, "up" never moves: every episode times out.
    config = GridNavConfig(layout="A...G", max_steps=7)
    result = evaluate(ConstantPolicy(0), config, n_maps=5)
    assert result.timeout_rate == 1.0 and result.success_rate == 0.0 and result.collision_rate == 0.0
    assert result.average_reward == pytest.approx(7 * config.reward_step)
    assert math.isnan(result.time_to_goal_steps) and result.to_dict()["time_to_goal_steps"] is None


def test_walking_straight_to_the_goal_scores_the_sum_of_rewards():
    config = GridNavConfig(layout="A...G")
    result = evaluate(ConstantPolicy(3), config, n_maps=3)
    assert result.success_rate == 1.0 and result.time_to_goal_steps == 4
    assert result.average_reward == pytest.approx(4 * config.reward_step + config.reward_goal)
    assert result.time_to_goal_seconds > 0


def test_every_policy_is_measured_on_the_same_maps():
    config = GridNavConfig()
    a = evaluate(ExpertPolicy(config), config, n_maps=100)
    b = evaluate(ExpertPolicy(config), config, test_seeds=seed_ranges.test_seeds(100))
    assert a == EvalResult(**{**b.__dict__, "time_to_goal_seconds": a.time_to_goal_seconds})


def test_seed_ranges_are_disjoint():
    train = seed_ranges.train_seeds(1000, dataset_seed=seed_ranges.MAX_DATASET_SEED)
    validation = seed_ranges.validation_seeds(1000)
    test = seed_ranges.test_seeds(1000)
    assert train.max() < validation.min() and validation.max() < test.min()
    assert not set(seed_ranges.train_seeds(10, 0)) & set(seed_ranges.train_seeds(10, 1))
    with pytest.raises(ValueError, match="seed"):
        seed_ranges.train_seeds(10, dataset_seed=-1)
