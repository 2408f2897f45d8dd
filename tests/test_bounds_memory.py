"""Bounds and memory: every config field has a bound the machine can honour or a check of the memory the run
will need, refused in one line (exit status 2 from the CLI) before anything is written; buffers grow with the
transitions actually stored, not with their capacity."""

import numpy as np
import pytest

import rilnav
from rilnav import GridNavConfig
from rilnav.cli.main import main

GIB = 2**30
SMALL = GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=1, max_steps=30, obs_mode="egocentric")


@pytest.fixture
def little_memory(monkeypatch):
    """This process may allocate 256 MiB more (whatever the machine), so memory refusals are deterministic."""
    from rilnav import memory

    monkeypatch.setattr(memory, "limits", lambda: [memory.Limit(GIB // 4, "physical memory")])


def refused(capsys, tmp_path, monkeypatch, args, message, before=()):
    """Run the CLI in `tmp_path`: exit 2, one line on stderr holding `message`, nothing new in the folder."""
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)
    return err


# -- world fields ----------------------------------------------------------------------------------------


def test_a_view_wider_than_the_grid_is_refused_before_training(tmp_path, capsys, monkeypatch):
    (tmp_path / "view.toml").write_text('[world]\nobs_mode = "egocentric"\nview_size = 999\n')
    with pytest.raises(ValueError, match=r"view_size=999 is out of range: allowed between 1 and 19"):
        GridNavConfig.from_toml(tmp_path / "view.toml")
    assert GridNavConfig(view_size=19).view_size == 19  # 2 * max(H, W) - 1 sees the whole grid from any cell
    assert GridNavConfig(height=2, width=3, n_agents=0, n_obstacles=0, view_size=7).view_size == 7  # small: any grid
    refused(capsys, tmp_path, monkeypatch, ["train", "rl", "--config", "view.toml", "--episodes", "5", "--out", "X"],
            "view.toml: view_size=999 is out of range: allowed between 1 and 19 (a wider window sees only cells "
            "outside a 10x10 grid, which read as obstacles)", before=["view.toml"])


def test_max_steps_beyond_the_step_counter_is_refused(tmp_path, capsys, monkeypatch):
    with pytest.raises(ValueError, match=r"max_steps=10000000000 is out of range: allowed between 1 and 2147483647"):
        GridNavConfig(max_steps=10**10)
    assert GridNavConfig(max_steps=2**31 - 1).max_steps == 2**31 - 1
    (tmp_path / "steps.toml").write_text("[world]\nmax_steps = 10000000000\n")
    refused(capsys, tmp_path, monkeypatch, ["demos", "collect", "--config", "steps.toml", "--episodes", "5",
                                            "--out", "d.npz", "--no-progress"],
            "max_steps=10000000000 is out of range", before=["steps.toml"])


def test_a_world_whose_networks_do_not_fit_is_refused_before_the_run_directory(tmp_path, capsys, monkeypatch,
                                                                                 little_memory):
    (tmp_path / "big.toml").write_text('[world]\nheight = 512\nwidth = 512\nobs_mode = "egocentric"\n'
                                       "view_size = 1023\n")
    err = refused(capsys, tmp_path, monkeypatch, ["train", "rl", "--config", "big.toml", "--episodes", "5",
                                                  "--out", "X"],
                  "rilnav: error: training rl needs about ", before=["big.toml"])
    assert "more than the 256.0 MiB left under physical memory" in err
    assert "networks 7.5 GiB (view_size)" in err and "replay buffer" in err and "(the training budget; " in err


# -- learners' fields ------------------------------------------------------------------------------------


def test_the_replay_buffer_grows_with_the_transitions_stored():
    from rilnav.agents.dqn.replay import ReplayBuffer

    buffer = ReplayBuffer(10**12, (77,), np.dtype(np.float32))  # 308 TB if made full size
    assert len(buffer.obs) == 0
    obs = np.ones((3, 77), dtype=np.float32)
    buffer.add(obs, np.arange(3), np.zeros(3), obs, np.ones(3))
    assert buffer.size == 3 and len(buffer.obs) == 1024 and buffer.actions[:3].tolist() == [0, 1, 2]
    buffer.add(*(np.repeat(x, 400, axis=0) for x in (obs, np.arange(3), np.zeros(3), obs, np.ones(3))))
    assert buffer.size == 1203 and len(buffer.obs) == 2048 and buffer.actions[:3].tolist() == [0, 1, 2]


def test_a_huge_buffer_is_estimated_by_what_the_budget_collects(little_memory):
    from rilnav.agents.dqn.config import replay_rows
    from rilnav.agents.dqn.dqn import DQNConfig
    from rilnav.worlds import as_world

    world = as_world(SMALL)
    assert replay_rows(world, DQNConfig(buffer_size=10**12, episodes=5)) == (5 + 2 * 16) * 30
    assert replay_rows(world, DQNConfig(buffer_size=500, learning_starts=100, episodes=5)) == 500
    with pytest.raises(ValueError, match=r"training rl needs about .* replay buffer .* \(buffer_size; view_size\)"):
        rilnav.train("rl", SMALL, algo_config=DQNConfig(buffer_size=10**9, episodes=10**9))
    with pytest.raises(ValueError, match=r"replay buffer .* \(the training budget; view_size\)"):
        rilnav.train("rl", SMALL, algo_config=DQNConfig(buffer_size=10**12, episodes=10**6))


@pytest.mark.parametrize("fields, message", [
    ({"num_envs": 2**24 + 1}, "num_envs=16777217 is too large: allowed 1..16777216"),
    ({"learning_starts": 2_000, "buffer_size": 1_000}, "learning_starts=2000 exceeds buffer_size=1000"),
])
def test_dqn_bounds(fields, message):
    from rilnav.agents.dqn.dqn import DQNConfig

    with pytest.raises(ValueError, match=message):
        DQNConfig(**fields)


@pytest.mark.parametrize("algo, config, message", [
    ("rl", {"num_envs": 1_000_000}, "training envs"),
    ("rl", {"batch_size": 10**8}, "update batches"),
    ("il", {"batch_size": 10**9}, "training batches"),
])
def test_learners_whose_batches_do_not_fit_are_refused_before_training(algo, config, message, little_memory):
    from rilnav.agents import registry

    settings = registry.get(algo).config_type(**config)
    extra = {"num_demos": 5} if algo == "il" else {"episodes": 1}
    with pytest.raises(ValueError, match=rf"^training {algo} needs about .*left under physical memory: .*{message}"):
        rilnav.train(algo, SMALL, algo_config=settings, **extra)


@pytest.mark.parametrize("fields, message", [
    ({"dagger_maps": 10**9}, "dagger_rounds=2 x dagger_maps=1000000000 is too large: DAgger has 100000"),
    ({"gate": {"train_maps": 200_000}}, "gate.train_maps=200000 is too large: allowed 1..100000"),
    ({"gate": {"selection_maps": 2**24}}, "gate.selection_maps=16777216 is too large: allowed 1..100000"),
    ({"dqn": {"num_envs": 200_000}}, "dqn.num_envs=200000 is too large for RIL's fine-tuning"),
])
def test_ril_maps_must_fit_their_block_of_validation_maps(fields, message):
    from rilnav.agents.dqn.dqn import DQNConfig
    from rilnav.agents.integration.gate_config import GateConfig
    from rilnav.agents.ril.ril import RILConfig

    parts = {"gate": GateConfig, "dqn": DQNConfig}
    with pytest.raises(ValueError, match=message):
        RILConfig(**{key: parts[key](**value) if key in parts else value for key, value in fields.items()})


def test_rils_gate_batch_is_counted(little_memory):
    from rilnav.agents.integration.gate_config import GateConfig
    from rilnav.agents.ril.ril import RILConfig

    config = RILConfig(gate=GateConfig(method="cem", population=5_000, elites=2, train_maps=100_000))
    with pytest.raises(ValueError, match=r"500000000 episodes at once .* \(gate.population x gate.train_maps\)"):
        rilnav.train("ril", SMALL, algo_config=config, num_demos=5)


# -- envs, evaluation, commands --------------------------------------------------------------------------


def test_a_vector_env_too_large_is_refused():
    from rilnav.env.vector import GridNavVectorEnv

    with pytest.raises(ValueError, match=r"^1000000000000 GridNav envs needs about .* the envs .* \(num_envs\)"):
        GridNavVectorEnv(num_envs=10**12)


def test_evaluating_on_more_maps_than_fit_is_refused(tmp_path, capsys, monkeypatch):
    from rilnav.agents.base.networks import QNetwork
    from rilnav.agents.base.policies import DQNPolicy
    from rilnav.policy import RandomPolicy
    from rilnav.worlds import as_world

    with pytest.raises(ValueError, match=r"^evaluating on 1099511627776 test maps needs about .* \(n_maps\)"):
        rilnav.evaluate(RandomPolicy(seed=0), SMALL, n_maps=2**40)
    DQNPolicy(QNetwork(as_world(SMALL)), as_world(SMALL), {}, 0).save(tmp_path / "run")
    err = refused(capsys, tmp_path, monkeypatch, ["eval", "run", "--test-maps", str(2**40), "--json", "m.json"],
                  "evaluating on 1099511627776 test maps needs about ", before=["run"])
    assert "1099511627776 episodes at once" in err and "(--test-maps)" in err


def test_compare_and_sweeps_that_do_not_fit_are_refused_before_their_outputs(tmp_path, capsys, monkeypatch):
    from rilnav.cli import compare_cmd, sweep_cmd

    def ran(*args, **kwargs):
        raise AssertionError("the command started its work")

    monkeypatch.setattr(compare_cmd, "run_compare", ran)  # (the commands' own names for them)
    monkeypatch.setattr(sweep_cmd, "run_sweeps", ran)
    maps = str(2**40)
    err = refused(capsys, tmp_path, monkeypatch, ["compare", "--quick", "--test-maps", maps, "--out", "c"],
                  "rilnav: error: compare over 1 seed(s) needs about ")
    assert f"{maps} episodes at once" in err and "(--test-maps)" in err
    refused(capsys, tmp_path, monkeypatch, ["sweep", "demos", "--quick", "--test-maps", maps, "--db", "s/s.db"],
            "rilnav: error: the sweep(s) demos needs about ")
    refused(capsys, tmp_path, monkeypatch, ["reproduce", "--quick", "--test-maps", maps, "--out", "r"],
            "rilnav: error: the sweep(s) episodes, iterations, demos needs about ")
    refused(capsys, tmp_path, monkeypatch, ["compare", "--num-demos", str(2**24 + 1), "--out", "c"],
            "num_demos=16777217 is too large: allowed 2..16777216")  # one dataset's training maps
    refused(capsys, tmp_path, monkeypatch, ["sweep", "episodes", "--range", f"100:{2**25}:{2**25 - 100}",
                                            "--db", "s/s.db"], "xs up to 33554432 is too large for the episodes sweep")


def test_a_gif_whose_frames_do_not_fit_is_refused_before_the_episode(tmp_path, capsys, monkeypatch, little_memory):
    from rilnav.env import render

    def drew(*args, **kwargs):
        raise AssertionError("an episode was drawn")

    monkeypatch.setattr(render, "rgb_frame", drew)
    (tmp_path / "big.toml").write_text("height = 64\nwidth = 64\nn_obstacles = 10\n")
    refused(capsys, tmp_path, monkeypatch, ["env", "show", "--config", "big.toml", "--gif", "e.gif"],
            "--gif needs about 2.4 GiB, more than the 256.0 MiB left under physical memory: GIF frames 2.4 GiB "
            "(max_steps, height, width)", before=["big.toml"])


# -- the check itself ------------------------------------------------------------------------------------


def test_the_tightest_limit_is_named_and_shared_limits_count_every_worker(monkeypatch):
    from rilnav import memory

    assert memory.format_bytes(512) == "512 B" and memory.format_bytes(3 * GIB / 2) == "1.5 GiB"
    monkeypatch.setattr(memory.resource, "getrlimit", lambda which: (8 * GIB, memory.resource.RLIM_INFINITY))
    names = {limit.name: limit for limit in memory.limits()}
    assert names["the address-space limit (ulimit -v)"].per_process
    monkeypatch.setattr(memory, "limits", lambda: [memory.Limit(10 * GIB, "physical memory"),
                                                   memory.Limit(3 * GIB, "the address-space limit (ulimit -v)",
                                                                per_process=True)])
    need = [memory.Need("replay buffer", 4 * GIB, "buffer_size")]
    with pytest.raises(ValueError, match=r"^x needs about 4.0 GiB, more than the 3.0 GiB left under the "
                                         r"address-space limit \(ulimit -v\): replay buffer 4.0 GiB \(buffer_size\)"):
        memory.require_memory(need, "x")
    memory.require_memory([memory.Need("a", 2 * GIB, "f")], "x", processes=4)  # 8 GiB of RAM, 2 GiB a process
    with pytest.raises(ValueError, match=r"needs about 12.0 GiB \(2.0 GiB in each of 6 worker processes\)"):
        memory.require_memory([memory.Need("a", 2 * GIB, "f")], "x", processes=6)


def test_rils_counterfactual_gate_states_are_counted(little_memory):
    from rilnav.agents.integration.gate_config import GateConfig
    from rilnav.agents.ril.ril import RILConfig

    config = RILConfig(gate=GateConfig(rounds=10, states=50_000_000))
    with pytest.raises(ValueError, match=r"saved disagreement states .* \(gate.rounds x gate.states\)"):
        rilnav.train("ril", SMALL, algo_config=config, num_demos=5)
