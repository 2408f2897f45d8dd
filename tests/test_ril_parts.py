"""RIL over chosen parts (`ril-dqfd`, docs/algorithms.md "RIL over other parts"): its config refuses parts that
are not of their kind, it trains its RL part with DQfD (or reuses a given one) and saves and loads as RIL does,
and a comparison plays its parts and the oracle between them beside RIL's."""

import json

import numpy as np
import pytest
import torch

import rilnav
from rilnav.agents import registry
from rilnav.agents.api import load
from rilnav.agents.base.run_dir import CONFIG_FILE
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqfd import DQfDConfig, DQfDPolicy
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.parts import RILPartsConfig, RILPartsPolicy
from rilnav.agents.ril.ril import RILConfig
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import collect_demonstrations
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_DQN = DQNConfig(episodes=60, learning_starts=100, batch_size=32, check_learning=False)
TINY_GATE = GateConfig(generations=1, population=4, elites=2, train_maps=20, rounds=1, states=40, rollouts=2,
                       selection_maps=20)
TINY = RILPartsConfig(dqn=TINY_DQN, bc=BCConfig(check_learning=False), fine_tune_episodes=0, dagger_rounds=1,
                      dagger_maps=20, gate=TINY_GATE)


@pytest.fixture(scope="module")
def demos():
    return collect_demonstrations(SMALL, 150, seed=0)


@pytest.fixture(scope="module")
def run(demos, tmp_path_factory):
    policy = rilnav.train("ril-dqfd", SMALL, demos=demos, seed=0, algo_config=TINY)
    return policy, policy.save(tmp_path_factory.mktemp("ril-dqfd") / "run")


@pytest.mark.parametrize("fields, message", [
    ({"rl_part": "il"}, r"^rl_part='il' is not a DQN-family learner RIL can use as its part: allowed rl, dqfd, sqil$"),
    ({"rl_part": "threshold"}, "rl_part='threshold' is not a DQN-family learner"),
    ({"il_part": "rl"}, r"^il_part='rl' is not an imitation learner RIL can use as its part: allowed il, dagger$"),
    ({"rl_part": 3}, "rl_part=3 is not"),
    ({"variant": "guided"}, "does not apply to rl_part='dqfd'"),
])
def test_a_part_that_is_not_of_its_kind_is_refused_naming_the_allowed(fields, message):
    with pytest.raises(ValueError, match=message):
        RILPartsConfig(**fields)


def test_its_parts_are_their_learners_comparison_configs_and_the_paper_ril_is_unchanged():
    config = RILPartsConfig(dqn=TINY_DQN)
    rl, il = config.part_configs()
    assert rl == DQfDConfig(dqn=TINY_DQN) and il == config.bc
    assert config.run_dqn == DQfDConfig(dqn=TINY_DQN).run_dqn and config.run_dqn.n_step == 10
    assert RILPartsConfig.matched(RILConfig(dqn=TINY_DQN, dagger_rounds=1)) == RILPartsConfig(dqn=TINY_DQN,
                                                                                            dagger_rounds=1)
    assert "rl_part" not in RILConfig().to_dict()  # `ril` is the paper's RIL, its config as before
    assert registry.get("ril").config_type is RILConfig


def test_it_is_an_integration_with_parts_that_compare_runs_only_when_named():
    assert registry.integrations_with_parts() == ("ril-dqfd", "ibrl-switch")
    assert "ril-dqfd" in registry.learners() and "ril-dqfd" not in registry.default_learners()
    assert registry.default_learners() == tuple(name for name in registry.learners()
                                                if name not in ("ril-dqfd", "advantage-weighted", "ibrl-switch"))


def test_it_trains_its_rl_part_with_dqfd_and_round_trips(run):
    policy, run_dir = run
    assert isinstance(policy, RILPartsPolicy) and policy.algo == "ril-dqfd"
    assert isinstance(policy.rl, DQfDPolicy)  # (not fine-tuned here: fine_tune_episodes=0)
    assert policy.metrics["dagger_transitions"] and set(policy.metrics["validation_after"]) >= {"gate", "fixed_0.5"}
    assert policy.rl.metrics["pretrain_updates"] > 0  # DQfD's pre-training on the demonstrations ran
    loaded = load(run_dir)
    assert isinstance(loaded, RILPartsPolicy)
    observations = core.observe(core.reset(SMALL.config, validation_seeds(200)))
    assert np.array_equal(loaded.act(observations), policy.act(observations))
    assert np.array_equal(loaded.weights(observations), policy.weights(observations))
    for ours, theirs in ((policy.rl.network, loaded.rl.network), (policy.gate, loaded.gate)):
        for a, b in zip(ours.state_dict().values(), theirs.state_dict().values(), strict=True):
            assert torch.equal(a, b)
    saved = json.loads((run_dir / CONFIG_FILE).read_text())["algo_config"]
    assert RILPartsConfig.from_dict(saved) == TINY


def test_a_given_rl_part_is_used_as_it_is(demos):
    given = rilnav.train("dqfd", SMALL, demos=demos, seed=0, algo_config=DQfDConfig(dqn=TINY_DQN))
    before = {key: value.clone() for key, value in given.network.state_dict().items()}
    policy = rilnav.train("ril-dqfd", SMALL, demos=demos, seed=0, algo_config=TINY, parts={"dqfd": given})
    assert policy.rl is given and policy.metrics["rl"] == {}  # (RIL's log of its own RL training: none)
    assert all(torch.equal(before[key], value) for key, value in given.network.state_dict().items())


def test_a_bad_part_from_the_command_line_is_one_line_exit_2_and_nothing_written(tmp_path, cli):
    result = cli("train", "ril-dqfd", "--set", "rl_part=il", "--episodes", "5", "--out", str(tmp_path / "run"))
    assert result.returncode == 2 and "rl_part='il' is not a DQN-family learner" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def test_compare_plays_its_parts_and_the_oracle_between_them(tmp_path):
    from rilnav.experiments.compare import CompareConfig, run_compare, write_outputs

    config = CompareConfig.for_quick(algos=("il", "dqfd", "ril-dqfd"), episodes=60, num_demos=60, test_maps=30,
                                     workers=1, check_learning=False, gate_study=True)
    assert config.trained == ("il", "dqfd", "ril-dqfd")
    document = run_compare(SMALL, config, tmp_path)
    row = document["per_seed"][0]
    assert {"ril-dqfd_rl_part", "ril-dqfd_il_part", "ril-dqfd_fixed_0.5", "ril-dqfd_oracle"} <= set(row["ablations"])
    assert len(row["outcomes"]["ril-dqfd_rl_part"]["steps"]) == 30  # on the test maps every policy plays
    assert len(row["outcomes"]["ril-dqfd_oracle"]["steps"]) == 30 and "ril-dqfd_oracle" in row  # (its log)
    gate = document["gates_of_parts"]["ril-dqfd"]
    assert gate["best_fixed"].startswith("ril-dqfd_") and "headroom" in gate
    assert set(document["switching"]) == {"ril-dqfd"} and set(row["switching"]) == {"ril-dqfd"}
    levels = document["switching"]["ril-dqfd"]["rl_share"]
    assert levels and all(0.0 <= level["mean"] <= 1.0 for level in levels.values())
    text = write_outputs(document, tmp_path)["markdown"].read_text()
    assert "RIL over DQfD takes RL's action at" in text
    assert "Between RIL over DQfD's parts, the oracle's headroom is" in text
    assert "RIL over DQfD's oracle gate" in text


class _Interrupt(Exception):
    pass


@pytest.mark.slow
def test_a_resumed_run_equals_the_uninterrupted_one(demos, tmp_path):
    """Its DQfD part resumes from the checkpoint (pre-training is not redone); the later phases are redone."""
    from rilnav.agents.dqn.training_checkpoint import CHECKPOINT_FILE, Checkpointer, load_checkpoint

    config = RILPartsConfig(dqn=DQNConfig(episodes=70, learning_starts=100, batch_size=32, check_learning=False),
                            bc=BCConfig(check_learning=False), fine_tune_episodes=10, dagger_rounds=1, dagger_maps=20,
                            gate=TINY_GATE)
    whole = rilnav.train("ril-dqfd", SMALL, demos=demos, seed=3, algo_config=config)
    saver = Checkpointer(tmp_path / CHECKPOINT_FILE, SMALL, config.run_dqn, 3, job={"algo": "ril-dqfd"})

    def stop_at_30(log):
        if log.episodes >= 30:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        rilnav.train("ril-dqfd", SMALL, demos=demos, seed=3, algo_config=config, callback=stop_at_30, on_step=saver)
    saver.save()
    _, _, _, run = load_checkpoint(tmp_path / CHECKPOINT_FILE)
    assert 30 <= run.log.episodes < 70
    resumed = rilnav.train("ril-dqfd", SMALL, demos=demos, seed=3, algo_config=config, run=run)
    for a, b in ((whole.rl.network, resumed.rl.network), (whole.il.network, resumed.il.network),
                 (whole.gate, resumed.gate)):
        assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
