"""Seeds trained together: a seed's run inside a group is the run it has alone, weight for weight, for every DQN
learner and both network layouts; groups that do not fit in memory are refused; the widths are a config field
that run directories and checkpoints keep."""

import json

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents import registry
from rilnav.agents.api import load, train_group
from rilnav.agents.base.entry import TrainRequest
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Member, train_dqn, train_dqn_group
from rilnav.agents.dqn.learner import LoopedLearner, StackedLearner, make_learner
from rilnav.agents.dqn.training_checkpoint import CHECKPOINT_FILE, Checkpointer, load_checkpoint
from rilnav.cli.main import main
from rilnav.expert.collect import collect
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
GRID = as_world(GridNavConfig(height=5, width=5, n_obstacles=2, n_agents=1, obs_mode="grid", max_steps=25))
TINY = DQNConfig(episodes=30, learning_starts=100, batch_size=32, hidden=(32, 32), check_learning=False)


def same_weights(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


@pytest.mark.parametrize("world, layout", [(SMALL, StackedLearner), (GRID, LoopedLearner)], ids=["mlp", "cnn"])
def test_a_seed_trained_in_a_group_of_five_has_the_weights_it_has_alone(world, layout):
    """Five seeds side by side, each seed's weights and log equal to those of its run alone: its own envs, buffer,
    generator, target network, clipping and Adam state, whatever the others do (they start learning and finish
    at different steps, so the group steps with some seeds standing still)."""
    seeds = [3, 1, 4, 0, 2]
    config = TINY if layout is StackedLearner else DQNConfig(**{**TINY.to_dict(), "episodes": 12})
    group = train_dqn_group(world, config, [Member(seed) for seed in seeds])
    updates = set()
    for seed, (network, log) in zip(seeds, group, strict=True):
        alone, alone_log = train_dqn(world, config, seed=seed)
        assert same_weights(network, alone)
        assert (log.episodes, log.updates, log.transitions, log.successes) == \
            (alone_log.episodes, alone_log.updates, alone_log.transitions, alone_log.successes)
        updates.add(log.updates)
    assert len(updates) > 1  # the seeds really did stop at different steps
    assert isinstance(make_learner([train_dqn(world, config, seed=0)[0]], 1e-3, torch.device("cpu")), layout)


@pytest.fixture(scope="module")
def demos():
    return [collect(SMALL, 25, seed=seed) for seed in range(3)]


@pytest.mark.parametrize("name", ["dqfd", "sqil", "jsrl"])
def test_every_dqn_learner_trains_its_seeds_together_as_alone(demos, name):
    entry = registry.get(name)
    config = entry.config_type.matched(type("Comparison", (), {"dqn": TINY, "bc": BCConfig(check_learning=False)})())
    requests = [TrainRequest(SMALL, config, seed, torch.device("cpu"), demos=demos[seed]) for seed in range(3)]
    together = entry.train_group(requests)
    for request, policy in zip(requests, together, strict=True):
        assert same_weights(policy.network, entry.train(request).network)


def test_the_api_trains_a_group_and_refuses_what_does_not_fit(demos, monkeypatch):
    policies = train_group("rl", SMALL, [0, 1], algo_config=TINY)
    assert [p.seed for p in policies] == [0, 1] and policies[0].metrics["updates"] > 0
    bc = train_group("il", SMALL, [0, 1], demos=demos[:2], algo_config=BCConfig(check_learning=False))
    assert [p.algo for p in bc] == ["il", "il"]
    with pytest.raises(ValueError, match="distinct seeds"):
        train_group("rl", SMALL, [1, 1], algo_config=TINY)
    with pytest.raises(ValueError, match="demos has 1 entries for 2 seeds"):
        train_group("il", SMALL, [0, 1], demos=demos[:1])
    from rilnav import memory

    monkeypatch.setattr(memory, "limits", lambda: [memory.Limit(40 * 2**20, "this test's limit")])
    with pytest.raises(ValueError, match=r"^training rl for 5 seed\(s\) together needs about .*this test's limit"):
        train_group("rl", SMALL, list(range(5)), algo_config=DQNConfig(hidden=(4096, 4096)))


def test_a_seed_group_too_large_for_memory_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    from rilnav import memory

    monkeypatch.setattr(memory, "limits", lambda: [memory.Limit(200 * 2**20, "this test's limit")])
    monkeypatch.chdir(tmp_path)
    code = main(["compare", "--seeds", "6", "--workers", "1", "--set", "dqn.hidden=[2048,2048]", "--out", "c"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "x 6 seeds" in err and "seeds trained together" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("hidden", [[], [0], [64, -1], "64", [64.0], [True], [70000]])
def test_a_width_that_is_not_a_list_of_positive_integers_is_refused(hidden):
    for config in (DQNConfig, BCConfig):
        with pytest.raises(ValueError, match="^hidden=.* must be a non-empty list of layer widths"):
            config(hidden=hidden)


def test_bad_widths_from_the_command_line_are_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args, message in ((["train", "rl", "--set", "hidden=[0]", "--out", "r"], "hidden=(0,) must be a non-empty"),
                          (["train", "il", "--set", "hidden=wide", "--out", "r"], "hidden='wide' must be"),
                          (["train", "rl", "--set", "dqn.widths=[64]", "--out", "r"],
                           "dqn.widths is not a field of DQNConfig: allowed episodes, hidden,"),
                          (["train", "il", "--set", "dqn.hidden=[64]", "--out", "r"], "unknown section 'dqn'")):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_the_width_is_kept_by_run_directories_and_checkpoints(tmp_path):
    config = DQNConfig(**{**TINY.to_dict(), "hidden": (16, 8)})
    policy = train_group("rl", SMALL, [0], algo_config=config)[0]
    assert [p.shape[0] for p in policy.network.encoder.parameters()][::2] == [16, 8]
    loaded = load(policy.save(tmp_path / "run"))
    assert same_weights(loaded.network, policy.network)
    saver = Checkpointer(tmp_path / CHECKPOINT_FILE, SMALL, config, 0)
    train_dqn(SMALL, config, seed=0, on_step=saver, callback=lambda log: log.episodes < 10)
    saver.save()
    _, restored, _, run = load_checkpoint(tmp_path / CHECKPOINT_FILE)
    assert restored.hidden == (16, 8) and same_weights(run.q_net, saver.run.q_net)


def test_a_run_directory_from_before_the_width_field_loads_at_the_old_width(tmp_path):
    policy = train_group("rl", SMALL, [0], algo_config=DQNConfig(**{**TINY.to_dict(), "hidden": (256, 256)}))[0]
    policy.save(tmp_path / "run")
    path = tmp_path / "run" / "config.json"
    meta = json.loads(path.read_text())
    del meta["algo_config"]["hidden"]
    path.write_text(json.dumps(meta))
    assert same_weights(load(tmp_path / "run").network, policy.network)


def test_a_seed_without_updates_keeps_its_optimiser_untouched():
    """A group step with a seed standing still leaves that seed's weights and Adam state as they were."""
    networks = [train_dqn(SMALL, TINY, seed=seed)[0] for seed in range(2)]
    learner = make_learner(networks, 1e-3, torch.device("cpu"))
    before = learner.network(1, SMALL), learner.optimizer_state(1)
    obs = torch.randn(2, 8, SMALL.observation_shape[0])
    learner.step(learner.online(obs).sum(dim=(1, 2)), np.array([True, False]), 10.0)
    assert same_weights(learner.network(1, SMALL), before[0])
    assert all(torch.equal(a, b) for key in before[1] for a, b in zip(before[1][key].values(),
                                                                       learner.optimizer_state(1)[key].values()))
    assert not same_weights(learner.network(0, SMALL), networks[0])


def test_a_worker_reports_its_learner_episodes_and_time_left():
    """The live progress line of a worker: its seeds, learner, episodes and the time left (a log that is not a
    terminal gets a new line when the learner changes)."""
    import io
    import time as clock

    from rilnav.experiments.progress import Board, format_line

    assert format_line("seeds 0-2", {"learner": "DQfD", "episodes": 340, "budget": 1000, "elapsed": 41.0,
                                     "left": 80.0}) == "  seeds 0-2: DQfD, episode 340/1000, 0:41 so far, about 1:20 left"
    assert format_line("seed 4", {"learner": "IL (BC)", "episodes": 0, "budget": None, "elapsed": 3.0,
                                  "left": None}) == "  seed 4: IL (BC), 0:03 so far"
    stream = io.StringIO()
    with Board(stream) as board:
        reporter = board.reporter("seed 0")
        reporter.learner("RL (DQN)", 100)
        clock.sleep(1.5)
        reporter.learner("IL (BC)", None)
        clock.sleep(1.5)
        board.say("  seed 0 done")
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("  seed 0: RL (DQN), episode 0/100, ") and lines[1].startswith("  seed 0: IL (BC), 0:0")
    assert lines[-1] == "  seed 0 done"


def test_flat_observations_reach_the_networks_scaled_from_their_bounds():
    """A Box feature whose bounds reach beyond [-1, 1] is scaled into it; GridNav's and MiniGrid's observations,
    already in [0, 1] or [-1, 1], are left as they are; the stacked learner scales as the network does."""
    from rilnav.agents.base.networks import QNetwork

    cartpole = as_world("CartPole-v1")
    network = QNetwork(cartpole, (8,))
    assert network.encoder.scaled and network.encoder.input_scale.tolist() == pytest.approx([1 / 4.8, 1, 1, 1])
    assert "encoder.input_scale" not in network.state_dict()  # (it comes from the world, not from the weights)
    for world in (SMALL, as_world("rilnav/DynamicObstacles-8x8-v0")):
        assert not QNetwork(world).encoder.scaled
    learner = make_learner([network], 1e-3, torch.device("cpu"))
    obs = torch.tensor([[[4.0, 0.5, 0.1, -2.0]]])
    assert torch.allclose(learner.online(obs)[0], network(obs[0]), atol=1e-6)


def test_an_env_step_budget_stops_every_seed_at_the_same_experience():
    config = DQNConfig(episodes=None, env_steps=500, learning_starts=100, batch_size=32, hidden=(16,))
    for _, log in train_dqn_group(SMALL, config, [Member(seed) for seed in range(3)]):
        assert 500 <= log.transitions < 500 + config.num_envs
    with pytest.raises(ValueError, match="give a budget: episodes, iterations or env_steps"):
        DQNConfig(episodes=None)
    with pytest.raises(ValueError, match="env_steps=0"):
        DQNConfig(env_steps=0)
