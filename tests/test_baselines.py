"""The published baselines (DQfD, JSRL, SQIL, DAgger): each one's defining mechanism, then each as a registry
entry (train, save, load, resume, bad input)."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from rilnav.agents import registry
from rilnav.agents.api import load, train
from rilnav.agents.bc import dagger
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn import dqfd, jsrl, sqil
from rilnav.agents.dqn.dqn import DQNConfig, start_run, train_dqn
from rilnav.agents.dqn.replay import NStepReturns, demonstration_transitions
from rilnav.agents.dqn.training_checkpoint import CHECKPOINT_FILE, Checkpointer, load_checkpoint
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.ril import RILConfig
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import collect_demonstrations
from rilnav.worlds import as_world

SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_DQN = DQNConfig(episodes=60, learning_starts=100, batch_size=32, check_learning=False)


@pytest.fixture(scope="module")
def demos():
    return collect_demonstrations(SMALL, 60, seed=1)


def pairs_of(demos):
    """Every (observation bytes, action) pair of the demonstrations."""
    return {(o.tobytes(), int(a)) for o, a in zip(demos.observations, demos.actions, strict=True)}


# -- DQfD -------------------------------------------------------------------------------------------------


def test_the_margin_loss_is_zero_exactly_when_the_demonstrated_action_leads_by_the_margin():
    actions = torch.tensor([0, 1, 2, 3])
    q = torch.tensor([[1.8, 1.0, 1.0, 1.0],     # leads by exactly 0.8: zero
                      [0.0, 0.79, 0.0, 0.0],    # leads by 0.79: positive
                      [5.0, 5.0, 9.0, 8.2],     # leads by 0.8 over the best other: zero
                      [0.0, 0.0, 0.0, 0.0]])    # no lead: the margin itself
    loss = dqfd.margin_loss(q, actions, 0.8)
    assert torch.allclose(loss, torch.tensor([0.0, 0.01, 0.0, 0.8]), atol=1e-6)
    generator = torch.Generator().manual_seed(0)
    for _ in range(50):
        q = torch.randn(64, 4, generator=generator)
        a = torch.randint(0, 4, (64,), generator=generator)
        loss = dqfd.margin_loss(q, a, 0.8)
        others = q.clone()
        others[torch.arange(64), a] = -torch.inf
        leads = q[torch.arange(64), a] >= others.max(dim=1).values + 0.8
        assert torch.equal(loss <= 1e-7, leads) and (loss >= -1e-7).all()


def test_one_step_columns_are_each_transitions_first_step():
    accumulator = NStepReturns(3, 0.5, 1, one_step=True)
    obs = [np.full(2, i, dtype=np.float32) for i in range(5)]
    out = []
    for t in range(4):  # s0..s3 with rewards 1, 2, 3, 4; the episode terminates after s3's action
        done = t == 3
        got = accumulator.push(obs[t][None], np.array([t % 4]), np.array([t + 1.0]), obs[t + 1][None],
                               np.array([done]), np.array([done]))
        if got is not None:
            out += list(zip(*got, strict=True))
    assert len(out) == 4
    first = out[0]
    assert first[2] == pytest.approx(1 + 0.5 * 2 + 0.25 * 3) and first[4] == pytest.approx(0.125)  # 3-step
    assert (first[3] == obs[3]).all()
    assert first[5] == 1.0 and (first[6] == obs[1]).all() and first[7] == pytest.approx(0.5)  # its first step
    last = out[-1]
    assert last[5] == 4.0 and (last[6] == obs[4]).all() and last[7] == 0.0  # terminal: no bootstrap


def test_demonstration_transitions_keep_each_episodes_rewards_and_ends(demos):
    obs, actions, rewards, next_obs, terminated = demos.transitions()
    one = demonstration_transitions(demos, 1, 0.9)
    assert np.array_equal(one[0], obs) and np.array_equal(one[1], actions)
    assert np.allclose(one[2], rewards) and np.array_equal(one[3], next_obs)
    assert np.allclose(one[4], np.where(terminated, 0.0, 0.9))
    ten = demonstration_transitions(demos, 10, 0.9, one_step=True)
    assert np.array_equal(ten[0], obs) and np.allclose(ten[5], rewards) and np.array_equal(ten[6], next_obs)
    first = demos.episode_lengths[0]
    expected = sum(0.9 ** k * rewards[k] for k in range(min(10, first)))
    assert ten[2][0] == pytest.approx(expected, abs=1e-5)
    sqil_rows = demonstration_transitions(demos, 1, 0.9, reward=1.0)
    assert (sqil_rows[2] == 1.0).all()


def test_dqfd_batches_keep_demonstrations_observations_with_their_actions(demos):
    config = dqfd.DQfDConfig(dqn=TINY_DQN)
    columns = demonstration_transitions(demos, config.n_step, config.dqn.gamma, one_step=True)
    run = start_run(SMALL, config.run_dqn, 0, one_step=True)
    seen = []
    original = dqfd.dqfd_losses

    def spy(group, batch, demo_rows, config_):
        seen.append((batch, demo_rows))
        return original(group, batch, demo_rows, config_)

    dqfd.dqfd_losses = spy
    try:
        dqfd.dqfd_update(run.group, np.ones(1, bool), None, config=config, demos=[columns], demo_share=1.0)
    finally:
        dqfd.dqfd_losses = original
    batch, demo_rows = seen[0]
    assert demo_rows == 32
    known = pairs_of(demos)
    assert all((o.numpy().tobytes(), int(a)) in known for o, a in zip(batch[0][0], batch[1][0], strict=True))


def test_dqfd_pretraining_alone_clones_the_demonstrator(demos):
    world = as_world(SMALL)
    config = dqfd.DQfDConfig(dqn=TINY_DQN, pretrain_epochs=40)
    columns = demonstration_transitions(demos, config.n_step, config.dqn.gamma, one_step=True)
    run = start_run(world, config.run_dqn, 0, one_step=True)
    before = (run.q_net(torch.tensor(demos.observations)).argmax(1).numpy() == demos.actions).mean()
    dqfd.pretrain(run.group, config, [columns], world.symmetries())
    after = (run.q_net(torch.tensor(demos.observations)).argmax(1).numpy() == demos.actions).mean()
    assert run.extra["pretrain_updates"] == dqfd.pretrain_updates(config, len(columns[1])) > 0
    assert after > 0.8 > before + 0.3


# -- SQIL -------------------------------------------------------------------------------------------------


def test_sqil_rewards_demonstrations_with_one_and_its_own_transitions_with_zero(demos):
    config = sqil.SQILConfig(dqn=TINY_DQN)
    columns = demonstration_transitions(demos, 1, config.dqn.gamma, reward=sqil.DEMO_REWARD)
    run = start_run(SMALL, config.dqn, 0)
    _, _ = train_dqn(SMALL, DQNConfig(**{**TINY_DQN.to_dict(), "episodes": 20}), run=run)  # fill the agent's buffer
    assert run.buffer.size > 0 and (run.buffer.rewards[:run.buffer.size] != 0).any()  # the env's rewards are stored
    batch = sqil.sqil_batch(run, columns, 32, config.demo_share)
    assert (batch[2][:16] == 1.0).all() and (batch[2][16:] == 0.0).all()
    known = pairs_of(demos)
    assert all((o.tobytes(), int(a)) in known for o, a in zip(batch[0][:16], batch[1][:16], strict=True))


# -- JSRL -------------------------------------------------------------------------------------------------


def test_jsrl_horizons_step_down_to_zero():
    assert jsrl.horizons(7, 5) == [7, 6, 5, 3, 2, 0]
    assert jsrl.horizons(4, 5) == [4, 3, 2, 1, 0]
    assert jsrl.horizons(1, 3) == [1, 0]


def test_jsrl_steps_down_only_when_the_return_holds():
    run = start_run(SMALL, TINY_DQN, 0)
    curriculum = jsrl.Curriculum([8, 6, 4, 2, 0], eval_every=10, tolerance=0.05)
    curriculum.start(run)
    steps = []
    for episodes, mean_return in [(10, 0.50), (20, 0.40), (30, 0.46), (40, 0.70), (50, 0.60), (60, 0.66)]:
        assert not curriculum.due(run)
        run.log.episodes = episodes
        assert curriculum.due(run)
        steps.append(curriculum.record(run, mean_return))
    # 0.50 sets the best (holds); 0.40 < 0.45 fails; 0.46 holds; 0.70 holds (new best); 0.60 fails; 0.66 holds
    assert steps == [True, False, True, True, False, True]
    assert [row[1] for row in run.extra["jsrl"]["history"]] == [8, 6, 6, 4, 2, 2]
    assert curriculum.horizon(run) == 0
    run.log.episodes = 70
    assert not curriculum.due(run)  # at h = 0 it stops evaluating


def test_jsrl_guide_plays_exactly_the_first_h_steps_of_each_episode():
    run = start_run(SMALL, TINY_DQN, 0)

    class Guide:
        def act(self, observations):
            return np.full(len(observations), 3)

    curriculum = jsrl.Curriculum([2, 0], eval_every=10, tolerance=0.0)
    curriculum.start(run)
    run.episode_steps = np.array([0, 1, 2, 5] * 4)
    actions = np.zeros(16, dtype=np.int64)
    jsrl.guide_behaviour(Guide(), curriculum)(run, actions)
    assert actions.tolist() == [3, 3, 0, 0] * 4


def test_episode_steps_count_each_envs_steps_and_restart_with_its_episode():
    run = start_run(SMALL, TINY_DQN, 0)
    lengths = []

    def watch(run_, actions):
        lengths.append(run_.episode_steps.copy())

    train_dqn(SMALL, DQNConfig(**{**TINY_DQN.to_dict(), "episodes": 30}), run=run, behaviour=watch)
    table = np.array(lengths)
    for env in range(table.shape[1]):
        column = table[:, env]
        assert column[0] == 0
        assert ((np.diff(column) == 1) | (column[1:] == 0)).all()  # one more each step, or a new episode at 0


# -- DAgger -----------------------------------------------------------------------------------------------


def test_dagger_takes_exactly_as_many_expert_labels_as_rils_il_part(demos):
    ril = train("ril", SMALL, demos=demos, seed=1, algo_config=RILConfig(
        dqn=TINY_DQN, bc=BCConfig(check_learning=False), fine_tune_episodes=0, dagger_rounds=2, dagger_maps=20,
        gate=GateConfig(generations=1, population=4, elites=2, train_maps=20, rounds=1, states=40, rollouts=2, selection_maps=20)))
    policy = train("dagger", SMALL, demos=demos, seed=1, parts={"ril": ril},
                   algo_config=dagger.DAggerConfig(bc=BCConfig(check_learning=False), maps=20))
    assert policy.metrics["dagger_labels"] == ril.metrics["dagger_transitions"]
    assert policy.metrics["expert_labels"] == demos.n_transitions + sum(ril.metrics["dagger_transitions"])


def test_dagger_plays_more_maps_when_a_round_needs_more_labels(demos):
    world = as_world(SMALL)
    il = train("il", SMALL, demos=demos, seed=1, algo_config=BCConfig(check_learning=False))
    obs, labels, episode, cursor = dagger.round_labels(il, world.expert(), world, 1, 0, 5, 400)
    assert len(labels) == len(obs) == 400 and cursor > 5  # 5 maps give far fewer than 400 states
    assert (np.diff(episode) >= 0).all()  # whole episodes in order, the last one cut


# -- every baseline as a registry entry --------------------------------------------------------------------


BASELINES = {
    "dqfd": dqfd.DQfDConfig(dqn=TINY_DQN, pretrain_epochs=2),
    "jsrl": jsrl.JSRLConfig(dqn=TINY_DQN, bc=BCConfig(check_learning=False), eval_every=15, eval_maps=20),
    "sqil": sqil.SQILConfig(dqn=TINY_DQN),
    "dagger": dagger.DAggerConfig(bc=BCConfig(check_learning=False), rounds=1, maps=20),
}


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_each_baseline_trains_saves_and_loads(tmp_path, demos, name):
    entry = registry.get(name)
    assert entry.demonstrations and name in registry.learners()
    policy = train(name, SMALL, demos=demos, seed=2, algo_config=BASELINES[name])
    policy.save(tmp_path / name)
    loaded = load(tmp_path / name)
    assert loaded.algo == name and type(loaded) is entry.policy_type
    obs = demos.observations[:50]
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    assert entry.config_type.from_dict(policy.algo_config) == BASELINES[name]
    again = train(name, SMALL, demos=demos, seed=2, algo_config=BASELINES[name])  # deterministic per seed
    assert np.array_equal(again.act(obs), policy.act(obs))


@pytest.mark.parametrize("name", ["dqfd", "jsrl", "sqil"])
def test_a_resumed_baseline_equals_the_uninterrupted_one(tmp_path, demos, name):
    config = BASELINES[name]
    whole = train(name, SMALL, demos=demos, seed=3, algo_config=config)
    saver = Checkpointer(tmp_path / CHECKPOINT_FILE, as_world(SMALL), config.run_dqn, 3, job={"algo": name})

    class Stop(Exception):
        pass

    def stop_at_30(log):
        if log.episodes >= 30:
            raise Stop

    with pytest.raises(Stop):
        train(name, SMALL, demos=demos, seed=3, algo_config=config, callback=stop_at_30, on_step=saver)
    saver.save()
    _, _, _, run = load_checkpoint(tmp_path / CHECKPOINT_FILE)
    assert 30 <= run.log.episodes < 60
    resumed = train(name, SMALL, demos=demos, seed=3, algo_config=config, run=run)
    for a, b in zip(whole.network.state_dict().values(), resumed.network.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert resumed.metrics["episodes"] == whole.metrics["episodes"]


@pytest.mark.slow
def test_rilnav_train_resumes_a_baseline_to_the_uninterrupted_result(tmp_path):
    from rilnav.cli.main import main
    from rilnav.worlds import from_dict

    (tmp_path / "small.toml").write_text('height = 6\nwidth = 6\nn_obstacles = 3\nn_agents = 2\nmax_steps = 30\n'
                                         'obs_mode = "egocentric"\n')
    common = ["--config", str(tmp_path / "small.toml"), "--num-demos", "30", "--no-learning-check", "--no-progress"]
    whole = tmp_path / "whole"
    assert main(["train", "sqil", "--episodes", "250", *common, "--out", str(whole)]) == 0
    assert load(whole).algo == "sqil" and not (whole / CHECKPOINT_FILE).exists()
    # The same training stopped at 100 episodes with the checkpoint the CLI writes, then resumed by the CLI.
    world = from_dict(load(whole).world.to_dict())
    config = sqil.SQILConfig(dqn=DQNConfig(episodes=250, check_learning=False))
    part = tmp_path / "part"
    part.mkdir()
    saver = Checkpointer(part / CHECKPOINT_FILE, world, config.dqn, 0,
                         job={"algo": "sqil", "config": config.to_dict(), "num_demos": 30})
    class Stop(Exception):
        pass

    def stop_at_100(log):
        if log.episodes >= 100:
            raise Stop

    with pytest.raises(Stop):
        train("sqil", world, num_demos=30, seed=0, algo_config=config, on_step=saver, callback=stop_at_100)
    saver.save()
    assert main(["train", "sqil", "--resume", str(part), "--no-progress"]) == 0
    resumed, uninterrupted = load(part), load(whole)
    assert resumed.metrics["updates"] == uninterrupted.metrics["updates"] > 0
    for a, b in zip(resumed.network.state_dict().values(), uninterrupted.network.state_dict().values(), strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("args, message", [
    (["dagger", "--out", "r", "--episodes", "5"], "--episodes does not apply to dagger (it takes no budget)"),
    (["dagger", "--out", "r", "--checkpoint-every", "5"], "--checkpoint-every does not apply to dagger"),
    (["sqil", "--out", "r", "--env", "CartPole-v1"], "demonstrations"),
    (["dqfd", "--out", "r", "--variant", "guided"], "--variant does not apply to dqfd (only to ril)"),
])
def test_bad_baseline_arguments_give_one_line_and_exit_2(tmp_path, args, message):
    result = subprocess.run([sys.executable, "-m", "rilnav", "train", *args], cwd=tmp_path, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_bad_baseline_configs_name_the_field():
    with pytest.raises(ValueError, match="demo_share"):
        sqil.SQILConfig(demo_share=0.0)
    with pytest.raises(ValueError, match="margin"):
        dqfd.DQfDConfig(margin=-1.0)
    with pytest.raises(ValueError, match="stages"):
        jsrl.JSRLConfig(stages=0)
    with pytest.raises(ValueError, match="labels"):
        dagger.DAggerConfig(labels=(10, 0))


# -- compare --algos ----------------------------------------------------------------------------------------


def test_compare_trains_only_the_chosen_algorithms(tmp_path):
    from rilnav.experiments.compare import CompareConfig, run_compare, write_outputs

    config = CompareConfig.for_quick(algos=("dagger", "il"), num_demos=40, test_maps=40, workers=1,
                                     check_learning=False)
    assert config.trained == ("il", "dagger")  # registry order: what an algorithm reuses comes first
    document = run_compare(as_world(SMALL), config, tmp_path)
    assert set(document["results"]) == {"il", "dagger", "expert", "random"}
    assert document["paired"] == [] and document["ablations"] == {}  # RIL's pairs need RIL
    assert sum(document["per_seed"][0]["dagger_labels"]) > 0  # without RIL: its own rounds of the maps
    paths = write_outputs(document, tmp_path)
    assert "gif" not in paths and "DAgger" in paths["markdown"].read_text()


@pytest.mark.parametrize("algos, message", [
    (("qtable",), "'qtable' cannot be compared: allowed rl, il, ril, dqfd, jsrl, sqil, dagger, threshold"),
    (("nope", "rl"), "'nope' cannot be compared"),
    ("rl", "must be a list of algorithm names"),
])
def test_compare_refuses_algorithms_it_cannot_train(algos, message):
    from rilnav.experiments.compare import CompareConfig

    with pytest.raises(ValueError, match=message):
        CompareConfig(algos=algos)


def test_rilnav_compare_refuses_an_unknown_algorithm_in_one_line(tmp_path):
    result = subprocess.run([sys.executable, "-m", "rilnav", "compare", "--quick", "--algos", "ril", "dqn",
                             "--out", "c"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "'dqn' cannot be compared" in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_dqfd_flushes_denormals_only_while_it_trains():
    tiny = 1e-40  # a float32 denormal
    with dqfd.denormals_flushed():
        inside = float(torch.tensor([tiny], dtype=torch.float32) * 1.0)
    outside = float(torch.tensor([tiny], dtype=torch.float32) * 1.0)
    assert outside > 0
    assert inside == 0 or not torch.set_flush_denormal(False)  # (a CPU without flush-to-zero keeps them)
