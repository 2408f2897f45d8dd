"""Learners on worlds rilnav does not define: a tiny env defined here and MiniGrid's Dynamic-Obstacles, through
the public API and the CLI; the world interface's contract; bad worlds refused in one line."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import rilnav
from rilnav.agents.api import load
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.ril import RILConfig
from rilnav.cli.main import main
from rilnav.evaluate import evaluate
from rilnav.expert.collect import collect_demonstrations
from rilnav.policy import RandomPolicy
from rilnav.worlds import GridNavWorld, GymWorld, Reading, World, WorldError, as_world, from_dict

LINE_ID = "rilnav-test/Line-v0"
LENGTH = 7


class LineEnv(gymnasium.Env):
    """A corridor of 7 cells: start in the left half, goal at the right end; actions 0 left, 1 stay, 2 right.
    +1 at the goal, -0.01 a step, truncated after 20 steps; info reports success."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, shape=(LENGTH,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.position, self.steps = 0, 0

    def _obs(self) -> np.ndarray:
        obs = np.zeros(LENGTH, dtype=np.float32)
        obs[self.position] = 1.0
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position, self.steps = int(self.np_random.integers(0, LENGTH // 2)), 0
        return self._obs(), {}

    def step(self, action):
        self.position = int(np.clip(self.position + int(action) - 1, 0, LENGTH - 1))
        self.steps += 1
        won = self.position == LENGTH - 1
        return self._obs(), (1.0 if won else 0.0) - 0.01, won, self.steps >= 20 and not won, {"success": won}


if LINE_ID not in gymnasium.registry:
    gymnasium.register(LINE_ID, entry_point=LineEnv)


class AlwaysRight:
    """The line world's expert, a state policy over a batch's envs."""

    def act_state(self, envs) -> np.ndarray:
        return np.full(len(envs), 2, dtype=np.int64)


class LineWorld(GymWorld):
    """The line env as a world with an expert: what a user writes to bring their own env."""

    def __init__(self) -> None:
        super().__init__(LINE_ID)

    def expert(self) -> AlwaysRight:
        return AlwaysRight()


TINY_DQN = DQNConfig(episodes=60, learning_starts=200, epsilon_decay_steps=400, num_envs=8, augment=False)
TINY_RIL = RILConfig(dqn=TINY_DQN, fine_tune_episodes=10, dagger_rounds=1, dagger_maps=20,
                     gate=GateConfig(generations=2, population=4, elites=2, train_maps=20, rounds=1, states=40, rollouts=2, selection_maps=20))


def test_a_world_is_what_a_learner_sees():
    world = LineWorld()
    assert world.n_actions == 3 and world.observation_shape == (LENGTH,) and world.max_steps > 0
    batch = world.episodes(world.seeds.test(4))
    assert batch.observations().shape == (4, LENGTH)
    outcome = batch.step(np.full(4, 2), np.ones(4, dtype=np.bool_))
    assert outcome.reward.shape == (4,) and not outcome.collision.any()
    envs = world.vector_env(3)
    obs, _ = envs.reset(seed=[1, 2, 3])
    _, _, _, _, info = envs.step(np.array([2, 2, 2]))
    assert obs.shape == (3, LENGTH) and info["success"].dtype == np.bool_


def test_the_same_seeds_give_the_same_episodes_in_any_batch():
    world = LineWorld()
    seeds = world.seeds.test(6)
    together = rilnav.evaluate(RandomPolicy(0, 3), world, seeds)
    again = rilnav.evaluate(RandomPolicy(0, 3), world, seeds)
    assert together.average_reward == again.average_reward and together.success_rate == again.success_rate
    expert = [rilnav.evaluate(AlwaysRight(), world, seeds[i:i + 1]).average_reward for i in range(6)]
    assert np.isclose(np.mean(expert), rilnav.evaluate(AlwaysRight(), world, seeds).average_reward)


@pytest.mark.parametrize("name", ["MiniGrid-Dynamic-Obstacles-8x8-v0", "rilnav/GridNav-v0"])
def test_snapshot_and_restore_replay_a_batch_exactly(name):
    world = as_world(name)
    batch = world.episodes(world.seeds.test(3))
    saved = world.snapshot(batch)
    actions, active = np.array([2, 0, 2]), np.ones(3, dtype=np.bool_)
    first = [batch.step(actions, active).reward.copy() for _ in range(5)]
    world.restore(batch, saved)
    second = [batch.step(actions, active).reward.copy() for _ in range(5)]
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))


def test_dqn_bc_and_ril_learn_in_a_world_defined_here():
    world = LineWorld()
    rl = rilnav.train("rl", world, seed=0, algo_config=TINY_DQN)
    assert evaluate(rl, world, n_maps=50).success_rate >= 0.9
    demos = collect_demonstrations(world, 30, seed=0)
    assert demos.world == world and demos.actions.max() == 2
    il = rilnav.train("il", world, demos=demos)
    assert evaluate(il, world, n_maps=50).success_rate == 1.0
    ril = rilnav.train("ril", world, demos=demos, algo_config=TINY_RIL)
    assert evaluate(ril, world, n_maps=50).success_rate >= 0.9
    assert rl.network.head.out_features == 3


@pytest.mark.slow
def test_minigrid_through_the_api(tmp_path):
    env_id = "MiniGrid-Dynamic-Obstacles-5x5-v0"
    world = as_world(env_id)
    assert world.n_actions == 3 and world.observation_shape == (147,)
    expert = evaluate(world.expert(), world, n_maps=50)
    random = evaluate(RandomPolicy(0, 3), world, n_maps=50)
    assert expert.success_rate >= 0.95 and random.success_rate < 0.5
    il = rilnav.train("il", env_id, num_demos=100, seed=0)
    assert evaluate(il, env_id, n_maps=50).success_rate > random.success_rate
    rl = rilnav.train("rl", env_id, seed=0, algo_config=DQNConfig(episodes=20, learning_starts=200, num_envs=4,
                                                                  check_learning=False))  # (too short to learn)
    ril = rilnav.train("ril", world, num_demos=100, seed=0, algo_config=TINY_RIL)
    for name, policy in (("rl", rl), ("ril", ril)):
        policy.save(tmp_path / name)
        loaded = load(tmp_path / name)
        assert loaded.world == world
        obs = world.episodes(world.seeds.test(8)).observations()
        assert np.array_equal(loaded.act(obs), policy.act(obs))


def test_minigrid_through_the_cli(tmp_path, capsys):
    env = ["--env", "MiniGrid-Dynamic-Obstacles-5x5-v0"]
    demos = str(tmp_path / "d.npz")
    assert main(["demos", "collect", *env, "--episodes", "40", "--out", demos, "--no-progress"]) == 0
    assert main(["train", "il", *env, "--demos", demos, "--out", str(tmp_path / "il"),
                 "--no-learning-check"]) == 0  # (40 demonstrations: accurate on 0.825 of states, and it collides)
    assert main(["train", "rl", *env, "--episodes", "10", "--out", str(tmp_path / "rl"), "--no-progress",
                 "--no-learning-check"]) == 0
    assert main(["eval", str(tmp_path / "il"), "--test-maps", "30", "--json", str(tmp_path / "il.json")]) == 0
    assert json.loads((tmp_path / "il.json").read_text())["episodes"] == 30
    assert json.loads((tmp_path / "rl" / "config.json").read_text())["world"]["id"] == env[1]
    capsys.readouterr()
    assert main(["train", "il", "--demos", demos, "--out", str(tmp_path / "other")]) == 2
    assert "recorded in another world" in capsys.readouterr().err and not (tmp_path / "other").exists()


@pytest.mark.parametrize("args, message", [
    (["train", "rl", "--env", "NoSuch-v9", "--out", "r"], "env id 'NoSuch-v9' is not registered"),
    (["train", "rl", "--env", "Pendulum-v1", "--out", "r"], "Box action space: rilnav's learners need Discrete"),
    (["demos", "collect", "--env", "CartPole-v1", "--episodes", "5", "--out", "d.npz"],
     "world CartPole-v1 has no expert: collecting demonstrations needs one"),
    (["train", "il", "--env", "CartPole-v1", "--out", "r"], "has no expert: collecting demonstrations needs one"),
    (["train", "rl", "--env", "CartPole-v1", "--config", "w.toml", "--out", "r"], "drop --config and --layout"),
    (["train", "qtable", "--env", "CartPole-v1", "--out", "r"], "qtable learns only in GridNav worlds"),
])
def test_bad_worlds_are_one_line_exit_2_and_nothing_written(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


class _NeedsAMissingPackage(gymnasium.Env):
    def __init__(self):
        raise gymnasium.error.DependencyNotInstalled("Box2D is not installed, you can install it by\n pip install box2d")


def test_an_env_whose_dependency_is_missing_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    gymnasium.register("rilnavtest/NeedsBox2D-v0", entry_point=_NeedsAMissingPackage)
    monkeypatch.chdir(tmp_path)
    try:
        assert main(["train", "rl", "--env", "rilnavtest/NeedsBox2D-v0", "--out", "r"]) == 2
    finally:
        del gymnasium.registry["rilnavtest/NeedsBox2D-v0"]
    err = capsys.readouterr().err
    assert "NeedsBox2D-v0 cannot be made here: Box2D is not installed" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


class _Pump:
    """MountainCar's energy pump: push the way the car moves; it reaches the flag in about 130 steps."""

    def act(self, obs):
        return np.where(np.asarray(obs)[:, 1] > 0, 2, 0)


def test_classic_control_envs_read_success_by_what_their_episodes_mean():
    from rilnav.policy import RandomPolicy

    cartpole = rilnav.evaluate(RandomPolicy(0, 2), as_world("CartPole-v1"), n_maps=10)
    assert cartpole.success_rate == 0.0  # the pole fell (+1 reward on that step too): not a success
    pumped = rilnav.evaluate(_Pump(), as_world("MountainCar-v0"), n_maps=3)
    assert pumped.success_rate == 1.0 and pumped.timeout_rate == 0.0  # the goal pays -1, like every step
    assert Reading().read(0.0, False, False, {"is_success": True}) == (True, False)  # SB3's info key


def test_worlds_pickle_for_worker_processes():
    import pickle

    for world in (LineWorld(), as_world("MiniGrid-Dynamic-Obstacles-8x8-v0"), as_world(rilnav.GridNavConfig())):
        again = pickle.loads(pickle.dumps(world))
        assert again == world and type(again) is type(world)


def test_worlds_round_trip_through_their_descriptions():
    for world in (GridNavWorld(rilnav.GridNavConfig(obs_mode="egocentric")), as_world("CartPole-v1"),
                  as_world("MiniGrid-Dynamic-Obstacles-6x6-v0")):
        assert isinstance(world, World) and from_dict(json.loads(json.dumps(world.to_dict()))) == world
    with pytest.raises(WorldError, match="unknown world description"):
        from_dict({"kind": "elsewhere"})


def test_a_minigrid_dqn_run_checkpoints_and_resumes_with_its_learner_state(tmp_path):
    from rilnav.agents.dqn.dqn import train_dqn
    from rilnav.agents.dqn.training_checkpoint import Checkpointer, load_checkpoint

    world = as_world("MiniGrid-Dynamic-Obstacles-5x5-v0")
    config = DQNConfig(episodes=30, learning_starts=100, batch_size=32, num_envs=4)
    saver = Checkpointer(tmp_path / "checkpoint.safetensors", world, config, 1)
    interrupted, _ = train_dqn(world, config, seed=1, on_step=saver, callback=lambda log: log.episodes < 12)
    saver.save()
    restored_world, restored_config, seed, run = load_checkpoint(tmp_path / "checkpoint.safetensors")
    assert (restored_world, restored_config, seed) == (world, config, 1)
    assert all(torch_equal(a, b) for a, b in zip(run.q_net.state_dict().values(),
                                                 interrupted.state_dict().values(), strict=True))
    assert not run.resetting.any() and run.obs.shape == (4, 147)  # the envs restart on fresh training maps
    before = (run.log.episodes, run.log.updates)
    _, log = train_dqn(restored_world, restored_config, seed=seed, run=run)
    assert 12 <= before[0] < 30 <= log.episodes and log.updates > before[1]


def torch_equal(a, b) -> bool:
    import torch

    return bool(torch.equal(a, b))


@pytest.mark.parametrize("world", [as_world(rilnav.GridNavConfig(obs_mode="egocentric")),
                                   as_world("MiniGrid-Dynamic-Obstacles-8x8-v0")], ids=["gridnav", "minigrid"])
def test_the_expert_labels_the_states_of_a_running_vector_env(world):
    envs = world.vector_env(4)
    envs.reset(seed=[int(s) for s in world.seeds.train(4)])
    expert = world.expert()
    wins = 0
    for _ in range(world.max_steps):
        actions = np.asarray(expert.act_state(world.vector_state(envs)))
        assert actions.shape == (4,) and 0 <= actions.min() and actions.max() < world.n_actions
        _, _, terminated, _, info = envs.step(actions)
        wins += int(np.asarray(info.get("success", np.zeros(4, dtype=bool))).sum())
        if wins >= 4:
            break
    assert wins >= 3


@pytest.mark.slow
def test_rilnav_compare_runs_in_minigrid(tmp_path, capsys):
    out = tmp_path / "compare"
    assert main(["compare", "--env", "MiniGrid-Dynamic-Obstacles-5x5-v0", "--quick", "--episodes", "20",
                 "--num-demos", "30", "--test-maps", "20", "--workers", "1", "--no-learning-check", "--out",
                 str(out)]) == 0
    document = json.loads((out / "compare.json").read_text())
    assert set(document["results"]) == {"rl", "il", "ril", "dqfd", "jsrl", "sqil", "dagger", "threshold", "expert",
                                        "random"}
    assert document["results"]["expert"]["success_rate"]["mean"] >= 0.95
    assert document["config"]["world"] == {"kind": "minigrid", "id": "MiniGrid-Dynamic-Obstacles-5x5-v0",
                                           "kwargs": {}}
    assert (out / "compare.md").is_file() and not (out / "ril.gif").exists()  # MiniGrid frames are not drawn
