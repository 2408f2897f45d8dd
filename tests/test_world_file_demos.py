"""A demonstrations file as a world's demonstrator (`demonstrations = "FILE"` in a world file): every learner's
demonstrations come from it, only DAgger-style labels still ask the world's expert, and a missing, malformed,
changed or foreign file is refused in one line before anything is written."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from rilnav import demos as demos_io
from rilnav.cli.main import main
from rilnav.experiments.store import ResultsStore
from rilnav.experiments.suite import PREFIX, SuiteConfig, load_worlds, run_suite
from rilnav.expert.collect import collect_demonstrations, file_demonstrations
from rilnav.worlds import WorldError, catalog, from_dict

GRID = "height = 8\nwidth = 8\nn_obstacles = 6\nn_agents = 2\nobs_mode = \"egocentric\"\n"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A world file whose demonstrations are 30 expert episodes recorded in its own world, and the file."""
    folder = tmp_path_factory.mktemp("file-world")
    plain = folder / "plain.toml"
    plain.write_text(f'description = "8x8"\n[world]\n{GRID}')
    data = collect_demonstrations(catalog.get(str(plain)).world, 30, seed=7)
    (folder / "demos").mkdir()
    demos_io.save(data, folder / "demos" / "mine.npz")
    path = folder / "mine.toml"
    path.write_text(f'description = "8x8 from a file"\ndemonstrations = "demos/mine.npz"\n[world]\n{GRID}')
    return path, data


def test_a_world_file_names_its_demonstrations_relative_to_itself(recorded):
    path, data = recorded
    world = catalog.get(str(path)).world
    assert world.demonstrations.path == str((path.parent / "demos" / "mine.npz").resolve())
    assert "demonstrations from mine.npz" in world.describe()
    assert from_dict(world.to_dict()) == world  # run directories and workers rebuild it
    assert world.environment() == catalog.get(str(path.parent / "plain.toml")).world.environment()
    assert "demonstrations" not in catalog.get(str(path)).identity()["train"]  # the hash, not the path


def test_learners_get_the_files_episodes_all_or_a_seeded_subset(recorded):
    path, data = recorded
    world = catalog.get(str(path)).world
    every = collect_demonstrations(world, 2000, seed=0)
    assert every.n_episodes == 30 and np.array_equal(every.actions, data.actions)
    some, again, other = (collect_demonstrations(world, 10, seed=s) for s in (1, 1, 2))
    assert some.n_episodes == 10 and np.array_equal(some.map_seeds, again.map_seeds)
    assert set(some.map_seeds) <= set(data.map_seeds) and not np.array_equal(some.map_seeds, other.map_seeds)


def test_compare_trains_from_the_file(recorded, tmp_path):
    path, data = recorded
    out = tmp_path / "cmp"
    assert main(["compare", "--world", str(path), "--quick", "--algos", "il", "--test-maps", "10",
                 "--no-learning-check", "--out", str(out), "--json", str(tmp_path / "c.json")]) == 0
    import json

    world = json.loads((tmp_path / "c.json").read_text())["config"]["world"]
    assert world["demonstrations_sha256"] == catalog.get(str(path)).world.demonstrations.sha256


def test_a_suite_of_a_file_world_stores_its_hash_and_refuses_a_changed_file(recorded, tmp_path):
    path, data = recorded
    folder = tmp_path / "w"
    shutil.copytree(path.parent, folder)
    config = SuiteConfig(worlds=(str(folder / "mine.toml"),), seeds=1, test_maps=8, episodes=8, num_demos=12,
                         algos=("il",))
    db = tmp_path / "s.db"
    assert run_suite(config, db, workers=1) > 0
    rows = {row["algo"] for row in ResultsStore(db, create=False).rows(PREFIX + "mine")}
    assert rows == {"il", "expert", "random"}  # no "demonstrator" row: a file is not a policy to play
    other = collect_demonstrations(catalog.get(str(folder / "plain.toml")).world, 5, seed=3)
    world = catalog.get(str(folder / "mine.toml")).world
    demos_io.save(other, folder / "demos" / "mine.npz")
    with pytest.raises(WorldError, match="has changed since the world was read"):
        file_demonstrations(world)
    with pytest.raises(ValueError, match="another configuration"):  # new contents, new hash: not these rows
        run_suite(config, db, workers=1)


@pytest.mark.parametrize("case, message", [
    ("missing", "does not exist"),
    ("garbage", "demonstrations file"),
    ("foreign", "was recorded in another world"),
    ("both", "not both"),
])
def test_a_bad_demonstrations_file_is_refused_in_one_line_and_nothing_is_written(recorded, tmp_path, capsys,
                                                                              case, message):
    path, _ = recorded
    world_file = tmp_path / "bad.toml"
    target = tmp_path / "d.npz"
    grid = GRID
    if case == "garbage":
        target.write_bytes(b"not an npz")
    if case == "foreign":
        shutil.copy(path.parent / "demos" / "mine.npz", target)
        grid = GRID.replace("n_agents = 2", "n_agents = 3")
    if case == "both":
        shutil.copy(path.parent / "demos" / "mine.npz", target)
        grid += 'demonstrator = "blind"\n'
    world_file.write_text(f'description = "bad"\ndemonstrations = "d.npz"\n[world]\n{grid}')
    out = tmp_path / "out"
    assert main(["compare", "--world", str(world_file), "--quick", "--algos", "il", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_collecting_in_a_file_world_is_refused(recorded, tmp_path, capsys):
    path, _ = recorded
    out = tmp_path / "x.npz"
    assert main(["demos", "collect", "--world", str(path), "--episodes", "5", "--out", str(out),
                 "--no-progress"]) == 2
    assert "nothing to collect" in capsys.readouterr().err and not out.exists()


def test_a_file_world_without_an_expert_runs_what_needs_no_labels(tmp_path):
    from rilnav.policy import RandomPolicy

    cartpole = tmp_path / "cart.toml"
    cartpole.write_text('description = "CartPole"\nenv = "CartPole-v1"\n')
    world = catalog.get(str(cartpole)).world
    data = collect_demonstrations(world, 4, seed=0, policy=RandomPolicy(0, 2), include_failures=True)
    demos_io.save(data, tmp_path / "cart.npz")
    cartpole.write_text('description = "CartPole"\nenv = "CartPole-v1"\ndemonstrations = "cart.npz"\n')
    assert [named.name for named in load_worlds(SuiteConfig(worlds=(str(cartpole),), algos=("il",)))] == ["cart"]
    with pytest.raises(WorldError, match="has no expert: ril, dagger in world cart needs one$"):
        load_worlds(SuiteConfig(worlds=(str(cartpole),), algos=("dagger",)))
