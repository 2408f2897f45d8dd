"""The MLP gate (`GateConfig.hidden`): it reads RL's Q-advantage and IL's confidence besides [h_rl; h_il], starts
at w = 0.5, can express the Q-threshold's rule, is fitted by counterfactual training deterministically, and
round-trips through RIL's run directory; bad widths are refused in one line."""

import math

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.arbitration import ThresholdPolicy
from rilnav.agents.integration.gate import Gate, IntegratedPolicy, gate_for, value_inputs
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.ril import RILConfig
from rilnav.env import core
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
MLP_RIL = RILConfig(dqn=DQNConfig(episodes=60, learning_starts=100, batch_size=32, check_learning=False),
                    bc=BCConfig(check_learning=False), fine_tune_episodes=0, dagger_rounds=1, dagger_maps=20,
                    gate=GateConfig(hidden=(16,), train_maps=60, rounds=2, states=100, rollouts=2,
                                    selection_maps=60))


def _observations(n=300):
    return core.observe(core.reset(SMALL.config, validation_seeds(n)))


@pytest.mark.parametrize("hidden, message", [([0], "hidden=\\[0\\] must be a list of layer widths"),
                                             ("32", "hidden='32' must be a list"), ([True], "must be a list"),
                                             ([-4, 8], "must be a list of layer widths")])
def test_a_width_that_is_not_positive_is_refused_naming_the_field(hidden, message):
    with pytest.raises(ValueError, match=message):
        GateConfig(hidden=hidden)


def test_cem_searches_only_the_linear_gate():
    with pytest.raises(ValueError, match="needs method='counterfactual'"):
        GateConfig(method="cem", hidden=[16])
    assert GateConfig(hidden=[16, 8]).hidden == (16, 8) and GateConfig().hidden == ()


def test_a_bad_gate_width_from_the_command_line_is_one_line_exit_2_and_nothing_written(tmp_path, cli):
    result = cli("train", "ril", "--set", "gate.hidden=[0]", "--episodes", "5", "--out", str(tmp_path / "run"))
    assert result.returncode == 2 and "hidden=(0,) must be a list of layer widths" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def test_its_value_inputs_are_rls_advantage_and_ils_confidence():
    q = torch.tensor([[1.0, 0.0, 0.5, 0.0], [0.0, 2.0, 0.0, 0.0]])
    il = torch.log(torch.tensor([[0.1, 0.6, 0.2, 0.1], [0.1, 0.7, 0.1, 0.1]]))
    inputs = value_inputs(q, il)
    assert inputs[:, 0].tolist() == [1.0, 0.0]  # Q(a_rl) - Q(a_il): 1 - 0, and 0 where they agree
    assert inputs[:, 1].tolist() == pytest.approx([0.6, 0.7])


def test_the_untrained_mlp_gate_is_the_even_mixture_and_the_same_every_time(good_and_bad):
    good, bad = good_and_bad
    obs = _observations()
    gate = gate_for(bad, good, (16,))
    assert np.array_equal(IntegratedPolicy(bad, good, gate, 0.05).weights(obs), np.full(len(obs), 0.5,
                                                                                     dtype=np.float32))
    assert all(torch.equal(a, b) for a, b in zip(gate.state_dict().values(), gate_for(bad, good, (16,))
                                                 .state_dict().values(), strict=True))
    assert set(Gate(8).state_dict()) == {"linear.weight", "linear.bias", "mean", "scale"}  # the paper's, as before


def test_it_can_express_the_q_threshold(good_and_bad):
    good, bad = good_and_bad
    obs = _observations()
    threshold = ThresholdPolicy(bad, good, 0.0, SMALL, {}, 0)
    theta = float(np.median(threshold.advantages(obs)[threshold.advantages(obs) > 0]))
    gate = gate_for(bad, good, (1,))
    with torch.no_grad():  # w = sigmoid(1e4 relu(advantage - theta) - 30): 1 above theta, 1e-13 below
        gate.body[0].weight.zero_()
        gate.body[0].weight[0, -2] = 1.0
        gate.body[0].bias.fill_(-theta)
        gate.linear.weight.fill_(1e4)
        gate.linear.bias.fill_(-30.0)
    mixed = IntegratedPolicy(bad, good, gate, 0.05).act(obs)
    arbitrated = ThresholdPolicy(bad, good, theta, SMALL, {}, 0).act(obs)
    clear = np.abs(threshold.advantages(obs) - theta) > 1e-2
    assert np.array_equal(mixed[clear], arbitrated[clear]) and clear.mean() > 0.5
    assert 0 < (arbitrated != good.act(obs)).mean() < (bad.act(obs) != good.act(obs)).mean()


@pytest.fixture(scope="module")
def mlp_run(small_demos, tmp_path_factory):
    policy = rilnav.train("ril", SMALL, demos=small_demos, seed=0, algo_config=MLP_RIL)
    return policy, policy.save(tmp_path_factory.mktemp("mlp") / "run")


@pytest.mark.slow
def test_counterfactual_training_fits_the_mlp_gate_deterministically(mlp_run, small_demos):
    policy, _ = mlp_run
    rounds = policy.metrics["gate_training"]["rounds"]
    assert all(r["gate"].startswith("l2=") and 0.0 <= r["decided_right"] <= 1.0 for r in rounds if "gate" in r)
    assert policy.gate.hidden == (16,)
    again = rilnav.train("ril", SMALL, demos=small_demos, seed=0, algo_config=MLP_RIL)
    assert all(torch.equal(a, b) for a, b in zip(policy.gate.state_dict().values(), again.gate.state_dict().values(),
                                                 strict=True))


def test_the_mlp_gate_round_trips_through_the_run_directory(mlp_run):
    policy, run_dir = mlp_run
    loaded = rilnav.load(run_dir)
    obs = _observations(200)
    assert loaded.gate.hidden == (16,) and np.array_equal(loaded.weights(obs), policy.weights(obs))
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert math.isclose(loaded.temperature, policy.temperature)
