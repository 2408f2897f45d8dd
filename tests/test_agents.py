"""Learning modules: DQN learns, tabular Q-learning finds the shortest path, BC imitates the expert,
training is reproducible, configs are validated."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.base.networks import GridEncoder, PolicyNetwork, QNetwork
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.bc.bc import BCConfig, accuracy, train_bc
from rilnav.agents.dqn.dqn import DQNConfig, epsilon_at, train_dqn
from rilnav.agents.dqn.replay import NStepReturns, ReplayBuffer
from rilnav.agents.tabular.qtable import QTableConfig, TablePolicy, train_qtable
from rilnav.env import core
from rilnav.evaluate import evaluate
from rilnav.expert.collect import collect_demonstrations
from rilnav.policy import RandomPolicy
from rilnav.worlds import as_world

torch.set_num_threads(1)
EGO = as_world(GridNavConfig(obs_mode="egocentric"))
SMALL = as_world(GridNavConfig(height=5, width=5, n_obstacles=2, n_agents=1, obs_mode="egocentric", max_steps=30))
MAZE = "A..X.....\n.X.X.XXX.\n.X...X...\n.XXX.X.X.\n.....X.XG"


def test_dqn_beats_a_random_policy_on_a_small_world():
    config = DQNConfig(episodes=None, iterations=1500, learning_starts=200, epsilon_decay_steps=1500)
    network, log = train_dqn(SMALL, config, seed=0)
    policy = DQNPolicy(network, SMALL, config.to_dict(), 0)
    learned = evaluate(policy, SMALL, n_maps=300)
    random = evaluate(RandomPolicy(0), SMALL, n_maps=300)
    assert log.updates == 1500
    assert learned.success_rate > random.success_rate + 0.3, (learned, random)


def test_training_twice_with_the_same_seed_gives_identical_weights():
    config = DQNConfig(episodes=None, iterations=60, learning_starts=64, batch_size=32)
    first, _ = train_dqn(SMALL, config, seed=3)
    second, _ = train_dqn(SMALL, config, seed=3)
    other, _ = train_dqn(SMALL, config, seed=4)
    for a, b in zip(first.state_dict().values(), second.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert not all(torch.equal(a, b) for a, b in zip(first.state_dict().values(), other.state_dict().values(),
                                                       strict=True))


def test_the_episode_budget_stops_training():
    _, log = train_dqn(SMALL, DQNConfig(episodes=40, learning_starts=50, batch_size=16), seed=0)
    assert 40 <= log.episodes < 40 + DQNConfig().num_envs


def test_epsilon_decays_over_a_fixed_number_of_transitions():
    config = DQNConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay_steps=100)
    assert epsilon_at(config, 0) == 1.0 and epsilon_at(config, 50) == pytest.approx(0.55)
    assert epsilon_at(config, 100) == pytest.approx(0.1) and epsilon_at(config, 10_000) == pytest.approx(0.1)


def test_exploration_fraction_decays_epsilon_over_that_share_of_the_env_step_budget():
    config = DQNConfig(episodes=None, env_steps=1_000, exploration_fraction=0.2, epsilon_end=0.1,
                       epsilon_decay_steps=10)  # the fraction takes the place of the fixed count
    assert epsilon_at(config, 100) == pytest.approx(0.55) and epsilon_at(config, 200) == pytest.approx(0.1)
    assert epsilon_at(replace(config, env_steps=4_000), 400) == pytest.approx(0.55)  # it scales with the budget
    with pytest.raises(ValueError, match="exploration_fraction=0.2 is a share of the env_steps budget"):
        DQNConfig(exploration_fraction=0.2)
    for bad in (0.0, 1.5, "0.1"):
        with pytest.raises(ValueError, match=r"exploration_fraction=.* must be a number in \(0, 1\]"):
            DQNConfig(env_steps=100, exploration_fraction=bad)


def test_snapshots_refuse_a_schedule_that_depends_on_the_budget():
    from rilnav.agents.dqn.dqn import Snapshots

    config = DQNConfig(episodes=None, env_steps=200, exploration_fraction=0.5, learning_starts=50, batch_size=16)
    with pytest.raises(ValueError, match="snapshots need a schedule that does not depend on the total budget"):
        train_dqn(SMALL, config, seed=0, snapshots=Snapshots("transitions", (100, 200)))


def test_rils_fine_tuning_keeps_its_constant_epsilon_under_an_exploration_fraction():
    from rilnav.agents.ril.ril import RILConfig, fine_tuning

    dqn = DQNConfig(episodes=None, env_steps=5_000, exploration_fraction=0.25)
    tuned = fine_tuning(RILConfig(dqn=dqn))
    assert tuned.env_steps is None and tuned.exploration_fraction is None
    assert epsilon_at(tuned, 0) == epsilon_at(tuned, 10_000) == RILConfig().fine_tune_epsilon


@pytest.mark.parametrize("fields, name", [({"episodes": 0}, "episodes"), ({"episodes": None}, "budget"),
                                          ({"gamma": 1.5}, "gamma"), ({"num_envs": 0}, "num_envs"),
                                          ({"learning_rate": -1}, "learning_rate"), ({"n_step": 0}, "n_step"),
                                          ({"target_tau": 2.0}, "target_tau")])
def test_dqn_config_rejects_bad_values(fields, name):
    with pytest.raises(ValueError, match=name):
        DQNConfig(**fields)


def test_replay_buffer_is_a_ring():
    buffer = ReplayBuffer(4, (2,), np.dtype(np.uint8))
    for step in range(3):
        obs = np.full((2, 2), step, dtype=np.uint8)
        buffer.add(obs, np.array([step, step]), np.zeros(2), obs, np.ones(2))
    assert buffer.size == 4 and buffer.actions.tolist() == [2, 2, 1, 1]  # the third batch overwrote the first
    assert buffer.obs.dtype == np.uint8


def test_n_step_returns_sum_discounted_rewards_and_stop_at_termination():
    n_step = NStepReturns(n=3, gamma=0.5, num_envs=1)
    obs = [np.array([[float(t)]]) for t in range(5)]
    out = [n_step.push(obs[t], np.array([t]), np.array([1.0]), obs[t + 1], np.array([t == 3]),
                       np.array([t == 3])) for t in range(4)]
    assert out[0] is None and out[1] is None
    first_obs, first_action, ret, next_obs, discount = out[2]
    assert first_action.tolist() == [0] and ret[0] == pytest.approx(1.75) and discount[0] == pytest.approx(0.125)
    assert next_obs[0, 0] == 3.0
    # The episode ends at t = 3: the three pending transitions are flushed, none bootstraps.
    assert out[3][1].tolist() == [1, 2, 3] and out[3][4].tolist() == [0.0, 0.0, 0.0]
    assert out[3][2].tolist() == pytest.approx([1.75, 1.5, 1.0])


def test_tabular_q_learning_finds_the_shortest_path():
    world = GridNavConfig(layout=MAZE)
    table = train_qtable(world, QTableConfig(episodes=400), seed=0)
    result = evaluate(TablePolicy(table, as_world(world), {}, 0), world, n_maps=3)
    assert result.success_rate == 1.0 and result.time_to_goal_steps == 16  # the BFS distance A -> G


def test_qtable_refuses_worlds_it_cannot_represent():
    with pytest.raises(ValueError, match="fixed text map"):
        train_qtable(GridNavConfig(), QTableConfig())
    with pytest.raises(ValueError, match="moving agents"):
        train_qtable(GridNavConfig(layout="A.o.G"), QTableConfig())


@pytest.mark.parametrize("loss", ["mse", "cross_entropy"])
def test_bc_matches_the_expert_on_held_out_demonstrations(loss):
    train_demos = collect_demonstrations(EGO, 400, seed=0)
    held_out = collect_demonstrations(EGO, 100, seed=1)
    network, log = train_bc(train_demos, BCConfig(loss=loss, max_epochs=25), seed=0)
    assert accuracy(network, held_out.observations, held_out.actions, torch.device("cpu")) > 0.8
    assert log.best_epoch >= 0 and len(log.validation_accuracy) == len(log.train_loss)


def test_bc_iterations_cap_the_updates():
    demos = collect_demonstrations(EGO, 50, seed=0)
    _, log = train_bc(demos, BCConfig(batch_size=32, min_gain=0), seed=0, max_updates=5)  # (too few to learn)
    assert log.samples_seen == 5 * 32


@pytest.mark.parametrize("fields, name", [({"loss": "hinge"}, "loss"), ({"batch_size": 0}, "batch_size"),
                                          ({"validation_fraction": 1.0}, "validation_fraction")])
def test_bc_config_rejects_bad_values(fields, name):
    with pytest.raises(ValueError, match=name):
        BCConfig(**fields)


def test_grid_encoder_recentres_on_the_agent():
    world = GridNavConfig(layout="A...\n.X.o\n...G")
    window = GridEncoder(3, 4).recentre(torch.as_tensor(core.observe(core.reset(world, [0]))))
    assert window.shape == (1, 3, 5, 7)
    assert window[0, 0, :2].eq(1).all() and window[0, 0, 2:, :3].eq(1).all()  # outside reads as obstacle
    assert window[0, 0, 3, 4] == 1 and window[0, 2, 4, 6] == 1 and window[0, 1, 3, 6] == 1


@pytest.mark.parametrize("obs_mode", ["grid", "egocentric"])
def test_networks_expose_features_and_act_on_a_batch_of_500_in_one_pass(obs_mode):
    world = GridNavConfig(obs_mode=obs_mode)
    obs = torch.as_tensor(core.observe(core.reset(world, np.arange(500))))
    for network in (QNetwork(as_world(world)), PolicyNetwork(as_world(world))):
        assert network(obs).shape == (500, 4) and network.features(obs).shape == (500, network.hidden[-1])


@pytest.mark.parametrize("algo, kwargs, message", [
    ("rl", {"config": {}}, "world must be a GridNavConfig, a World or a registered env id, got dict"),
    ("rl", {"episodes": 0}, "episodes=0 must be an integer >= 1"),
    ("rl", {"iterations": "5"}, "iterations='5' must be an integer >= 1"),
    ("rl", {"seed": 1.5}, "seed=1.5 is out of range"),
    ("rl", {"seed": 2**16}, "seed=65536 is out of range: allowed integers 0..65535"),
    ("rl", {"algo_config": BCConfig()}, "algo_config for rl must be a DQNConfig, got BCConfig"),
    ("il", {"algo_config": {"lr": 1}}, "algo_config for il must be a BCConfig, got dict"),
    ("rl", {"num_demos": 10}, "num_demos does not apply to rl"),
    ("il", {"episodes": 5}, "episodes does not apply to il"),
    ("il", {"iterations": 0}, "iterations=0 must be an integer >= 1"),
    ("il", {"demos": "demos.npz"}, "demos must be Demonstrations"),
    ("qtable", {"iterations": 5}, "iterations does not apply to qtable"),
])
def test_rilnav_train_refuses_bad_or_inapplicable_arguments_naming_them(algo, kwargs, message):
    config = kwargs.pop("config", EGO)
    with pytest.raises(ValueError, match=message):
        rilnav.train(algo, config, **kwargs)


def test_policies_and_evaluate_refuse_what_they_cannot_use():
    policy = rilnav.train("il", EGO, num_demos=20, iterations=5, algo_config=BCConfig(check_learning=False))
    with pytest.raises(ValueError, match=r"shape \(B, 77\) .* got \(77,\) \(one observation: pass obs\[None\]\)"):
        policy.act(np.zeros(77, dtype=np.float32))
    with pytest.raises(ValueError,
                       match=r"the policy takes egocentric observations of shape \(77,\), the world gives grid"):
        evaluate(policy, GridNavConfig(), n_maps=5)
    with pytest.raises(ValueError, match="n_maps=2.5 must be an integer >= 1"):
        evaluate(policy, EGO, n_maps=2.5)
    with pytest.raises(ValueError, match="seeds must be >= 0"):
        evaluate(policy, EGO, test_seeds=[-1])
    with pytest.raises(ValueError, match="policy must have act"):
        evaluate(None, EGO)


def test_rilnav_train_returns_policies_that_act_save_and_load(tmp_path):
    policy = rilnav.train("il", EGO, num_demos=60, seed=0)
    obs = core.observe(core.reset(EGO.config, np.arange(8)))
    assert policy.act(obs).shape == (8,)
    policy.save(tmp_path / "run")
    again = type(policy).load(tmp_path / "run")
    assert np.array_equal(again.act(obs), policy.act(obs))
    with pytest.raises(ValueError, match="algo"):
        rilnav.train("ppo", EGO)
    with pytest.raises(ValueError, match="cuda"):
        if not torch.cuda.is_available():
            rilnav.train("il", EGO, num_demos=10, device="cuda")
        else:
            raise ValueError("cuda available: nothing to check")


def test_the_td_target_is_double_dqns_unless_switched_to_the_original_max():
    from types import SimpleNamespace

    from rilnav.agents.dqn.dqn import td_targets

    online = torch.tensor([[[0.0, 5.0, 1.0]]])  # (seeds, batch, actions): the online net prefers action 1
    target = torch.tensor([[[3.0, 2.0, 4.0]]])  # the target net values action 1 at 2 and its best (2) at 4
    learner = SimpleNamespace(online=lambda obs: online, target=lambda obs: target)
    returns, discounts, obs = torch.tensor([[1.0]]), torch.tensor([[0.5]]), torch.zeros(1, 1, 1)
    assert td_targets(learner, returns, obs, discounts).item() == 1.0 + 0.5 * 2.0
    assert td_targets(learner, returns, obs, discounts, double=False).item() == 1.0 + 0.5 * 4.0


def test_a_dqn_without_double_q_trains_another_network_from_the_same_seed():
    common = {"episodes": 40, "learning_starts": 64, "batch_size": 16, "num_envs": 4, "check_learning": False}
    double, _ = train_dqn(SMALL, DQNConfig(**common), seed=1)
    original, log = train_dqn(SMALL, DQNConfig(**common, double_q=False), seed=1)
    assert log.updates > 0
    assert not all(torch.equal(a, b) for a, b in zip(double.state_dict().values(), original.state_dict().values(),
                                                      strict=True))
    with pytest.raises(ValueError, match="double_q"):
        DQNConfig(double_q="no")
