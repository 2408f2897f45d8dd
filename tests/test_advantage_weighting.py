"""The advantage-weighted mixture of RIL's parts: the rule on hand-set Q-values and logits and its two limits, the
swap points, lambda's fit on validation maps, the run directory (+inf included), and the registry entry over a
given RIL run."""

import math

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents import registry
from rilnav.agents.api import load
from rilnav.agents.base.run_dir import CheckpointError
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.advantage_weighting import (AdvantageWeightedPolicy, fit_temperature, swap_points,
                                                           weighted_actions)
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.advantage_weighted import AdvantageWeightedConfig
from rilnav.agents.ril.ril import RILConfig
from rilnav.env import core
from rilnav.evaluate import run_episodes
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_RIL = RILConfig(dqn=DQNConfig(episodes=60, learning_starts=100, batch_size=32, check_learning=False),
                     bc=BCConfig(check_learning=False), fine_tune_episodes=0, dagger_rounds=1, dagger_maps=20,
                     gate=GateConfig(generations=1, population=4, elites=2, train_maps=20, rounds=1, states=40,
                                     rollouts=2, selection_maps=20))
TINY = AdvantageWeightedConfig(ril=TINY_RIL, candidates=5, train_maps=40, selection_maps=40)


class HandSet:
    """Scores set by hand, one row per observation; an observation is the index of its row."""

    def __init__(self, rows):
        self.rows = torch.tensor(rows, dtype=torch.float32)

    def scores(self, observations):
        return self.rows[torch.as_tensor(np.asarray(observations))]


def _policy(rl, il, temperature, config=TINY):
    return AdvantageWeightedPolicy(rl, il, temperature, SMALL, config.to_dict(), 0)


def _observations(n=300):
    return core.observe(core.reset(SMALL.config, validation_seeds(n)))


# -- the rule ---------------------------------------------------------------------------------------------

Q = [[1.0, 0.0, 0.0, 0.0],     # a_rl 0, IL sure of 1
     [0.0, 0.5, 0.25, 0.0],    # they agree on 1
     [0.0, 0.0, 2.0, 1.9],     # a_rl 2, IL leans to 3, where RL's values barely differ
     [0.5, 0.5, 0.0, 0.0]]     # a tie in Q between 0 and 1, IL prefers 1
LOG_IL = np.log(np.array([[0.1, 0.7, 0.1, 0.1], [0.1, 0.7, 0.1, 0.1], [0.1, 0.1, 0.3, 0.5], [0.4, 0.5, 0.05, 0.05]]))


def test_the_mixture_weighs_ils_confidence_against_rls_advantage():
    rl, il, states = HandSet(Q), HandSet(LOG_IL.tolist()), np.arange(4)
    assert _policy(rl, il, 0.0).act(states).tolist() == [0, 1, 2, 1]  # RL's greedy action, IL breaks Q's tie
    assert _policy(rl, il, math.inf).act(states).tolist() == [1, 1, 3, 1]  # IL's
    # lambda = 1: row 0 scores log 0.1 against log 0.7 - 1 (IL's by 0.95), row 2 log 0.3 against log 0.5 - 0.1
    assert _policy(rl, il, 1.0).act(states).tolist() == [1, 1, 3, 1]
    assert _policy(rl, il, 0.3).act(states).tolist() == [0, 1, 3, 1]  # RL keeps row 0, where its gap is large
    assert _policy(rl, il, 0.1).act(states).tolist() == [0, 1, 2, 1]
    expected = np.argmax(LOG_IL + (np.array(Q) - np.max(Q, axis=1, keepdims=True)) / 0.4, axis=1)
    assert weighted_actions(rl.scores(states), il.scores(states), 0.4).tolist() == expected.tolist()


def test_the_swap_point_is_where_rls_and_ils_actions_trade_places():
    rl, il, states = HandSet(Q), HandSet(LOG_IL.tolist()), np.arange(4)
    points = swap_points(rl.scores(states), il.scores(states))
    assert len(points) == 3  # the rows where the greedy actions differ (0, 2, 3)
    assert points[0] == pytest.approx(1.0 / math.log(7), rel=1e-5)
    assert points[1] == pytest.approx(0.1 / math.log(0.5 / 0.3), rel=1e-4)
    assert points[2] == 0.0  # a tie in Q: no lambda above 0 keeps RL's first maximum
    for row, point in ((0, points[0]), (2, points[1])):
        below, above = _policy(rl, il, point * 0.99).act([row]), _policy(rl, il, point * 1.01).act([row])
        assert below[0] == int(np.argmax(Q[row])) and above[0] == int(np.argmax(LOG_IL[row]))


@pytest.mark.parametrize("temperature", [-0.1, math.nan])
def test_a_bad_temperature_is_refused(temperature):
    with pytest.raises(ValueError, match="temperature"):
        _policy(HandSet(Q), HandSet(LOG_IL.tolist()), temperature)


def test_its_limits_are_the_rl_and_the_il_policy(good_and_bad):
    good, bad = good_and_bad
    obs = _observations()
    assert np.array_equal(_policy(bad, good, 0.0).act(obs), bad.act(obs))
    assert np.array_equal(_policy(bad, good, math.inf).act(obs), good.act(obs))
    assert not np.array_equal(bad.act(obs), good.act(obs))


# -- the fit ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rl_is_good", [False, True])
def test_the_fit_picks_the_lambda_with_the_best_return_on_the_training_maps(good_and_bad, rl_is_good):
    good, bad = good_and_bad
    rl, il = (good, bad) if rl_is_good else (bad, good)  # (BC's logits serve as Q-values, and the reverse)
    seeds = validation_seeds(60, 2000)
    fit = fit_temperature(rl, il, 0.05, SMALL, seeds, 7)
    candidates, returns = np.array(fit.candidates), np.array(fit.returns)
    assert candidates[0] == 0.0 and candidates[-1] == math.inf and (np.diff(candidates) > 0).all()
    assert fit.temperature == candidates[np.flatnonzero(returns == returns.max())[0]] and fit.disagreements > 0
    for temperature, batched in zip(candidates, returns, strict=True):  # the batch scores each as played alone
        alone = run_episodes(_policy(rl, il, temperature), SMALL, seeds).summary().average_reward
        assert batched == pytest.approx(alone, abs=1e-9), temperature
    if rl_is_good:
        assert fit.temperature < math.inf and returns.max() > returns[-1] + 0.3
    else:
        assert fit.temperature > 0.0 and returns.max() > returns[0] + 0.3


# -- the run directory and the registry entry -------------------------------------------------------------------


@pytest.mark.parametrize("temperature", [0.0, 0.37, math.inf])
def test_the_run_directory_round_trips_lambda_and_the_actions(good_and_bad, tmp_path, temperature):
    good, bad = good_and_bad
    policy = _policy(bad, good, temperature)
    loaded = load(policy.save(tmp_path / "run"))
    assert type(loaded) is AdvantageWeightedPolicy and loaded.temperature == temperature
    obs = _observations(200)
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert AdvantageWeightedConfig.from_dict(loaded.algo_config) == TINY


def test_a_run_with_a_bad_lambda_is_refused(good_and_bad, tmp_path):
    from safetensors.torch import load_file, save_file

    good, bad = good_and_bad
    run_dir = _policy(bad, good, 0.5).save(tmp_path / "run")
    tensors = load_file(run_dir / "model.safetensors")
    tensors["temperature"] = torch.tensor([-1.0], dtype=torch.float64)
    save_file(tensors, run_dir / "model.safetensors")
    with pytest.raises(CheckpointError, match="temperature missing or not a 1-element float64 tensor"):
        load(run_dir)


def test_the_entry_fits_lambda_over_a_given_ril_run_and_reports_it_on_the_selection_maps(small_demos):
    entry = registry.get("advantage-weighted")
    assert entry.reuses == ("ril",) and not entry.by_default and "advantage-weighted" in registry.learners()
    ril = rilnav.train("ril", SMALL, demos=small_demos, seed=0, algo_config=TINY_RIL)
    policy = rilnav.train("advantage-weighted", SMALL, demos=small_demos, seed=0, algo_config=TINY, parts={"ril": ril})
    assert policy.rl is ril.rl and policy.il is ril.il and policy.metrics["ril_trained"] is False
    assert policy.temperature in policy.metrics["candidates"]
    assert policy.metrics["episodes_played"] == 40 * (1 + len(policy.metrics["candidates"])) + 40
    assert set(policy.metrics["selection"]) >= {"success_rate", "average_reward"}
