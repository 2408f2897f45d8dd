"""Hyper-parameters set from outside the code (docs/cli.md, "Hyper-parameters"): `--set KEY=VALUE` and a world
file's `[algorithm]` tables reach every config of the named kind, the command line wins, and every bad key or
value is refused in one line before anything runs."""

import json

import pytest

from rilnav.agents import registry
from rilnav.agents.base.overrides import Overrides, parse_value
from rilnav.agents.dqn.config import DQNConfig
from rilnav.experiments.compare import matched_config

EVERY = {name: registry.get(name).config_type for name in registry.names()}
WORLD_FILE = """description = "a small world with its learners' hyper-parameters"

[world]
height = 6
width = 6
n_obstacles = 3
n_agents = 1
max_steps = 30
obs_mode = "egocentric"

[algorithm.dqn]
gamma = 0.99
hidden = [32, 32]
learning_starts = 100
"""


def test_values_are_read_as_toml_writes_them_and_bare_words_as_text():
    assert parse_value("0.99") == 0.99 and parse_value("[64, 64]") == [64, 64] and parse_value("true") is True
    assert parse_value('"mse"') == "mse" and parse_value("cross_entropy") == "cross_entropy"


def test_a_bare_field_belongs_to_the_algorithm_and_a_section_to_every_part_of_its_kind():
    overrides = Overrides.from_settings(["gamma=0.99", "bc.hidden=[64,64]"], "rl")
    assert overrides.tables == {"rl": {"gamma": 0.99}, "bc": {"hidden": [64, 64]}}
    assert overrides.apply("rl", DQNConfig()).gamma == 0.99
    parts = Overrides({"dqn": {"hidden": [64, 64]}, "bc": {"batch_size": 64}})
    for name in ("rl", "ril", "dqfd", "jsrl", "sqil"):
        config = parts.apply(name, EVERY[name]())
        dqn = config if name == "rl" else config.dqn
        assert dqn.hidden == (64, 64), name
    for name in ("il", "ril", "jsrl", "dagger"):
        config = parts.apply(name, EVERY[name]())
        assert (config if name == "il" else config.bc).batch_size == 64, name
    ril = Overrides({"ril": {"dagger_rounds": 1}}).apply("ril", EVERY["ril"]())
    assert ril.dagger_rounds == 1
    assert Overrides({"ril": {"dagger_rounds": 1}}).apply("dagger", EVERY["dagger"]()) == EVERY["dagger"]()


def test_compare_gives_every_learner_its_parts_values():
    ril = Overrides({"dqn": {"gamma": 0.95}}).apply("ril", EVERY["ril"]())
    for name in ("dqfd", "jsrl", "sqil"):
        assert matched_config(name, ril, {"dqn": {"gamma": 0.95}}).dqn.gamma == 0.95
    assert matched_config("sqil", ril, {"dqn": {"hidden": [16]}}).dqn.hidden == (16,)
    with pytest.raises(ValueError, match="dqn is a part of SQILConfig"):
        matched_config("sqil", ril, {"sqil": {"dqn": {}}})


def test_the_command_line_wins_over_the_world_file():
    world = Overrides.from_table({"dqn": {"gamma": 0.99, "hidden": [32, 32]}}, "world w [algorithm]")
    merged = world.merged(Overrides.from_settings(["dqn.gamma=0.5"], None))
    assert merged.tables == {"dqn": {"gamma": 0.5, "hidden": [32, 32]}}


@pytest.mark.parametrize("settings, algo, message", [
    (["gamma"], "rl", "must be KEY=VALUE"),
    (["=1"], "rl", "must be KEY=VALUE"),
    (["a.b.c=1"], "rl", "a key is FIELD or SECTION.FIELD"),
    (["gamma=0.9"], None, "name its section"),
    (["wat.gamma=0.9"], None, "unknown section 'wat'"),
    (["dqn.gama=0.9"], None, "dqn.gama is not a field of DQNConfig: allowed episodes"),
    (["ril.dqn=1"], None, "ril.dqn is a part: set its fields"),
])
def test_bad_keys_are_refused_naming_what_is_allowed(settings, algo, message):
    with pytest.raises(ValueError, match=message):
        Overrides.from_settings(settings, algo).check(EVERY if algo is None else {algo: EVERY[algo]})


@pytest.mark.parametrize("values, message", [({"gamma": 1.5}, "gamma"), ({"hidden": []}, "hidden"),
                                             ({"batch_size": "big"}, "batch_size")])
def test_bad_values_are_the_configs_own_errors_naming_their_source(values, message):
    with pytest.raises(ValueError, match=f"^--set: .*{message}"):
        Overrides({"dqn": values}).apply("rl", DQNConfig())


def test_a_world_files_tables_train_the_learner_and_the_command_line_wins(tmp_path, cli):
    world = tmp_path / "small.toml"
    world.write_text(WORLD_FILE)
    result = cli("train", "rl", "--world", str(world), "--iterations", "20", "--set", "dqn.gamma=0.5",
                 "--no-learning-check", "--no-progress", "--out", "run", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    algorithm = json.loads((tmp_path / "run" / "config.json").read_text())["algo_config"]
    assert (algorithm["gamma"], algorithm["hidden"], algorithm["learning_starts"]) == (0.5, [32, 32], 100)


@pytest.mark.parametrize("table, message", [
    ('[algorithm.dqn]\nhidden = []\n', "hidden=() must be a non-empty list"),
    ('[algorithm.dqn]\nwidths = [64]\n', "dqn.widths is not a field of DQNConfig"),
    ('[algorithm]\ngamma = 0.9\n', "[algorithm] must hold tables by section"),
])
def test_a_bad_table_in_a_world_file_is_one_line_exit_2_and_nothing_written(tmp_path, cli, table, message):
    world = tmp_path / "bad.toml"
    world.write_text(WORLD_FILE.split("[algorithm.dqn]")[0] + table)
    for args in (("train", "rl"), ("compare", "--quick")):
        result = cli(*args, "--world", str(world), "--out", "out", cwd=tmp_path)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and message in result.stderr, result.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["bad.toml"]
