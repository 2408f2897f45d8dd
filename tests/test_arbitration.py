"""The Q-threshold arbitration of RIL's parts: the rule on hand-set Q-values and logits and its two limits, the
threshold's fit on validation maps, the run directory (+inf included), and the registry entry trained on a tiny
budget with and without a given RIL run."""

import math

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents import registry
from rilnav.agents.api import load
from rilnav.agents.base.networks import POLICY_HIDDEN, Q_HIDDEN
from rilnav.agents.base.run_dir import CheckpointError
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.arbitration import ThresholdPolicy, candidate_thresholds, fit_threshold
from rilnav.agents.integration.gate import Gate
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.ril import RILConfig, RILPolicy
from rilnav.agents.ril.threshold import ThresholdConfig
from rilnav.env import core
from rilnav.evaluate import run_episodes
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_DQN = DQNConfig(episodes=60, learning_starts=100, batch_size=32, check_learning=False)
TINY_RIL = RILConfig(dqn=TINY_DQN, bc=BCConfig(check_learning=False), fine_tune_episodes=0, dagger_rounds=1,
                     dagger_maps=20, gate=GateConfig(generations=1, population=4, elites=2, train_maps=20,
                                                     rounds=1, states=40, rollouts=2, selection_maps=20))
TINY = ThresholdConfig(ril=TINY_RIL, candidates=5, train_maps=40, selection_maps=40)


def _observations(n=300):
    return core.observe(core.reset(SMALL.config, validation_seeds(n)))


class HandSet:
    """Scores set by hand, one row per observation; an observation is the index of its row."""

    def __init__(self, rows):
        self.rows = torch.tensor(rows, dtype=torch.float32)

    def scores(self, observations):
        return self.rows[torch.as_tensor(np.asarray(observations))]


def _policy(rl, il, threshold, config=TINY):
    return ThresholdPolicy(rl, il, threshold, SMALL, config.to_dict(), 0)


# -- the rule ---------------------------------------------------------------------------------------------


Q = [[1.0, 0.0, 0.0, 0.0],     # a_rl 0, a_il 1: advantage 1
     [0.0, 0.5, 0.25, 0.0],    # a_rl 1, a_il 1: they agree
     [0.25, 0.0, 0.0, 1.0],    # a_rl 3, a_il 0: advantage 0.75
     [0.0, 0.0, 2.0, 0.0],     # a_rl 2, a_il 3: advantage 2
     [0.5, 0.5, 0.0, 0.0]]     # a_rl 0 (the first maximum), a_il 1: a tie in Q, advantage 0
IL = [[0.0, 3.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [2.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0]]


def test_rl_acts_exactly_where_its_advantage_exceeds_the_threshold():
    rl, il, states = HandSet(Q), HandSet(IL), np.arange(5)
    advantage = np.array([1.0, 0.0, 0.75, 2.0, 0.0])
    assert np.array_equal(_policy(rl, il, 0.3).advantages(states), advantage)
    a_rl, a_il = np.array([0, 1, 3, 2, 0]), np.array([1, 1, 0, 3, 1])
    for threshold in (0.0, 0.5, 0.75, 1.0, 1.5, 2.0, math.inf):
        expected = np.where(advantage > threshold, a_rl, a_il)
        assert np.array_equal(_policy(rl, il, threshold).act(states), expected), threshold
    assert _policy(rl, il, 0.75).act(states).tolist() == [0, 1, 0, 2, 1]  # 0.75 is not above 0.75: IL
    assert _policy(rl, il, 0.0).act(states).tolist() == [0, 1, 3, 2, 1]  # RL's, but a tie in Q goes to IL
    assert _policy(rl, il, math.inf).act(states).tolist() == a_il.tolist()


def test_threshold_zero_is_the_rl_policy_and_infinity_the_il_policy(good_and_bad):
    good, bad = good_and_bad
    obs = _observations()
    assert np.array_equal(_policy(bad, good, 0.0).act(obs), bad.act(obs))
    assert np.array_equal(_policy(bad, good, math.inf).act(obs), good.act(obs))
    assert not np.array_equal(bad.act(obs), good.act(obs))  # the two limits really differ
    between = _policy(bad, good, float(np.median(_policy(bad, good, 0.0).advantages(obs))))
    assert 0 < (between.act(obs) != good.act(obs)).mean() < (bad.act(obs) != good.act(obs)).mean()


@pytest.mark.parametrize("threshold", [-0.1, math.nan])
def test_a_bad_threshold_is_refused(threshold):
    with pytest.raises(ValueError, match="threshold"):
        _policy(HandSet(Q), HandSet(IL), threshold)


# -- the fit ------------------------------------------------------------------------------------------------


def test_candidates_are_zero_the_quantiles_and_infinity_ascending():
    assert candidate_thresholds(np.array([]), 15).tolist() == [0.0, math.inf]
    assert candidate_thresholds(np.arange(1.0, 10.0), 3).tolist() == [0.0, 3.0, 5.0, 7.0, math.inf]
    assert candidate_thresholds(np.arange(1.0, 10.0), 0).tolist() == [0.0, math.inf]
    assert candidate_thresholds(np.zeros(20), 4).tolist() == [0.0, math.inf]  # duplicates are tried once


@pytest.mark.parametrize("rl_is_good", [False, True])
def test_the_fit_picks_the_threshold_with_the_best_return_on_the_training_maps(good_and_bad, rl_is_good):
    good, bad = good_and_bad
    rl, il = (good, bad) if rl_is_good else (bad, good)  # (BC's logits serve as Q-values, and the reverse)
    seeds = validation_seeds(60, 2000)
    fit = fit_threshold(rl, il, 0.05, SMALL, seeds, 7)
    candidates, returns = np.array(fit.candidates), np.array(fit.returns)
    assert candidates[0] == 0.0 and candidates[-1] == math.inf and (np.diff(candidates) > 0).all()
    assert len(candidates) == len(returns) <= 9 and fit.disagreements > 0
    assert fit.threshold == candidates[np.flatnonzero(returns == returns.max())[0]]  # ties: the smallest
    assert fit.episodes_played == 60 * (1 + len(candidates))
    for threshold, batched in zip(candidates, returns, strict=True):  # the one batch scores each as played alone
        alone = run_episodes(_policy(rl, il, threshold), SMALL, seeds).summary().average_reward
        assert batched == pytest.approx(alone, abs=1e-9), threshold
    assert returns[-1] == pytest.approx(run_episodes(il, SMALL, seeds).summary().average_reward, abs=1e-9)
    assert returns[0] == pytest.approx(run_episodes(rl, SMALL, seeds).summary().average_reward, abs=1e-9)
    if rl_is_good:
        assert fit.threshold < math.inf and returns.max() > returns[-1] + 0.3
    else:
        assert fit.threshold > 0.0 and returns.max() > returns[0] + 0.3
    again = fit_threshold(rl, il, 0.05, SMALL, seeds, 7)
    assert (again.candidates, again.returns, again.threshold) == (fit.candidates, fit.returns, fit.threshold)


# -- the run directory ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("threshold", [0.0, 0.0125, math.inf])
def test_the_run_directory_round_trips_the_threshold_and_the_actions(good_and_bad, tmp_path, threshold):
    good, bad = good_and_bad
    policy = _policy(bad, good, threshold)
    policy.metrics = {"candidates": [0.0, 0.0125, math.inf]}
    loaded = load(policy.save(tmp_path / "run"))
    assert type(loaded) is ThresholdPolicy and loaded.threshold == threshold
    assert ThresholdPolicy.load(tmp_path / "run").threshold == threshold
    obs = _observations(200)
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert np.array_equal(loaded.advantages(obs), policy.advantages(obs))
    assert ThresholdConfig.from_dict(loaded.algo_config) == TINY
    assert loaded.metrics["candidates"] == [0.0, 0.0125, None]  # (JSON has no infinity; the tensor keeps it)


@pytest.mark.parametrize("change", ["missing", "negative", "float32", "two"])
def test_a_run_with_a_missing_or_bad_threshold_is_refused(good_and_bad, tmp_path, change):
    from safetensors.torch import load_file, save_file

    good, bad = good_and_bad
    run_dir = _policy(bad, good, 0.5).save(tmp_path / "run")
    tensors = load_file(run_dir / "model.safetensors")
    replaced = {"missing": None, "negative": torch.tensor([-1.0], dtype=torch.float64),
                "float32": torch.tensor([0.5]), "two": torch.tensor([0.5, 0.5], dtype=torch.float64)}[change]
    tensors.pop("threshold")
    if replaced is not None:
        tensors["threshold"] = replaced
    save_file(tensors, run_dir / "model.safetensors")
    with pytest.raises(CheckpointError, match="threshold missing or not a 1-element float64 tensor"):
        load(run_dir)


# -- the registry entry -----------------------------------------------------------------------------------------


def test_the_registry_lists_the_threshold_after_dagger_with_what_applies():
    entry = registry.get("threshold")
    names = registry.names()
    assert names.index("threshold") == names.index("dagger") + 1 and "threshold" in registry.learners()
    assert entry.label == "Q-threshold" and entry.policy_type is ThresholdPolicy and entry.reuses == ("ril",)
    assert entry.demonstrations and not entry.online and entry.budgets == ("episodes", "iterations")
    assert entry.sweep_axes == ("episodes", "iterations", "demos")
    budgeted = ThresholdConfig().with_budgets(77, 500)
    assert (budgeted.ril.dqn.episodes, budgeted.ril.dqn.iterations) == (77, 500)
    off = ThresholdConfig().unchecked()
    assert not off.ril.dqn.check_learning and not off.ril.bc.check_learning
    small = entry.config_type.matched(TINY_RIL)
    assert small.ril == TINY_RIL
    assert (small.train_maps, small.selection_maps) == (20, 20)
    world = as_world(SMALL)
    few = ThresholdConfig(candidates=0, train_maps=10)  # RIL's run is the larger
    assert few.needs(world, 1000) == few.ril.needs(world, 1000)
    wide = ThresholdConfig(candidates=400).needs(world, 1000)  # the fit's batch: 402 x 1,500 maps
    assert any("candidates x train_maps" in need.fields for need in wide)


@pytest.mark.parametrize("fields, name", [({"candidates": -1}, "candidates"), ({"train_maps": 0}, "train_maps"),
                                          ({"train_maps": 100_001}, "train_maps"),
                                          ({"selection_maps": 0}, "selection_maps"), ({"ril": {}}, "ril")])
def test_the_config_names_the_bad_field(fields, name):
    with pytest.raises(ValueError, match=name):
        ThresholdConfig(**fields)


def test_training_with_a_given_ril_run_arbitrates_its_parts(good_and_bad, small_demos, tmp_path):
    good, bad = good_and_bad
    ril = RILPolicy(bad, good, Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), SMALL, TINY_RIL.to_dict(), 0)
    policy = rilnav.train("threshold", SMALL, demos=small_demos, seed=0, algo_config=TINY, parts={"ril": ril})
    assert isinstance(policy, ThresholdPolicy) and policy.rl is bad and policy.il is good
    metrics = policy.metrics
    assert not metrics["ril_trained"] and "ril_metrics" not in metrics
    assert metrics["threshold"] == policy.threshold in metrics["candidates"]
    assert metrics["candidates"][0] == 0.0 and metrics["candidates"][-1] == math.inf
    assert metrics["selection"]["episodes"] == 40 and 0 <= metrics["selection"]["success_rate"] <= 1
    assert metrics["episodes_played"] == 40 * (1 + len(metrics["candidates"])) + 40
    again = rilnav.train("threshold", SMALL, demos=small_demos, seed=0, algo_config=TINY, parts={"ril": ril})
    assert again.metrics["returns"] == metrics["returns"] and again.threshold == policy.threshold
    loaded = load(policy.save(tmp_path / "run"))
    obs = _observations(100)
    assert np.array_equal(loaded.act(obs), policy.act(obs))


def test_training_without_a_ril_run_trains_one_first(small_demos):
    policy = rilnav.train("threshold", SMALL, demos=small_demos, seed=1, algo_config=TINY)
    assert policy.metrics["ril_trained"] and policy.metrics["ril_metrics"]["dagger_transitions"]
    assert policy.algo_config["ril"] == TINY_RIL.to_dict()
    assert policy.metrics["selection"]["episodes"] == 40
