"""GridNavConfig: defaults, validation messages, layouts overriding fields, TOML loading."""

import pytest

from rilnav import GridNavConfig

CORRIDOR = """
A..X
.o.X
...G
"""


def test_defaults_match_the_issue():
    c = GridNavConfig()
    assert (c.height, c.width, c.n_obstacles, c.n_agents, c.max_steps) == (10, 10, 10, 3, 100)
    assert (c.reward_goal, c.reward_collision, c.reward_step) == (1.0, -1.0, -0.01)
    assert c.collision_ends_episode is True and c.wall_is_obstacle is False
    assert (c.obs_mode, c.view_size, c.layout) == ("grid", 5, None)


@pytest.mark.parametrize(
    "fields, names",
    [
        ({"height": -3}, ["height", "-3"]),
        ({"width": 0}, ["width", "0"]),
        ({"height": 1, "width": 1}, ["at least 2 cells"]),
        ({"height": 2.5}, ["height", "2.5", "integer"]),
        ({"n_obstacles": -1}, ["n_obstacles", "-1"]),
        ({"n_obstacles": 90}, ["n_obstacles", "90", "too many obstacles", "10x10"]),
        ({"n_obstacles": 41}, ["n_obstacles", "41", "at most"]),
        ({"height": 3, "width": 3, "n_obstacles": 0, "n_agents": 8}, ["n_agents", "8"]),
        ({"n_agents": -2}, ["n_agents", "-2"]),
        ({"max_steps": 0}, ["max_steps", "0"]),
        ({"reward_goal": float("nan")}, ["reward_goal", "nan", "finite"]),
        ({"reward_step": "x"}, ["reward_step", "'x'"]),
        ({"collision_ends_episode": 1}, ["collision_ends_episode", "true or false"]),
        ({"wall_is_obstacle": "yes"}, ["wall_is_obstacle"]),
        ({"obs_mode": "pixels"}, ["obs_mode", "'pixels'", "'grid'", "'egocentric'"]),
        ({"view_size": 4}, ["view_size", "4", "odd"]),
        ({"view_size": 0}, ["view_size", "0"]),
        ({"min_goal_distance": 0}, ["min_goal_distance", "0"]),
        ({"min_goal_distance": 19}, ["min_goal_distance", "19", "between 1 and 18"]),
        ({"layout": "A.Z\n..G"}, ["layout", "line 1, column 3", "'Z'"]),
        ({"layout": 42}, ["layout", "str"]),
    ],
)
def test_invalid_values_name_field_value_and_what_is_allowed(fields, names):
    with pytest.raises(ValueError) as error:
        GridNavConfig(**fields)
    for name in names:
        assert name in str(error.value)


def test_layout_overrides_size_obstacles_and_agents():
    c = GridNavConfig(layout=CORRIDOR, height=50, width=50, n_obstacles=0, n_agents=9)
    assert (c.height, c.width, c.n_obstacles, c.n_agents) == (3, 4, 2, 1)
    assert c.parsed_layout.start == (0, 0) and c.parsed_layout.goal == (2, 3)


def test_frozen_and_replace_revalidates():
    c = GridNavConfig()
    with pytest.raises(AttributeError):
        c.height = 5  # type: ignore[misc]
    assert c.replace(n_agents=0).n_agents == 0
    with pytest.raises(ValueError, match="max_steps"):
        c.replace(max_steps=-1)
    with pytest.raises(ValueError, match="unknown config field.*colour"):
        c.replace(colour="red")


def test_dict_round_trip():
    c = GridNavConfig(layout=CORRIDOR, reward_step=-0.05)
    assert GridNavConfig.from_dict(c.to_dict()) == c


def test_toml_top_level_and_world_table(tmp_path):
    flat = tmp_path / "flat.toml"
    flat.write_text('height = 6\nwidth = 7\nn_obstacles = 4\nreward_goal = 2\nobs_mode = "egocentric"\n')
    c = GridNavConfig.from_toml(flat)
    assert (c.height, c.width, c.n_obstacles, c.reward_goal, c.obs_mode) == (6, 7, 4, 2.0, "egocentric")
    table = tmp_path / "table.toml"
    table.write_text(f'[world]\nlayout = """{CORRIDOR}"""\nmax_steps = 30\n')
    c = GridNavConfig.from_toml(table)
    assert (c.height, c.width, c.max_steps) == (3, 4, 30)


def test_toml_layout_file_is_relative_to_the_config(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "corridor.txt").write_text(CORRIDOR)
    config = tmp_path / "world.toml"
    config.write_text('layout_file = "maps/corridor.txt"\n')
    assert GridNavConfig.from_toml(config).n_agents == 1


@pytest.mark.parametrize(
    "text, message",
    [
        ("height = ", "not valid TOML"),
        ("colour = 'red'\n", "unknown config field(s) colour"),
        ("height = -1\n", "height=-1"),
        ("world = 3\n", "[world] must be a table"),
        ("layout_file = 'missing.txt'\n", "cannot be read"),
        ("[world]\nheight = 4\n[other]\nx = 1\n", "outside [world]"),
    ],
)
def test_bad_toml_files_raise_value_error_naming_the_file(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as error:
        GridNavConfig.from_toml(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_missing_toml_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        GridNavConfig.from_toml(tmp_path / "nope.toml")
