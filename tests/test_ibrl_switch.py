"""The IBRL-style switch: the lower-confidence-bound rule on hand-set head values and its limits, the critic's TD
target bootstrapping through the switch (not RL's argmax), a whole run (deterministic, distinct heads, its budget,
the demonstrations in replay), the run directory, bad input and the registry entry."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from rilnav.agents import registry
from rilnav.agents.api import load
from rilnav.agents.base.entry import Role
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.base.run_dir import CheckpointError
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.dqn.ensemble_critic import (CriticMember, critic_update, train_critic_ensemble,
                                               train_critic_ensembles)
from rilnav.agents.dqn.learner import initial_network, make_learner
from rilnav.agents.dqn.replay import ReplayBuffer
from rilnav.agents.integration.switch import CriticEnsemble, SwitchPolicy, advantage_bounds, switch_actions
from rilnav.agents.ril.ibrl_switch import SwitchConfig
from rilnav.env import core
from rilnav.seeds import validation_seeds
from rilnav import GridNavConfig
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
CRITIC = DQNConfig(episodes=40, learning_starts=100, batch_size=32, check_learning=False)
TINY = SwitchConfig(dqn=CRITIC, bc=BCConfig(check_learning=False), heads=3)

# Three heads' Q-values for three states (rows), four actions; IL's greedy action is 1 in every row.
HEADS = torch.tensor([[[2.0, 1.0, 0, 0], [2.0, 1.0, 0, 0], [1.0, 1.5, 0, 0]],
                      [[2.1, 1.0, 0, 0], [3.0, 0.0, 0, 0], [1.0, 0.5, 0, 0]],
                      [[1.9, 1.0, 0, 0], [1.0, 2.0, 0, 0], [1.0, 1.0, 0, 0]]])
IL = torch.tensor([[0.0, 5.0, 0, 0]] * 3)


def test_rl_acts_only_where_the_heads_agree_its_action_is_better():
    a_rl, a_il, bound = advantage_bounds(HEADS, IL, 1.0)
    assert a_rl.tolist() == [0, 0, 0] and a_il.tolist() == [1, 1, 1]
    # advantages of a_rl over a_il, row 0: 1.0, 1.1, 0.9 (sure); row 1: 1, 3, -1 (mean 1, spread 2);
    # row 2: a tie in the mean values (a_rl 0), -0.5, 0.5, 0
    assert bound[0].item() == pytest.approx(1.0 - 0.1) and bound[1].item() == pytest.approx(1.0 - 2.0)
    assert switch_actions(HEADS, IL, 1.0).tolist() == [0, 1, 1]


def test_its_limits_are_the_critics_greedy_policy_and_pure_il():
    assert switch_actions(HEADS, IL, 0.0).tolist() == [0, 0, 1]  # the mean advantage alone (row 2's is 0: IL)
    assert switch_actions(HEADS, IL, math.inf).tolist() == [1, 1, 1]
    one = HEADS[1:2]  # one head: no spread, RL wherever its own action is better
    assert switch_actions(one, IL, 100.0).tolist() == [0, 0, 0]


def test_the_critics_target_bootstraps_through_the_switch_not_rls_argmax():
    """With one transition in replay, the loss of the first update is the Huber loss against r + discount *
    Q_target,k(s', a') where a' is what `choose` picks at s' (here always action 3, never any head's argmax)."""
    obs = _observations(2)
    buffer = ReplayBuffer(10, SMALL.observation_shape, SMALL.observation_dtype)
    buffer.add(obs[:1], np.array([2]), np.array([0.5], np.float32), obs[1:], np.array([0.9], np.float32))
    networks = [initial_network(SMALL, CRITIC.hidden, seed) for seed in (1, 2)]
    learner = make_learner(networks, CRITIC.learning_rate, torch.device("cpu"))
    seen = []

    def choose(head_q, next_obs):
        seen.append(head_q.shape)
        return np.full(len(next_obs), 3)

    with torch.no_grad():
        q = [net(torch.as_tensor(obs[:1]))[0, 2] for net in networks]
        targets = [0.5 + 0.9 * net(torch.as_tensor(obs[1:]))[0, 3] for net in networks]
    expected = np.mean([torch.nn.functional.smooth_l1_loss(q_k, t_k).item() for q_k, t_k in zip(q, targets)])
    run = SimpleNamespace(buffer=buffer, rng=np.random.default_rng(0), member=CriticMember(0, choose))
    loss = critic_update(learner, [run], np.array([True]), CRITIC, 2, None, None)
    assert loss[0] == pytest.approx(expected, rel=1e-5)
    assert seen == [torch.Size([2, CRITIC.batch_size, SMALL.n_actions])]  # every head's values at the batch's s'


def test_seeds_trained_together_are_each_what_they_are_alone():
    """Two seeds' critics in one batched learner: each seed's heads and log equal its run alone (the budget in
    episodes, so the seeds stop at different steps and the group's masks are exercised)."""
    def choose(q, obs):
        return q.mean(dim=0).argmax(dim=1).numpy()

    together = train_critic_ensembles(SMALL, CRITIC, 2, [CriticMember(seed, choose) for seed in (0, 1)])
    for seed, (heads, log) in zip((0, 1), together, strict=True):
        alone, alone_log = train_critic_ensemble(SMALL, CRITIC, 2, seed, choose)
        assert (log.episodes, log.transitions, log.updates) == (alone_log.episodes, alone_log.transitions,
                                                                alone_log.updates)
        for a, b in zip(heads, alone, strict=True):
            assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())


def test_a_run_is_deterministic_with_distinct_heads_and_stops_at_its_budget(small_demos):
    def run():
        return train_critic_ensemble(SMALL, CRITIC, 3, 0, lambda q, obs: q.mean(dim=0).argmax(dim=1).numpy())

    (first, log), (again, _) = run(), run()
    assert log.episodes >= CRITIC.episodes and log.updates > 0
    for a, b in zip(first, again, strict=True):
        assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
    head_weights = [next(iter(head.state_dict().values())) for head in first]
    assert not torch.equal(head_weights[0], head_weights[1])


def test_the_entry_reuses_the_il_part_and_fills_replay_with_the_demonstrations(small_demos, good_and_bad):
    import rilnav

    il, _ = good_and_bad
    policy = rilnav.train("ibrl-switch", SMALL, demos=small_demos, algo_config=TINY, parts={"il": il})
    assert policy.il is il and len(policy.rl.heads) == 3
    assert policy.metrics["il_reused"] and policy.metrics["demonstration_transitions"] > 0
    assert policy.metrics["episodes"] >= CRITIC.episodes
    actions = policy.act(_observations(200))
    assert actions.shape == (200,) and set(actions.tolist()) <= set(range(SMALL.n_actions))


@pytest.mark.parametrize("confidence", [1.0, math.inf])
def test_the_run_directory_round_trips_the_heads_beta_and_the_actions(good_and_bad, tmp_path, confidence):
    policy = _policy(good_and_bad, confidence)
    loaded = load(policy.save(tmp_path / "run"))
    assert type(loaded) is SwitchPolicy and loaded.confidence == confidence and len(loaded.rl.heads) == 2
    obs = _observations(200)
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert SwitchConfig.from_dict(loaded.algo_config) == TINY


def test_a_run_missing_a_head_or_beta_is_refused(good_and_bad, tmp_path):
    from safetensors.torch import load_file, save_file

    run_dir = _policy(good_and_bad, 1.0).save(tmp_path / "run")
    tensors = load_file(run_dir / "model.safetensors")
    save_file({k: v for k, v in tensors.items() if k != "confidence"}, run_dir / "model.safetensors")
    with pytest.raises(CheckpointError, match="confidence missing"):
        load(run_dir)
    save_file({k: v for k, v in tensors.items() if not k.startswith("critic.0.")}, run_dir / "model.safetensors")
    with pytest.raises(CheckpointError, match="heads"):
        load(run_dir)


@pytest.mark.parametrize("fields, message", [({"heads": 0}, "heads=0"), ({"confidence": -1.0}, "confidence=-1.0"),
                                             ({"confidence": float("nan")}, "confidence=nan")])
def test_a_bad_config_is_refused_naming_the_field(fields, message):
    with pytest.raises(ValueError, match=message):
        SwitchConfig(**fields)


def test_a_bad_value_from_the_command_line_is_one_line_exit_2_and_nothing_written(tmp_path, cli):
    result = cli("train", "ibrl-switch", "--set", "heads=0", "--episodes", "5", "--out", str(tmp_path / "run"))
    assert result.returncode == 2 and "heads=0" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def test_it_is_an_integration_compare_runs_only_when_named():
    entry = registry.get("ibrl-switch")
    assert entry.role is Role.INTEGRATION and not entry.by_default and entry.reuses == ("il",)
    assert "ibrl-switch" in registry.integrations() and "ibrl-switch" not in registry.default_learners()
    assert "ibrl-switch" in registry.integrations_with_parts()  # (its parts are its own, not RIL's)


def _policy(good_and_bad, confidence):
    il, _ = good_and_bad
    heads = [DQNPolicy(initial_network(SMALL, CRITIC.hidden, seed), SMALL, {}, 0) for seed in (3, 4)]
    assert isinstance(il, BCPolicy)
    return SwitchPolicy(CriticEnsemble(heads), il, confidence, SMALL, TINY.to_dict(), 0)


def _observations(n=300):
    return core.observe(core.reset(SMALL.config, validation_seeds(n)))


def test_compare_plays_its_parts_their_oracle_and_its_choice_by_crowding(tmp_path):
    from rilnav.experiments.compare import CompareConfig, run_compare, write_outputs

    config = CompareConfig.for_quick(algos=("il", "ibrl-switch"), episodes=40, num_demos=60, test_maps=30,
                                     workers=1, check_learning=False, gate_study=True)
    document = run_compare(SMALL, config, tmp_path)
    row = document["per_seed"][0]
    assert {"il", "ibrl-switch"} <= set(row["metrics"]) and len(row["outcomes"]["ibrl-switch"]["steps"]) == 30
    assert row["seconds"]["ibrl-switch"] > 0 and set(document["switching"]) == {"ibrl-switch"}
    levels = document["switching"]["ibrl-switch"]["rl_share"]
    assert levels and all(0.0 <= level["mean"] <= 1.0 for level in levels.values())
    parts = {"ibrl-switch_rl_part", "ibrl-switch_il_part", "ibrl-switch_fixed_0.5", "ibrl-switch_oracle"}
    assert parts <= set(row["ablations"]) and "ibrl-switch_oracle" in row  # its own parts, and the oracle's log
    gate = document["gates_of_parts"]["ibrl-switch"]
    assert gate["best_fixed"].startswith("ibrl-switch_") and "headroom" in gate
    text = write_outputs(document, tmp_path)["markdown"].read_text()
    assert "IBRL switch takes RL's action at" in text and "IBRL switch against the best fixed policy" in text
