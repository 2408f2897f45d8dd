"""The suite's worlds (rooms generator, demonstrators, named worlds), `rilnav suite` and its leaderboard."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from rilnav.cli.main import main
from rilnav.env import core
from rilnav.env.config import GridNavConfig, wall_lines
from rilnav.experiments.leaderboard import build_leaderboard, load_boards
from rilnav.experiments.store import ResultsStore
from rilnav.experiments.suite import PREFIX, SuiteConfig, run_suite
from rilnav.expert.planner import ExpertPolicy, ShortestPathPolicy
from rilnav.worlds import WorldError, catalog, from_dict
from rilnav.worlds.gridnav import GridNavWorld

ROOMS = GridNavConfig(height=14, width=14, generator="rooms", room_size=4, n_obstacles=6, n_agents=6,
                      min_goal_distance=8)


# ------------------------------------------------------------------------------------------------ rooms


def _reachable(obstacles: np.ndarray, start, goal) -> bool:
    seen, queue = {tuple(start)}, deque([tuple(start)])
    while queue:
        row, col = queue.popleft()
        if (row, col) == tuple(goal):
            return True
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            r, c = row + dr, col + dc
            if 0 <= r < obstacles.shape[0] and 0 <= c < obstacles.shape[1] and not obstacles[r, c] \
                    and (r, c) not in seen:
                seen.add((r, c))
                queue.append((r, c))
    return False


def test_rooms_maps_have_walls_with_one_door_per_wall_and_a_reachable_goal():
    state = core.reset(ROOMS.replace(n_obstacles=0), np.arange(50))
    rows = cols = wall_lines(14, 4)
    assert rows == (4, 9)
    bands = [(0, 4), (5, 9), (10, 14)]
    for i in range(50):
        obstacles = state.obstacles[i]
        for line in rows:  # a wall along a row: exactly one open cell per band of columns
            for first, end in bands:
                assert (~obstacles[line, first:end]).sum() == 1
        for line in cols:
            for first, end in bands:
                assert (~obstacles[first:end, line]).sum() == 1
        for line in rows:  # wall crossings stay closed
            for other in cols:
                assert obstacles[line, other]
        assert _reachable(obstacles, state.agent[i], state.goal[i])
        assert abs(state.agent[i] - state.goal[i]).sum() >= 8
        assert not obstacles[tuple(state.agent[i])] and not obstacles[tuple(state.goal[i])]
        for mover in state.others[i]:
            assert not obstacles[tuple(mover)]


def test_rooms_maps_are_a_function_of_the_seed_alone():
    together = core.reset(ROOMS, np.arange(20))
    alone = core.reset(ROOMS, [13])
    np.testing.assert_array_equal(together.obstacles[13], alone.obstacles[0])
    np.testing.assert_array_equal(together.others[13], alone.others[0])
    assert not np.array_equal(together.obstacles[0], together.obstacles[1])


def test_rooms_fields_are_validated_and_random_worlds_keep_their_identity():
    with pytest.raises(ValueError, match="generator='mazes' is unknown"):
        GridNavConfig(generator="mazes")
    with pytest.raises(ValueError, match="room_size=5 leaves one room"):
        GridNavConfig(generator="rooms", room_size=5)
    with pytest.raises(ValueError, match="room_size=1"):
        GridNavConfig(generator="rooms", room_size=1)
    assert "generator" not in GridNavConfig().to_dict()  # results keyed by a random world's config are unchanged
    assert GridNavConfig.from_dict(ROOMS.to_dict()) == ROOMS
    assert GridNavConfig.from_dict(GridNavConfig(room_size=3).to_dict()).room_size == 3
    assert GridNavConfig().replace(generator="rooms", room_size=3).generator == "rooms"


def test_rooms_worlds_hold_movers_on_every_free_cell_doors_included_and_no_more():
    # 9x9 with room_size 4: four rooms of 16 cells and 4 doors, so 68 free cells, two of them start and goal
    full = GridNavConfig(height=9, width=9, generator="rooms", n_obstacles=2, n_agents=64)
    state = core.reset(full, np.arange(5))
    assert (state.others >= 0).all() and len(np.unique(state.others[0], axis=0)) == 64
    with pytest.raises(ValueError, match=r"n_agents=67 is out of range: allowed between 0 and 66 .*68 free cells"):
        GridNavConfig(height=9, width=9, generator="rooms", n_obstacles=0, n_agents=67)
    with pytest.raises(ValueError, match=r"n_obstacles=3 is out of range: allowed between 0 and 2"):
        GridNavConfig(height=9, width=9, generator="rooms", n_obstacles=3, n_agents=64)


# ------------------------------------------------------------------------------------------------ demonstrators


def test_a_world_gives_its_demonstrator_to_learners_and_its_planner_as_the_reference():
    config = GridNavConfig(obs_mode="egocentric")
    blind = GridNavWorld(config, demonstrator="blind")
    assert type(blind.expert()) is ShortestPathPolicy and type(blind.planner()) is ExpertPolicy
    assert type(GridNavWorld(config).expert()) is ExpertPolicy
    assert from_dict(blind.to_dict()) == blind and blind != GridNavWorld(config)
    assert GridNavWorld(config).to_dict() == config.to_dict()
    with pytest.raises(ValueError, match="demonstrator='oracle' is unknown"):
        GridNavWorld(config, demonstrator="oracle")
    with pytest.raises(ValueError, match="demo_noise=1.5"):
        GridNavWorld(config, demonstrator="noisy", demo_noise=1.5)


def test_the_noisy_demonstrator_takes_random_actions_at_its_rate_and_per_env_state():
    config = GridNavConfig(height=20, width=20, n_obstacles=0, n_agents=0)
    noisy = GridNavWorld(config, demonstrator="noisy", demo_noise=0.25).expert()
    state = core.reset(config, np.arange(4000))
    planned, taken = ExpertPolicy(config).act_state(state), noisy.act_state(state)
    # a random action equals the planned one a quarter of the time: 0.25 * 3/4 of the actions differ
    assert abs((planned != taken).mean() - 0.25 * 0.75) < 0.02
    np.testing.assert_array_equal(noisy.act_state(state.select(slice(10, 20))), taken[10:20])
    state.steps[:] = 5  # another step of the same episodes draws anew
    assert (noisy.act_state(state) != taken).any()


def test_demonstrations_keep_the_world_they_were_recorded_with(tmp_path):
    from rilnav import demos
    from rilnav.expert.collect import collect_demonstrations

    world = catalog.get("blind-demos").world
    recorded = collect_demonstrations(world, 20, seed=0)
    path = tmp_path / "blind.npz"
    demos.save(recorded, path)
    assert demos.load(path).world == world


# ------------------------------------------------------------------------------------------------ named worlds


def test_every_shipped_world_loads_and_its_expert_reaches_the_target():
    names = catalog.names()
    assert names[:9] == ("default", "crowded", "large", "rooms", "blind-demos", "noisy-demos", "rooms-blind",
                         "large-blind", "transfer")
    for name in names:
        named = catalog.get(name)
        assert named.description and named.expert_success >= 0.95
    transfer = catalog.get("transfer")
    assert transfer.is_transfer and transfer.world == catalog.get("default").world
    assert transfer.test_world == catalog.get("large").world


def test_each_grid_world_file_states_its_experts_measured_success():
    from rilnav.evaluate import evaluate
    from rilnav.worlds.gridnav import GridNavWorld

    for name in catalog.names():
        named = catalog.get(name)
        if not isinstance(named.test_world, GridNavWorld):
            continue
        world = named.test_world
        measured = evaluate(world.planner(), world, world.seeds.test(200)).success_rate
        assert measured >= 0.93 and abs(measured - named.expert_success) <= 0.04, (name, measured)


@pytest.mark.parametrize("text, message", [
    ('description = "x"\n[world]\nheight = -3\n', "height=-3"),
    ('description = "x"\n[world]\ncolour = 1\n', "unknown config field"),
    ('description = "x"\nflavour = 1\n[world]\n', "unknown key"),
    ('[world]\n', "description"),
    ('description = "x"\ntrain = "default"\n', "exactly one of"),
    ('description = "x"\ntrain = "default"\ntest = "nowhere"\n', "'nowhere' is not a shipped world"),
    ('description = "x"\n[world]\ndemonstrator = "oracle"\n', "demonstrator='oracle'"),
    ('description = "x"\n[env_kwargs]\nmax_steps = 9\n[world]\n', "env_kwargs belongs beside env"),
    ('description = "x"\nenv = "CartPole-v1"\nenv_kwargs = 3\n', "env_kwargs must be a table"),
    ('description = "x"\nenv = "CartPole-v1"\n[env_kwargs]\nlength = 9\n', "env_kwargs {'length': 9} rejected"),
])
def test_a_bad_world_file_is_refused_naming_the_field(tmp_path, text, message):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(WorldError, match=message):
        catalog.get(str(path))


def test_a_world_file_passes_its_env_kwargs_to_the_env_and_keeps_them_in_its_identity(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text('description = "x"\nenv = "CartPole-v1"\n[env_kwargs]\nmax_episode_steps = 40\n')
    named = catalog.get(str(path))
    assert named.world.max_steps == 40 and named.world.to_dict()["kwargs"] == {"max_episode_steps": 40}
    assert named.identity()["train"]["kwargs"] == {"max_episode_steps": 40}  # a suite database keys on them


def test_the_shipped_minigrid_16x16_world_has_a_256_step_limit_natively_and_in_its_reference():
    pytest.importorskip("minigrid")
    named = catalog.get("minigrid-16x16")
    assert named.world.max_steps == 256 and named.world.to_dict()["kind"] == "dynamic-obstacles"
    assert named.reference.make_env().unwrapped.max_steps == 256  # MiniGrid's own env, where the suite checks


def test_an_unknown_world_names_the_choices():
    with pytest.raises(WorldError, match="world 'nowhere' is unknown: allowed default, crowded"):
        catalog.get("nowhere")


# ------------------------------------------------------------------------------------------------ suite


TINY = {"seeds": 1, "test_maps": 12, "episodes": 12, "num_demos": 12, "algos": ("rl", "il"), "world_budgets": False}


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory):
    db = tmp_path_factory.mktemp("suite") / "suite.db"
    written = run_suite(SuiteConfig(worlds=("default", "transfer", "blind-demos"), **TINY), db, workers=1)
    return db, written


def test_the_suite_stores_every_row_once_and_resumes_with_nothing_to_do(tiny_db):
    db, written = tiny_db
    store = ResultsStore(db, create=False)
    rows = store.rows()
    keys = [(r["sweep"], r["algo"], r["seed"]) for r in rows]
    assert written == len(rows) == len(set(keys))
    assert {k for k in keys if k[0] == PREFIX + "blind-demos"} == {
        (PREFIX + "blind-demos", algo, 0) for algo in ("expert", "demonstrator", "random", "rl", "il")}
    assert {k for k in keys if k[0] == PREFIX + "transfer"} == {
        (PREFIX + "transfer", algo, 0) for algo in ("expert", "random", "rl", "il")}
    assert len(store.episodes()) == len(rows)  # every row keeps its per-map outcomes
    assert run_suite(SuiteConfig(worlds=("default", "transfer", "blind-demos"), **TINY), db, workers=1) == 0


def test_transfer_shares_its_training_with_default_and_tests_in_large(tiny_db):
    db, _ = tiny_db
    store = ResultsStore(db, create=False)
    default = {r["algo"]: r for r in store.rows(PREFIX + "default")}
    transfer = {r["algo"]: r for r in store.rows(PREFIX + "transfer")}
    assert transfer["rl"]["details"]["train_seconds"] == default["rl"]["details"]["train_seconds"]
    # the same policy on other maps (20x20) gives other outcomes
    episodes = store.episodes()
    assert episodes[(PREFIX + "default", "rl", 0, 0)] != episodes[(PREFIX + "transfer", "rl", 0, 0)]


def test_worlds_that_differ_in_their_demonstrator_share_rl_and_sharing_changes_no_row(tiny_db, tmp_path):
    db, _ = tiny_db
    store = ResultsStore(db, create=False)
    episodes = store.episodes()
    default = {r["algo"]: r for r in store.rows(PREFIX + "default")}
    blind = {r["algo"]: r for r in store.rows(PREFIX + "blind-demos")}
    assert blind["rl"]["details"] == default["rl"]["details"] and blind["rl"]["details"]["shared"]
    assert episodes[(PREFIX + "blind-demos", "rl", 0, 0)] == episodes[(PREFIX + "default", "rl", 0, 0)]
    assert "shared" not in blind["il"]["details"]  # IL learns from each world's own demonstrator
    assert episodes[(PREFIX + "blind-demos", "il", 0, 0)] != episodes[(PREFIX + "default", "il", 0, 0)]
    alone = tmp_path / "alone.db"
    run_suite(SuiteConfig(worlds=("blind-demos",), **TINY), alone, workers=1)
    alone_episodes = ResultsStore(alone, create=False).episodes()
    for algo in ("rl", "il"):
        key = (PREFIX + "blind-demos", algo, 0, 0)
        assert alone_episodes[key] == episodes[key]


def test_a_task_trains_only_the_missing_learners_of_each_demonstrator(tmp_path, monkeypatch):
    from rilnav.experiments import suite

    calls, real = [], suite.train_learners

    def recording(world, config, seeds, given=None):
        fresh = tuple(name for name in config.trained if any(name not in (given or {}).get(seed, {}) for seed in seeds))
        if fresh:  # what this call really trains
            calls.append((getattr(world, "demonstrator", None), fresh))
        return real(world, config, seeds, given)

    monkeypatch.setattr(suite, "train_learners", recording)
    db = tmp_path / "s.db"
    run_suite(SuiteConfig(worlds=("default", "blind-demos"), **{**TINY, "algos": ("il",)}), db, workers=1)
    assert calls == [("expert", ("il",)), ("blind", ("il",))]  # no RL, nothing else
    calls.clear()
    run_suite(SuiteConfig(worlds=("default", "blind-demos"), **TINY), db, workers=1)  # adds rl only
    assert calls == [("expert", ("rl",))]  # once, for both demonstrators


def test_the_plan_runs_the_dearest_training_tasks_first_with_their_seeds_together(tmp_path):
    from rilnav.experiments.suite import load_worlds, plan, run_training_task

    pytest.importorskip("minigrid")
    config = SuiteConfig(worlds=("crowded", "default", "blind-demos", "minigrid-8x8"), **{**TINY, "seeds": 2})
    tasks = [arguments for function, arguments in plan(config, load_worlds(config), ResultsStore(tmp_path / "p.db"))
             if function is run_training_task]
    order = [([named.name for named in group], seeds) for group, _, seeds, _ in tasks]
    # (MiniGrid's worlds run on rilnav's native core now, as fast as GridNav's: the group that trains for two worlds
    # is the dearest; a world stepped in Python would come first)
    assert order == [(["default", "blind-demos"], (0, 1)), (["crowded"], (0, 1)), (["minigrid-8x8"], (0, 1))]


def test_a_suite_database_made_with_another_configuration_is_refused(tiny_db, tmp_path):
    db, _ = tiny_db
    before = ResultsStore(db, create=False).rows()
    with pytest.raises(ValueError, match="holds sweep 'suite:blind-demos' run with another configuration"):
        run_suite(SuiteConfig(worlds=("blind-demos", "default"), **{**TINY, "episodes": 13}), db, workers=1)
    assert ResultsStore(db, create=False).rows() == before
    assert set(ResultsStore(db, create=False).sweep_hashes()) == {PREFIX + n for n in ("default", "transfer",
                                                                                      "blind-demos")}
    # a world whose file changed is another configuration too (its identity is in the hash)
    assert SuiteConfig(**TINY).config_hash(catalog.get("default")) != \
        SuiteConfig(**TINY).config_hash(catalog.get("blind-demos"))


def test_the_leaderboard_ranks_learners_per_world_and_says_where_ril_is_absent(tiny_db, tmp_path):
    db, _ = tiny_db
    boards = {b.name: b for b in load_boards(db)}
    assert list(boards) == ["default", "blind-demos", "transfer"]  # the shipped order
    board = boards["blind-demos"]
    assert set(board.learners) == {"rl", "il"} and set(board.references) == {"expert", "demonstrator", "random"}
    best = board.ranked[0]
    assert board.learners[best]["success_rate"]["mean"] >= board.learners[board.ranked[1]]["success_rate"]["mean"]
    paths = build_leaderboard(db, tmp_path / "board")
    text = (tmp_path / "board" / "LEADERBOARD.md").read_text()
    assert [p.name for p in paths] == ["leaderboard_success_rate.png", "leaderboard_collision_rate.png",
                                       "LEADERBOARD.md"]
    assert "| blind-demos |" in text and "**" in text and "expert − best" in text
    # the tiny run ignored the worlds' budgets: its table says what it trained for instead
    assert board.budget == ("12 episodes or 8,000 updates, whichever first", "12", "ratio 0.5, gamma 0.97")
    assert "| blind-demos | 12 episodes or 8,000 updates, whichever first | 12 | ratio 0.5, gamma 0.97 |" in text


def test_the_leaderboard_gives_a_worlds_env_step_budget():
    from rilnav.experiments.leaderboard import budget_cells

    config = {"num_demos": 2000, "ril": {"dqn": {"env_steps": 40000, "episodes": None, "iterations": None,
                                                 "replay_ratio": 0.5, "gamma": 0.97}}}
    assert budget_cells(config) == ("40,000 env steps", "2,000", "ratio 0.5, gamma 0.97")
    assert budget_cells({}) == ("-", "-", "-")


# ------------------------------------------------------------------------------------------------ CLI


def test_the_update_cap_stops_every_dqn_learner_at_the_same_compute():
    from rilnav.experiments.compare import train_learners

    config = SuiteConfig(worlds=("default",), episodes=1000, updates=120, world_budgets=False, num_demos=20,
                         test_maps=5, algos=("rl", "sqil"))
    named = catalog.get("default")
    policies, _ = train_learners(named.world, config.compare_config(named, ("rl", "sqil")), (0,))
    policies = policies[0]
    assert policies["rl"].metrics["updates"] == 120 and policies["rl"].metrics["episodes"] < 1000
    assert policies["sqil"].metrics["updates"] == 120
    assert "updates" not in SuiteConfig(updates=None).identity(named)
    assert SuiteConfig().config_hash(named) != SuiteConfig(updates=20_000).config_hash(named)
    with pytest.raises(ValueError, match="updates=0 must be an integer >= 1 or None"):
        SuiteConfig(updates=0)


def test_rilnav_worlds_lists_every_named_world(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    for name in catalog.names():
        assert f"\n{name} " in out
    assert "0.998" in out


@pytest.mark.parametrize("argv, message", [
    (["--worlds", "nowhere"], "world 'nowhere' is unknown"),
    (["--algos", "ppo"], "'ppo' cannot be compared"),
    (["--seeds", "0"], "--seeds 0 must be >= 1"),
    (["--updates", "0"], "--updates 0 must be >= 1"),
])
def test_rilnav_suite_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, capsys, argv, message):
    db = tmp_path / "out" / "suite.db"
    assert main(["suite", "--db", str(db), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not db.exists() and not db.parent.exists()


def test_rilnav_report_on_a_suite_database_writes_the_leaderboard(tiny_db, tmp_path, capsys):
    db, _ = tiny_db
    assert main(["report", str(db), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "LEADERBOARD.md").is_file()
    assert not (tmp_path / "r" / "REPORT.md").exists()


def test_rilnav_suite_runs_from_the_command_line_and_resumes(tmp_path, capsys):
    db = tmp_path / "cli.db"
    argv = ["suite", "--worlds", "crowded", "--algos", "rl", "--seeds", "1", "--test-maps", "10", "--episodes",
            "10", "--num-demos", "10", "--ignore-world-budgets", "--workers", "1", "--db", str(db)]
    assert main(argv) == 0
    assert "wrote 3 row(s)" in capsys.readouterr().err  # rl, the expert and random
    rl = next(row for row in ResultsStore(db, create=False).rows(PREFIX + "crowded") if row["algo"] == "rl")
    assert "train_seconds" in rl["details"] and "shared" not in rl["details"]  # a world alone shares nothing
    assert main(argv) == 0
    assert "wrote 0 row(s)" in capsys.readouterr().err


def test_learning_commands_take_a_named_world(tmp_path, capsys):
    out = tmp_path / "blind.npz"
    assert main(["demos", "collect", "--world", "blind-demos", "--episodes", "5", "--out", str(out),
                 "--no-progress"]) == 0
    from rilnav import demos

    assert demos.load(out).world == catalog.get("blind-demos").world
    assert main(["demos", "collect", "--world", "default", "--config", "x.toml", "--episodes", "5", "--out",
                 str(tmp_path / "x.npz")]) == 2
    assert "drop --config" in capsys.readouterr().err


def test_the_leaderboard_shows_each_integrations_choice_by_crowding(tmp_path):
    db = tmp_path / "suite.db"
    run_suite(SuiteConfig(worlds=("default",), **{**TINY, "algos": ("il", "ibrl-switch")}), db, workers=1)
    row = next(r for r in ResultsStore(db, create=False).rows() if r["algo"] == "ibrl-switch")
    table = row["details"]["switching"]
    assert set(table["rl_share"]) <= {"0", "1", "2+"} and sum(table["disagreements"].values()) > 0
    board = load_boards(db)[0]
    assert set(board.crowding) == {"ibrl-switch"}
    paths = build_leaderboard(db, tmp_path / "board")
    text = (tmp_path / "board" / "LEADERBOARD.md").read_text()
    assert "leaderboard_crowding.png" in [p.name for p in paths]
    assert "## How each integration chooses by crowding" in text and "| default | IBRL switch |" in text
