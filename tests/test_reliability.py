"""Reliability: hostile files never run code, crash deep inside or change a file; bad CLI input (unwritable
places, a full disk) gives one line and exit 2 with nothing half-written; the same command gives the same
results; and under load the vector env keeps its invariants and a 200-cell sweep loses no row."""

import errno
import json
import os
import pickle
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rilnav import GridNavConfig
from rilnav.agents.api import load
from rilnav.agents.base.run_dir import CheckpointError
from rilnav.cli.main import main
from rilnav.demos import DemosError
from rilnav.demos import load as load_demos
from rilnav.env import core
from rilnav.env.layouts import parse_layout
from rilnav.env.vector import GridNavVectorEnv

FUZZ = settings(max_examples=300, deadline=2000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
"""Derandomized: the same examples every run; a 2 s deadline per example catches a hang."""
MAP_CHARACTERS = st.sampled_from(list("AGXo.\n \t#x0"))


@FUZZ
@given(text=st.text(MAP_CHARACTERS, max_size=80))
def test_any_text_map_is_a_valid_world_or_a_value_error(text):
    try:
        layout = parse_layout(text)
    except ValueError as error:
        assert str(error) and "\n" not in str(error)
        return
    world = GridNavConfig(layout=text)
    assert (world.height, world.width) == layout.obstacle_mask().shape
    state = core.reset(world, np.arange(3, dtype=np.uint64))
    core.step(state, np.zeros(3, dtype=np.int64))


TOML_PIECES = st.sampled_from([
    "height = 5\n", "width = 4\n", "n_obstacles = 300\n", "n_agents = -1\n", "obs_mode = \"grid\"\n",
    "obs_mode = 3\n", "[world]\n", "max_steps = 1e9\n", "layout = \"A.G\"\n", "layout_file = \"nope.txt\"\n",
    "unknown = 1\n", "height = \"ten\"\n", "= =\n", "[world\n", "reward_goal = nan\n", "view_size = 4\n",
    "collision_ends_episode = \"yes\"\n", "\x00", "height = 99999999999999999999\n",
])


@FUZZ
@given(pieces=st.lists(TOML_PIECES, max_size=6), noise=st.binary(max_size=12))
def test_any_toml_config_is_a_valid_world_or_a_value_error_naming_the_file(tmp_path_factory, pieces, noise):
    path = tmp_path_factory.mktemp("toml") / "world.toml"
    data = "".join(pieces).encode() + noise
    path.write_bytes(data)
    try:
        world = GridNavConfig.from_toml(path)
    except ValueError as error:
        assert str(path) in str(error) or "=" in str(error), error
        assert "\n" not in str(error).strip()
    else:
        assert world.height * world.width >= 2
    assert path.read_bytes() == data


REAL_TOML = (b'# a world\n[world]\nheight = 8\nwidth = 9\nn_obstacles = 6\nn_agents = 2\nobs_mode = "egocentric"\n'
             b'view_size = 5\nmax_steps = 60\nreward_step = -0.02\ncollision_ends_episode = false\n')
REAL_MAP = b"A...X\n.o..X\n..X..\no...G\n"


def _damaged_copies(data: bytes, seed: int):
    """Every truncation of `data`, and 200 copies with one bit flipped."""
    rng = np.random.default_rng(seed)
    yield from (data[:cut] for cut in range(len(data)))
    for position in rng.integers(0, len(data), size=200):
        flipped = bytearray(data)
        flipped[position] ^= 1 << int(rng.integers(0, 8))
        yield bytes(flipped)


def test_truncated_and_bit_flipped_configs_and_maps_are_valid_or_one_line_errors(tmp_path):
    path = tmp_path / "world.toml"
    for data in _damaged_copies(REAL_TOML, 1):
        path.write_bytes(data)
        try:
            GridNavConfig.from_toml(path)
        except ValueError as error:
            assert str(path) in str(error) and "\n" not in str(error).strip()
        assert path.read_bytes() == data
    for data in _damaged_copies(REAL_MAP, 2):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            continue  # the CLI refuses undecodable map files before parsing (test_cli)
        try:
            GridNavConfig(layout=text)
        except ValueError as error:
            assert str(error) and "\n" not in str(error).strip()


class _Marker:
    """Unpickling this would create a file: proof that a loader ran code from a file."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_demonstrations_file_with_a_pickled_object_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.npz"
    with zipfile.ZipFile(path, "w") as archive:
        with archive.open("observations.npy", "w") as member:
            np.lib.format.write_array(member, np.array([_Marker(str(marker))], dtype=object), allow_pickle=True)
    before = path.read_bytes()
    with pytest.raises(DemosError):
        load_demos(path)
    assert not marker.exists() and path.read_bytes() == before


def test_a_run_directory_with_pickled_weights_is_refused_without_running_them(tmp_path):
    import rilnav

    run = rilnav.train("il", GridNavConfig(obs_mode="egocentric"), num_demos=20).save(tmp_path / "run")
    marker = tmp_path / "ran"
    (run / "model.safetensors").write_bytes(pickle.dumps(_Marker(str(marker))))
    with pytest.raises(CheckpointError, match="not readable safetensors"):
        load(run)
    assert not marker.exists()


def _one_line_exit_2(capsys, args, message):
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err, err


@pytest.mark.parametrize("args", [
    ["demos", "collect", "--episodes", "5", "--out", "/proc/rilnav-d.npz", "--no-progress"],
    ["train", "il", "--num-demos", "5", "--out", "/proc/rilnav-run"],
    ["train", "rl", "--episodes", "5", "--out", "/proc/rilnav-run", "--no-progress"],
    ["compare", "--quick", "--out", "/proc/rilnav-compare"],
    ["sweep", "episodes", "--db", "/proc/rilnav.db", "--no-progress"],
    ["reproduce", "--quick", "--out", "/proc/rilnav-reproduce", "--no-progress"],
    ["env", "show", "--gif", "/proc/rilnav.gif"],
])
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc is Linux's")
def test_an_unwritable_output_is_refused_before_any_work(capsys, args):
    """/proc takes no new files, even from root (for whom a read-only directory is writable)."""
    _one_line_exit_2(capsys, args, "/proc")


@pytest.mark.skipif(os.geteuid() == 0 if hasattr(os, "geteuid") else True, reason="root writes anywhere")
def test_a_read_only_output_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        _one_line_exit_2(capsys, ["demos", "collect", "--episodes", "5", "--out", str(folder / "d.npz"),
                                  "--no-progress"], "not writable")
    finally:
        folder.chmod(0o700)
    assert not list(folder.iterdir())


def test_a_full_disk_leaves_the_existing_file_and_no_temporary(tmp_path, capsys, monkeypatch):
    out = tmp_path / "d.npz"
    assert main(["demos", "collect", "--episodes", "5", "--out", str(out), "--no-progress"]) == 0
    before = out.read_bytes()
    capsys.readouterr()

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)  # the moment a real full disk reports it, before the rename
    _one_line_exit_2(capsys, ["demos", "collect", "--episodes", "7", "--out", str(out), "--no-progress"],
                     "No space left on device")
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]


def _rilnav(*args, cwd):
    result = subprocess.run([sys.executable, "-m", "rilnav", *args], cwd=cwd, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    return result


SMALL_TOML = 'height = 6\nwidth = 6\nn_obstacles = 3\nn_agents = 2\nmax_steps = 30\nobs_mode = "egocentric"\n'


@pytest.mark.slow
def test_the_same_command_twice_gives_identical_demonstrations_weights_and_metrics(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    for name in ("a", "b"):
        _rilnav("demos", "collect", "--episodes", "60", "--config", "small.toml", "--seed", "4", "--out",
                f"{name}.npz", "--no-progress", cwd=tmp_path)
        _rilnav("train", "il", "--demos", f"{name}.npz", "--config", "small.toml", "--seed", "4", "--out",
                f"il_{name}", "--no-learning-check", cwd=tmp_path)  # (whether they learn is not the point here)
        _rilnav("train", "rl", "--config", "small.toml", "--episodes", "80", "--seed", "4", "--out", f"rl_{name}",
                "--no-progress", "--no-learning-check", cwd=tmp_path)
        for algo in ("il", "rl"):
            _rilnav("eval", f"{algo}_{name}", "--test-maps", "100", "--json", f"{algo}_{name}.json", cwd=tmp_path)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    for algo in ("il", "rl"):
        assert (tmp_path / f"{algo}_a" / "model.safetensors").read_bytes() == \
            (tmp_path / f"{algo}_b" / "model.safetensors").read_bytes()
        metrics = [json.loads((tmp_path / f"{algo}_{name}.json").read_text()) for name in ("a", "b")]
        for m in metrics:
            m.pop("time_to_goal_seconds")  # wall-clock time, the one figure that is not reproducible
        assert metrics[0] == metrics[1]


def _check_invariants(world, state, reward, terminated, truncated, info, autoreset):
    height, width = world.height, world.width
    for cells in (state.agent[:, None, :], state.goal[:, None, :], state.others):
        assert (cells >= 0).all() and (cells[..., 0] < height).all() and (cells[..., 1] < width).all()
    rows = np.arange(state.batch_size)[:, None]
    assert not state.obstacles[rows, state.others[..., 0], state.others[..., 1]].any()
    assert not state.obstacles[rows[:, 0], state.agent[:, 0], state.agent[:, 1]].any()
    assert not ((state.others == state.goal[:, None, :]).all(axis=2)).any()
    flat = state.others[..., 0] * width + state.others[..., 1]
    ordered = np.sort(flat, axis=1)
    assert not (ordered[:, 1:] == ordered[:, :-1]).any()  # no two moving agents share a cell
    assert ((state.steps >= 0) & (state.steps <= world.max_steps)).all()
    live = ~autoreset
    success, collision = info["success"][live], info["collision"][live]
    expected = world.reward_step + world.reward_goal * success + world.reward_collision * collision
    assert np.allclose(reward[live], expected) and (reward[autoreset] == 0).all()
    assert (terminated[live] == (success | collision)).all() and not (success & collision).any()
    assert (~truncated[live] | (state.steps[live] == world.max_steps)).all()
    assert (state.agent[live][success] == state.goal[live][success]).all()


@pytest.mark.slow
def test_soak_ten_million_random_steps_keep_the_invariants():
    world = GridNavConfig()
    envs = GridNavVectorEnv(num_envs=4096, config=world)
    obs, _ = envs.reset(seed=12345)
    rng = np.random.default_rng(0)
    autoreset = np.zeros(envs.num_envs, dtype=np.bool_)
    steps = 0
    while steps < 10_000_000:
        obs, reward, terminated, truncated, info = envs.step(rng.integers(0, 4, size=envs.num_envs))
        _check_invariants(world, envs.state, reward, terminated, truncated, info, autoreset)
        assert obs.dtype == np.uint8 and obs.shape == (4096, *core.observation_shape(world))
        assert obs.max() <= 1
        autoreset = terminated | truncated
        steps += envs.num_envs
    assert int(envs.state.episode.sum()) > 100_000


@pytest.mark.slow
def test_a_sweep_of_200_tiny_cells_through_the_process_backend_has_every_row(tmp_path):
    from rilnav.agents.integration.gate_config import GateConfig
    from rilnav.agents.ril.ril import RILConfig
    from rilnav.experiments.store import ResultsStore
    from rilnav.experiments.sweep import SweepConfig, run_sweep
    from rilnav.worlds import as_world

    world = as_world(GridNavConfig(height=5, width=5, n_obstacles=2, n_agents=1, obs_mode="egocentric", max_steps=20))
    ril = RILConfig(fine_tune_episodes=0, dagger_rounds=0,
                    gate=GateConfig(generations=1, population=2, elites=1, train_maps=4, rounds=1, states=40,
                                    rollouts=2, selection_maps=4))
    config = SweepConfig("demos", xs=tuple(range(2, 52, 2)), seeds=4, test_maps=10, ril=ril, episodes=5)
    assert run_sweep(world, config, tmp_path / "r.db", workers=2) == 200 + 1 + 4
    rows = ResultsStore(tmp_path / "r.db").rows("demos")
    cells = [(r["algo"], r["x"], r["seed"]) for r in rows]
    assert len(cells) == len(set(cells)) == 200
    assert set(cells) == {(a, x, s) for a in ("il", "ril") for x in config.xs for s in range(4)}
