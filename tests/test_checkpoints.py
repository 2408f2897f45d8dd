"""Run directories: bit-exact round trips, and every broken checkpoint named clearly."""

import json

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.api import load
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.base.run_dir import CONFIG_FILE, METRICS_FILE, WEIGHTS_FILE, CheckpointError
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.tabular.qtable import TablePolicy
from rilnav.env import core

torch.set_num_threads(1)
EGO = GridNavConfig(obs_mode="egocentric")


@pytest.fixture(scope="module")
def saved_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    rl = rilnav.train("rl", GridNavConfig(), algo_config=DQNConfig(episodes=None, iterations=20, learning_starts=64,
                                                                   batch_size=16, check_learning=False))
    il = rilnav.train("il", EGO, num_demos=40, algo_config=BCConfig(check_learning=False))  # (tiny: at chance)
    table = rilnav.train("qtable", GridNavConfig(layout="A..\n.X.\n..G"), episodes=50)
    return {"rl": (rl, rl.save(root / "rl")), "il": (il, il.save(root / "il")),
            "qtable": (table, table.save(root / "qtable"))}


@pytest.mark.parametrize("algo", ["rl", "il", "qtable"])
def test_round_trip_is_bit_exact(saved_runs, algo):
    policy, run_dir = saved_runs[algo]
    assert sorted(p.name for p in run_dir.iterdir()) == [CONFIG_FILE, METRICS_FILE, WEIGHTS_FILE]
    loaded = load(run_dir)
    assert type(loaded) is type(policy) and loaded.world == policy.world and loaded.seed == policy.seed
    if algo == "qtable":
        assert np.array_equal(loaded.table, policy.table)
    else:
        for (name, a), (_, b) in zip(policy.network.state_dict().items(), loaded.network.state_dict().items(),
                                     strict=True):
            assert torch.equal(a, b), name
        obs = core.observe(core.reset(policy.world.config, np.arange(32)))
        assert np.array_equal(loaded.act(obs), policy.act(obs))
    meta = json.loads((run_dir / CONFIG_FILE).read_text())
    assert meta["algo"] == algo and meta["versions"]["rilnav"] == rilnav.__version__
    assert set(json.loads((run_dir / METRICS_FILE).read_text())) == set(policy.metrics)


def test_load_as_the_wrong_class_is_an_error(saved_runs):
    with pytest.raises(CheckpointError, match="holds a 'il' run, not 'rl'"):
        DQNPolicy.load(saved_runs["il"][1])
    assert isinstance(BCPolicy.load(saved_runs["il"][1]), BCPolicy)
    assert isinstance(TablePolicy.load(saved_runs["qtable"][1]), TablePolicy)


def _copy(run_dir, tmp_path):
    target = tmp_path / "copy"
    target.mkdir()
    for file in run_dir.iterdir():
        (target / file.name).write_bytes(file.read_bytes())
    return target


def _edit_config(run_dir, **changes):
    path = run_dir / CONFIG_FILE
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize("breakage, message", [
    (lambda d: (d / WEIGHTS_FILE).unlink(), "model.safetensors is missing"),
    (lambda d: (d / CONFIG_FILE).unlink(), "config.json is missing"),
    (lambda d: (d / WEIGHTS_FILE).write_bytes((d / WEIGHTS_FILE).read_bytes()[:100]), "not readable safetensors"),
    (lambda d: (d / WEIGHTS_FILE).write_bytes(b""), "not readable safetensors"),
    (lambda d: (d / CONFIG_FILE).write_text('{"format": "rilnav-run", "vers'), "not valid JSON"),
    (lambda d: (d / CONFIG_FILE).write_text('{"format": "something-else"}'), "not a rilnav run config"),
    (lambda d: _edit_config(d, version=7), "run format version 7"),
    (lambda d: _edit_config(d, algo="ppo"), "unknown algo 'ppo'"),
    (lambda d: _edit_config(d, world={"height": -1}), "invalid world"),
    (lambda d: _edit_config(d, world=GridNavConfig(obs_mode="grid").to_dict()), "do not fit the network"),
    (lambda d: _edit_config(d, world=EGO.replace(view_size=3).to_dict()), "has shape"),
    (lambda d: _edit_config(d, seed="x"), "seed='x' must be an integer >= 0"),
    (lambda d: (d / METRICS_FILE).unlink(), "metrics.json is missing"),
    (lambda d: (d / METRICS_FILE).write_text("[1, 2]"), "metrics.json must hold a JSON object"),
    (lambda d: (d / METRICS_FILE).write_text('{"episodes": 1'), "not valid JSON"),
])
def test_broken_run_directories_name_the_problem(saved_runs, tmp_path, breakage, message):
    run_dir = _copy(saved_runs["il"][1], tmp_path)
    breakage(run_dir)
    with pytest.raises(CheckpointError, match=message):
        load(run_dir)


def test_bit_flipped_weights_never_crash(saved_runs, tmp_path):
    run_dir = _copy(saved_runs["il"][1], tmp_path)
    original = (run_dir / WEIGHTS_FILE).read_bytes()
    rng = np.random.default_rng(0)
    for position in rng.integers(0, len(original), size=40):
        data = bytearray(original)
        data[position] ^= 0xFF
        (run_dir / WEIGHTS_FILE).write_bytes(bytes(data))
        try:
            load(run_dir)
        except CheckpointError:
            pass  # a clear error, or (a flip inside a float) a valid but different network


def test_missing_directory(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load(tmp_path / "nope")


def test_nan_weights_are_refused(saved_runs, tmp_path):
    from safetensors.torch import load_file, save_file

    run_dir = _copy(saved_runs["il"][1], tmp_path)
    tensors = load_file(run_dir / WEIGHTS_FILE)
    name = next(iter(tensors))
    tensors[name] = torch.full_like(tensors[name], float("nan"))
    save_file(tensors, run_dir / WEIGHTS_FILE)
    with pytest.raises(CheckpointError, match="NaN"):
        load(run_dir)
