"""A world's own training budget (its file's `[budget]`: docs/cli.md, "rilnav suite"): the suite trains every DQN
for that many env steps in that world and gives its learners that many demonstrations; worlds whose budgets differ
never share a learner's training; and a bad table is one line, exit 2, nothing written."""

import pytest

from rilnav.agents.dqn.config import DQNConfig
from rilnav.experiments.compare import CompareConfig, ril_config, train_learners
from rilnav.experiments.suite import SuiteConfig, training_key
from rilnav.worlds import catalog
from rilnav.worlds.base import WorldError
from rilnav.worlds.catalog import WorldBudget

WORLD = """description = "a small world with its own budget"

[world]
height = 6
width = 6
n_obstacles = 3
n_agents = 1
max_steps = 30
obs_mode = "egocentric"
"""


def named(tmp_path, text: str, name: str = "small"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return catalog.get(str(path))


def test_a_budget_table_is_read_and_enters_the_worlds_identity(tmp_path):
    world = named(tmp_path, WORLD + "\n[budget]\nenv_steps = 5000\ndemonstrations = 40\n")
    assert world.budget == WorldBudget(env_steps=5000, demonstrations=40)
    assert world.identity()["budget"] == {"env_steps": 5000, "demonstrations": 40}
    assert "budget" not in named(tmp_path, WORLD, "plain").identity()  # no table: the identity of before


@pytest.mark.parametrize("table, message", [
    ("[budget]\nsteps = 5000\n", "[budget] steps is unknown: allowed env_steps, demonstrations"),
    ("[budget]\nenv_steps = 0\n", "env_steps=0 must be an integer"),
    ("[budget]\nenv_steps = 1.5\n", "env_steps=1.5 must be an integer"),
    ("[budget]\ndemonstrations = true\n", "demonstrations=True must be an integer"),
    ("budget = 5000\n", "[budget] must be a table"),
])
def test_a_bad_budget_is_refused_naming_it(tmp_path, table, message):
    text = WORLD.replace("[world]", table + "\n[world]") if not table.startswith("[") else WORLD + "\n" + table
    with pytest.raises(WorldError, match=message.replace("[", r"\[").replace("]", r"\]")):
        named(tmp_path, text)


def test_the_suite_trains_with_a_worlds_budget_in_place_of_its_own(tmp_path):
    world = named(tmp_path, WORLD + "\n[budget]\nenv_steps = 5000\ndemonstrations = 40\n")
    suite = SuiteConfig(episodes=300, updates=800, num_demos=100)
    compare = suite.compare_config(world, ("rl",))
    assert (compare.episodes, compare.updates, compare.env_steps, compare.num_demos) == (None, None, 5000, 40)
    dqn = ril_config(compare).dqn
    assert (dqn.episodes, dqn.iterations, dqn.env_steps) == (None, None, 5000)
    plain = suite.compare_config(named(tmp_path, WORLD, "plain"), ("rl",))
    assert (plain.episodes, plain.updates, plain.env_steps, plain.num_demos) == (300, 800, None, 100)
    quick = SuiteConfig.for_quick().compare_config(world, ("rl",))  # a smoke run keeps its own small budgets
    assert (quick.episodes, quick.env_steps, quick.num_demos) == (150, None, 300)


def test_worlds_that_differ_in_budget_or_hyper_parameters_do_not_share_training(tmp_path):
    plain = named(tmp_path, WORLD, "plain")
    budget = named(tmp_path, WORLD + "\n[budget]\nenv_steps = 5000\n", "budget")
    tuned = named(tmp_path, WORLD + "\n[algorithm.dqn]\ngamma = 0.99\n", "tuned")
    again = named(tmp_path, WORLD.replace("a small world", "the same world"), "again")
    keys = {training_key(world) for world in (plain, budget, tuned)}
    assert len(keys) == 3 and training_key(again) == training_key(plain)


def test_the_suite_plans_the_worlds_with_the_largest_budgets_first(tmp_path):
    from rilnav.experiments.store import ResultsStore
    from rilnav.experiments.suite import plan, run_training_task

    worlds = [named(tmp_path, WORLD.replace("a small world", name) + (f"\n[budget]\nenv_steps = {steps}\n"
                                                                        if steps else ""), name)
              for name, steps in (("none", None), ("small", 5000), ("big", 40000), ("mid", 20000))]
    tasks = plan(SuiteConfig(algos=("rl",), seeds=1), worlds, ResultsStore(tmp_path / "p.db"))
    assert [arguments[0][0].name for function, arguments in tasks if function is run_training_task] == \
        ["big", "mid", "small", "none"]
    from rilnav.experiments.suite import _expected_cost

    big = [world for world in worlds if world.name == "big"]
    assert _expected_cost(big, SuiteConfig())[1] == 40000
    assert _expected_cost(big, SuiteConfig(world_budgets=False))[1] == 0  # a budget not used is not a cost


def test_an_env_step_budget_stops_every_dqn_there():
    world = catalog.get("default").world
    config = CompareConfig(seeds=1, episodes=None, env_steps=1_200, num_demos=20, test_maps=10, algos=("rl",),
                           check_learning=False)
    policies, _ = train_learners(world, config, (0,))
    transitions = policies[0]["rl"].metrics["transitions"]
    assert 1_200 <= transitions < 1_200 + DQNConfig().num_envs  # the last batch of steps may overshoot


def test_a_comparison_needs_some_budget():
    with pytest.raises(ValueError, match="give a budget: episodes, updates or env_steps"):
        CompareConfig(episodes=None)
    with pytest.raises(ValueError, match="env_steps"):
        CompareConfig(env_steps=0)


def test_a_bad_budget_in_a_world_file_is_one_line_exit_2_and_nothing_written(tmp_path, cli):
    world = tmp_path / "bad.toml"
    world.write_text(WORLD + "\n[budget]\nenv_steps = -5\n")
    for args in (("compare", "--quick", "--world", str(world), "--out", "out"),
                 ("suite", "--quick", "--worlds", str(world), "--db", "out.db")):
        result = cli(*args, cwd=tmp_path)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and "env_steps=-5" in result.stderr, result.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["bad.toml"]


def test_compare_takes_an_env_step_budget_from_the_command_line(tmp_path, cli):
    result = cli("compare", "--env-steps", "0", "--out", "out", cwd=tmp_path)
    assert result.returncode == 2 and "--env-steps 0 must be >= 1" in result.stderr
    assert not (tmp_path / "out").exists()


def test_every_shipped_world_has_a_budget_and_ignoring_them_gives_the_suites_own(tmp_path):
    for name in catalog.names():
        assert catalog.get(name).budget.env_steps, name
    rooms = catalog.get("rooms")
    assert SuiteConfig().compare_config(rooms, ("rl",)).env_steps == rooms.budget.env_steps
    ignored = SuiteConfig(world_budgets=False)
    compare = ignored.compare_config(rooms, ("rl",))
    assert (compare.episodes, compare.updates, compare.env_steps) == (1000, 8000, None)
    assert ignored.config_hash(rooms) != SuiteConfig().config_hash(rooms)  # a resume never mixes the two
