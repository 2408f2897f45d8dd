"""The integration module and RIL: the gate's range and gradients, the mixture's limits, gate training that
improves validation return, both RIL variants end to end, guidance, and the RIL run directory."""

import json

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.api import load
from rilnav.agents.base.networks import POLICY_HIDDEN, Q_HIDDEN, QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.base.run_dir import CONFIG_FILE, CheckpointError
from rilnav.agents.bc.bc import BCConfig, train_bc
from rilnav.agents.dqn.dqn import DQNConfig, Guidance, train_dqn
from rilnav.agents.integration.gate import Gate, IntegratedPolicy, mixture
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_fit import train_gate
from rilnav.agents.ril.ril import RILConfig, RILPolicy
from rilnav.env import core
from rilnav.expert.collect import collect_demonstrations
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_GATE = GateConfig(generations=2, population=6, elites=2, train_maps=48, selection_maps=64, rounds=2, states=100,
                       rollouts=2)
TINY_RIL = RILConfig(dqn=DQNConfig(episodes=60, learning_starts=200, batch_size=32), fine_tune_episodes=20,
                     dagger_rounds=1, dagger_maps=40, gate=TINY_GATE)


@pytest.fixture(scope="module")
def demos():
    return collect_demonstrations(SMALL, 300, seed=0)


@pytest.fixture(scope="module")
def good_and_random(demos):
    """A behaviour-cloned policy (good) and an untrained network (bad), both with scores and features."""
    network, _ = train_bc(demos, BCConfig(), seed=0)
    good = BCPolicy(network, SMALL, {}, 0)
    torch.manual_seed(1)
    bad = DQNPolicy(QNetwork(SMALL), SMALL, {}, 0)
    return good, bad


def _observations(n=300):
    return core.observe(core.reset(SMALL.config, validation_seeds(n)))


def test_gate_output_is_strictly_between_zero_and_one(good_and_random):
    good, bad = good_and_random
    gate = Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1])
    torch.nn.init.normal_(gate.linear.weight, std=0.5)
    obs = _observations()
    w = IntegratedPolicy(bad, good, gate, 0.05).weights(obs)
    assert w.shape == (len(obs),) and np.all(w > 0) and np.all(w < 1) and w.std() > 0


def test_w_one_is_the_rl_policy_and_w_zero_the_il_policy_exactly(good_and_random):
    good, bad = good_and_random
    obs = _observations(500)
    for bias, rl_side in ((100.0, True), (-100.0, False)):
        gate = Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1])
        torch.nn.init.constant_(gate.linear.bias, bias)  # sigmoid(+-100) is exactly 1 or 0 in float32
        policy = IntegratedPolicy(bad, good, gate, 0.05)
        assert np.all(policy.weights(obs) == (1.0 if rl_side else 0.0))
        expected = bad.act(obs) if rl_side else good.act(obs)
        assert np.array_equal(policy.act(obs), expected)
    assert not np.array_equal(bad.act(obs), good.act(obs))  # the two limits really differ
    for weight, side in ((1.0, bad), (0.0, good)):
        mixed = IntegratedPolicy(bad, good, Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), 0.05, weight)
        assert np.array_equal(mixed.act(obs), side.act(obs))


def test_mixture_is_a_distribution():
    w = torch.tensor([0.0, 0.3, 1.0])
    pi = mixture(w, torch.randn(3, 4), torch.randn(3, 4), 0.1)
    assert torch.allclose(pi.sum(dim=1), torch.ones(3)) and bool((pi >= 0).all())


def _harmful_rl_setup(good_and_random):
    """An untrained RL side made sharp (tau 0.002): at w = 0.5 it overrides the good IL side and costs return."""
    good, bad = good_and_random
    return IntegratedPolicy(bad, good, Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), 0.002)


def test_gate_fitting_changes_only_w_and_b(good_and_random):
    policy = _harmful_rl_setup(good_and_random)
    networks = [policy.rl.network, policy.il.network]
    frozen = [{name: t.detach().clone() for name, t in net.named_parameters()} for net in networks]
    for net in networks:
        for parameter in net.parameters():
            parameter.requires_grad_(True)
            parameter.grad = None  # BC training leaves its last gradients behind
    config = GateConfig(method="cem", generations=2, population=6, elites=2, train_maps=32, selection_maps=64,
                        temperature=0.002)
    log = train_gate(policy, SMALL, validation_seeds(32), validation_seeds(64, 1000), config, seed=0)
    for net, before in zip(networks, frozen, strict=True):
        for name, t in net.named_parameters():
            assert torch.equal(t, before[name]) and t.grad is None, name
    assert log.kept == "fitted"
    assert policy.gate.linear.weight.abs().sum() > 0 and policy.gate.linear.bias.item() != 0.0
    assert [name for name, _ in policy.gate.named_parameters()] == ["linear.weight", "linear.bias"]


def test_gate_fitting_improves_the_return_on_held_out_validation_maps(good_and_random):
    policy = _harmful_rl_setup(good_and_random)
    config = GateConfig(method="cem", generations=4, population=12, elites=3, train_maps=128, selection_maps=200,
                        temperature=0.002)
    log = train_gate(policy, SMALL, validation_seeds(128), validation_seeds(200, 10_000), config, seed=0)
    assert log.kept == "fitted"
    assert log.selection_return["fitted"] > log.selection_return["untrained"] + 0.2, log.selection_return
    assert log.references["gate"]["average_reward"] > log.references["fixed_0.5"]["average_reward"] + 0.2
    assert log.best_return[-1] >= log.best_return[0] and log.best_return[-1] > log.mean_return[0]
    assert policy.weights(_observations()).mean() < 0.5  # it learnt to lean on the IL side


def test_a_fitted_gate_that_does_not_help_on_held_out_maps_is_not_kept(good_and_random):
    """With one map to fit on, whatever CEM finds is noise; the untrained gate stays unless it loses."""
    good, bad = good_and_random
    policy = IntegratedPolicy(bad, good, Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), 0.05)
    config = GateConfig(method="cem", generations=1, population=4, elites=1, train_maps=1, selection_maps=100)
    log = train_gate(policy, SMALL, validation_seeds(1), validation_seeds(100, 5000), config, seed=0)
    untrained = log.kept == "untrained"
    assert untrained == (log.selection_return["fitted"] <= log.selection_return["untrained"])
    if untrained:
        assert policy.gate.linear.weight.abs().sum() == 0 and policy.gate.linear.bias.item() == 0.0


def test_demonstration_transitions_chain_and_end(demos):
    obs, actions, rewards, next_obs, terminated = demos.transitions()
    starts = demos.episode_starts
    last = np.append(starts[1:], demos.n_transitions) - 1
    assert np.array_equal(next_obs[starts[1] - 1], demos.final_observations[0])
    assert np.array_equal(next_obs[0], obs[1]) or demos.episode_lengths[0] == 1
    assert terminated.sum() == (demos.episode_success | demos.episode_collision).sum()
    assert np.all(terminated[last] == demos.episode_success) and not terminated[np.setdiff1d(np.arange(len(obs)),
                                                                                                 last)].any()


class CountingPolicy:
    """Always action 3, counting its calls: shows the guide is asked while its probability is above zero."""

    def __init__(self):
        self.calls = 0

    def act(self, observations):
        self.calls += 1
        return np.full(len(observations), 3)


def test_guidance_asks_the_guide_while_it_decays_and_prefills_the_buffer(demos):
    guide = CountingPolicy()
    config = DQNConfig(episodes=None, iterations=50, learning_starts=10_000, batch_size=16, num_envs=4)
    guidance = Guidance(guide, start=1.0, decay_steps=40, prefill=demos.transitions())
    _, log = train_dqn(SMALL, config, seed=0, guidance=guidance)
    assert log.updates == 50  # the prefilled demonstrations passed learning_starts: updates began at once
    assert 10 <= guide.calls < 20  # asked on every step while fewer than 40 transitions were collected
    assert Guidance(None).probability(0) == 0.0 and Guidance(guide, 0.5, 10).probability(5) == 0.25


def test_unguided_training_is_unchanged_by_the_guidance_code():
    config = DQNConfig(episodes=None, iterations=40, learning_starts=64, batch_size=16)
    plain, _ = train_dqn(SMALL, config, seed=5)
    off, _ = train_dqn(SMALL, config, seed=5, guidance=Guidance(CountingPolicy(), start=0.0))
    for a, b in zip(plain.state_dict().values(), off.state_dict().values(), strict=True):
        assert torch.equal(a, b)


@pytest.fixture(scope="module", params=["paper", "guided"])
def ril_run(request, demos, tmp_path_factory):
    from dataclasses import replace

    policy = rilnav.train("ril", SMALL, demos=demos, seed=0, algo_config=replace(TINY_RIL, variant=request.param))
    return policy, policy.save(tmp_path_factory.mktemp(f"ril-{request.param}") / "run")


def test_ril_trains_end_to_end_and_records_what_it_did(ril_run):
    policy, _ = ril_run
    metrics = policy.metrics
    assert isinstance(policy, RILPolicy) and metrics["variant"] == policy.algo_config["variant"]
    assert set(metrics["validation_before"]) == {"rl", "il"}
    assert set(metrics["validation_after"]) == {"rl", "il", "fixed_0.5", "gate"}
    assert metrics["dagger_transitions"] and metrics["dagger_transitions"][0] > 40
    after = metrics["validation_after"]
    assert after["gate"]["average_reward"] >= after["fixed_0.5"]["average_reward"]  # w = 0.5 is never lost
    assert metrics["gate_training"]["kept"] in ("fitted", "untrained")
    assert rilnav.evaluate(policy, SMALL, n_maps=100).success_rate > 0.5


def test_ril_run_directory_round_trips(ril_run):
    policy, run_dir = ril_run
    loaded = load(run_dir)
    assert isinstance(loaded, RILPolicy) and loaded.temperature == policy.temperature
    for ours, theirs in ((policy.rl.network, loaded.rl.network), (policy.il.network, loaded.il.network),
                         (policy.gate, loaded.gate)):
        for (name, a), (_, b) in zip(ours.state_dict().items(), theirs.state_dict().items(), strict=True):
            assert torch.equal(a, b), name
    obs = _observations(200)
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert np.array_equal(loaded.weights(obs), policy.weights(obs))
    assert RILConfig.from_dict(json.loads((run_dir / CONFIG_FILE).read_text())["algo_config"]) == policy_config(policy)


def policy_config(policy):
    return RILConfig.from_dict(policy.algo_config)


def test_a_ril_run_missing_its_gate_is_refused(ril_run, tmp_path):
    from safetensors.torch import load_file, save_file

    _, run_dir = ril_run
    broken = tmp_path / "run"
    broken.mkdir()
    for path in run_dir.iterdir():
        (broken / path.name).write_bytes(path.read_bytes())
    tensors = {k: v for k, v in load_file(broken / "model.safetensors").items() if not k.startswith("gate.")}
    save_file(tensors, broken / "model.safetensors")
    with pytest.raises(CheckpointError, match="missing"):
        load(broken)


@pytest.mark.parametrize("fields, name", [({"variant": "both"}, "variant"), ({"dagger_maps": 0}, "dagger_maps"),
                                          ({"fine_tune_episodes": -1}, "fine_tune_episodes"),
                                          ({"guide_start": 2.0}, "guide_start")])
def test_ril_config_names_the_bad_field(fields, name):
    with pytest.raises(ValueError, match=name):
        RILConfig(**fields)


def test_guided_variant_refuses_a_pretrained_rl(demos, good_and_random):
    from rilnav.agents.ril.ril import train_ril_policy

    _, bad = good_and_random
    with pytest.raises(ValueError, match="guided"):
        train_ril_policy(SMALL, RILConfig(variant="guided"), demos, 0, torch.device("cpu"), rl=bad)


def test_il_network_of_the_baseline_is_not_modified_by_ril(demos):
    from rilnav.agents.ril.ril import train_ril_policy

    network, _ = train_bc(demos, BCConfig(max_epochs=3, check_learning=False), seed=0)
    il = BCPolicy(network, SMALL, {}, 0)
    before = {k: v.clone() for k, v in network.state_dict().items()}
    train_ril_policy(SMALL, TINY_RIL, demos, 0, torch.device("cpu"), il=il)
    assert all(torch.equal(before[k], v) for k, v in network.state_dict().items())


def test_sampling_follows_the_mixture(good_and_random):
    good, bad = good_and_random
    policy = IntegratedPolicy(bad, good, Gate(Q_HIDDEN[-1] + POLICY_HIDDEN[-1]), 0.05)
    obs = np.repeat(_observations(1), 4000, axis=0)
    counts = np.bincount(policy.sample(obs, np.random.default_rng(0)), minlength=4) / len(obs)
    assert np.allclose(counts, policy.probabilities(obs[:1]).numpy()[0], atol=0.03)
