"""The sweeps: learning-curve snapshots equal training from scratch, a tiny sweep writes the expected rows,
resuming finishes only what is missing (also after a real SIGKILL), Ray gives the process backend's rows, the
results store refuses what it cannot use, and bad arguments give one line and exit 2."""

import csv
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from datetime import datetime

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig, __version__
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.dqn.dqn import DQNConfig, Snapshots, train_dqn
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.ril.ril import RILConfig
from rilnav.env import core
from rilnav.experiments.crowding import near_agents
from rilnav.experiments.store import COLUMNS, METRICS, REFERENCE, ResultsStore, StoreError
from rilnav.experiments.sweep import SweepConfig, parse_range, run_cells, run_sweep
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
TINY_RIL = RILConfig(dqn=DQNConfig(episodes=60, learning_starts=100, batch_size=32), fine_tune_episodes=10,
                     dagger_rounds=1, dagger_maps=40,
                     gate=GateConfig(generations=2, population=4, elites=2, train_maps=40, rounds=1, states=40, rollouts=2, selection_maps=40))
SMALL_TOML = 'height = 6\nwidth = 6\nn_obstacles = 3\nn_agents = 2\nmax_steps = 30\nobs_mode = "egocentric"\n'
COMPARED = ("sweep", "algo", "x", "seed", *(m for m in METRICS if m != "time_to_goal_seconds"), "config_hash")
"""Row columns that must not depend on how or when a cell ran (durations and wall-clock seconds do)."""


def tiny(sweep: str, **overrides) -> SweepConfig:
    xs = {"episodes": (20, 40), "iterations": (50, 100), "demos": (10, 20)}[sweep]
    return SweepConfig(**{"sweep": sweep, "xs": xs, "seeds": 2, "test_maps": 30, "ril": TINY_RIL, "episodes": 30,
                          "num_demos": 20, **overrides})


def comparable(rows):
    return [tuple(row[key] for key in COMPARED) for row in rows]


@pytest.mark.parametrize("axis, budgets", [("episodes", (12, 30)), ("updates", (40, 100)), ("transitions", (90, 200))])
def test_a_learning_curve_snapshot_is_the_network_trained_from_scratch_with_that_budget(axis, budgets):
    curve = Snapshots(axis, budgets)
    field = {"episodes": "episodes", "updates": "iterations", "transitions": "env_steps"}[axis]
    common = {"learning_starts": 64, "batch_size": 16, "num_envs": 4, "episodes": None, "iterations": None}
    train_dqn(SMALL, DQNConfig(**{**common, field: max(budgets)}), seed=3, snapshots=curve)
    assert sorted(curve.taken) == list(budgets)
    for budget in budgets:
        network, log = train_dqn(SMALL, DQNConfig(**{**common, field: budget}), seed=3)
        state, at = curve.taken[budget]
        assert (at.episodes, at.updates, at.transitions) == (log.episodes, log.updates, log.transitions)
        assert log.updates > 0
        for key, value in network.state_dict().items():
            assert torch.equal(value, state[key]), key
    snapshot = QNetwork(SMALL)
    snapshot.load_state_dict(curve.taken[budgets[0]][0])  # a copy: later training did not change it
    assert not all(torch.equal(a, b) for a, b in zip(snapshot.state_dict().values(),
                                                      curve.taken[budgets[1]][0].values(), strict=True))


@pytest.fixture(scope="module")
def episodes_db(tmp_path_factory):
    db = tmp_path_factory.mktemp("sweep") / "results.db"
    written = run_sweep(SMALL, tiny("episodes"), db, workers=1)
    return db, written


def test_a_tiny_sweep_writes_one_row_per_cell_and_the_references(episodes_db):
    db, written = episodes_db
    store = ResultsStore(db, create=False)
    rows = store.rows()
    cells = {(r["sweep"], r["algo"], r["x"], r["seed"]) for r in rows}
    expected = {("episodes", algo, x, seed) for algo in ("rl", "il", "ril") for x in (20, 40) for seed in (0, 1)}
    expected |= {(REFERENCE, "expert", 0, 0), (REFERENCE, "random", 0, 0), (REFERENCE, "random", 0, 1)}
    assert cells == expected and len(rows) == len(expected) == written
    config_hash = tiny("episodes").config_hash(SMALL)
    for row in rows:
        assert set(row) == set(COLUMNS) and row["version"] == __version__ and row["duration_seconds"] > 0
        assert 0 <= row["success_rate"] <= 1 and row["episodes"] == 30
        assert datetime.fromisoformat(row["started_at"]) <= datetime.fromisoformat(row["finished_at"])
        if row["sweep"] == "episodes":
            assert row["config_hash"] == config_hash
    expert = next(r for r in rows if r["algo"] == "expert")
    assert expert["success_rate"] > 0.9
    for row in rows:
        if row["algo"] == "rl":  # the snapshot at x episodes: at least x finished, fewer than x + num_envs
            assert row["x"] <= row["details"]["episodes"] < row["x"] + TINY_RIL.dqn.num_envs
        if row["algo"] == "il":
            assert row["details"]["demonstrations"] == row["x"]
        if row["algo"] == "ril":
            assert isinstance(row["details"]["gate_kept"], bool)
    gates = store.gate_weights()
    assert {(g.x, g.seed) for g in gates} == {(x, seed) for x in (20, 40) for seed in (0, 1)}
    assert all(0 < g.mean_weight < 1 and g.steps > 0 for g in gates)
    assert store.sweep_configs()["episodes"]["axis"] == "training episodes"


def test_cells_computed_alone_equal_the_same_cells_of_a_whole_task(episodes_db):
    db, _ = episodes_db
    whole = [r for r in ResultsStore(db, create=False).rows("episodes") if r["seed"] == 1 and r["x"] == 40]
    alone, _ = run_cells(SMALL, tiny("episodes"), (1,), [[("ril", 40), ("il", 40), ("rl", 40)]])
    assert comparable(sorted(alone, key=lambda r: r["algo"])) == comparable(whole)


@pytest.mark.slow
def test_a_resumed_sweep_runs_only_what_is_missing(episodes_db, tmp_path):
    db, _ = episodes_db
    copy = tmp_path / "copy.db"
    with sqlite3.connect(db) as source, sqlite3.connect(copy) as target:
        source.backup(target)
    before = ResultsStore(copy).rows()
    assert run_sweep(SMALL, tiny("episodes"), copy, workers=1) == 0
    assert ResultsStore(copy).rows() == before
    written = run_sweep(SMALL, tiny("episodes", seeds=3, xs=(20, 40, 60)), copy, workers=1)
    assert written == 3 * 2 + 3 * 3 + 1  # x = 60 for seeds 0 and 1 (3 algos), seed 2 at every x, its random policy
    after = ResultsStore(copy).rows()
    assert [r for r in after if (r["algo"], r["x"], r["seed"]) in {(b["algo"], b["x"], b["seed"]) for b in before}
            ] == before


def test_another_configuration_in_the_same_database_is_refused(episodes_db, tmp_path):
    db, _ = episodes_db
    with pytest.raises(StoreError, match="holds sweep 'episodes' run with another configuration"):
        run_sweep(SMALL, tiny("episodes", num_demos=40), db, workers=1)
    with pytest.raises(StoreError, match="'reference'"):
        run_sweep(SMALL, tiny("demos", test_maps=20), db, workers=1)


def test_results_export_writes_every_row_as_csv(episodes_db, tmp_path):
    db, written = episodes_db
    out = tmp_path / "results.csv"
    assert ResultsStore(db, create=False).export_csv(out) == written
    with out.open() as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == written and tuple(rows[0]) == COLUMNS
    assert {row["algo"] for row in rows} == {"rl", "il", "ril", "expert", "random"}


def test_the_store_refuses_a_file_that_is_not_a_database(tmp_path):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(StoreError, match="cannot use results database"):
        ResultsStore(bad, create=False).rows()
    assert bad.read_bytes() == b"not sqlite at all" * 100
    with pytest.raises(StoreError, match="no such file"):
        ResultsStore(tmp_path / "missing.db", create=False)


@pytest.mark.slow
def test_iterations_and_demos_sweeps_write_their_algorithms(tmp_path):
    db = tmp_path / "r.db"
    from rilnav.experiments.sweep import run_sweeps

    run_sweeps(SMALL, [tiny("iterations", seeds=1), tiny("demos", seeds=1)], db, workers=1)
    rows = ResultsStore(db).rows()
    assert {(r["sweep"], r["algo"], r["x"]) for r in rows if r["sweep"] != REFERENCE} == {
        ("iterations", algo, x) for algo in ("rl", "ril") for x in (50, 100)} | {
        ("demos", algo, x) for algo in ("il", "ril") for x in (10, 20)}
    assert all(r["details"]["updates"] == r["x"] for r in rows if r["sweep"] == "iterations" and r["algo"] == "rl")


def test_range_and_config_validation():
    assert parse_range("100:1000:100") == tuple(range(100, 1001, 100))
    assert parse_range("5") == (5,) and parse_range("2:4") == (2, 3, 4)
    for bad in ("", "a:b", "10:5:1", "0:10:5", "1:2:3:4", "10:20:0"):
        with pytest.raises(ValueError, match="range"):
            parse_range(bad)
    assert SweepConfig("episodes").xs == tuple(range(100, 1001, 100))
    assert SweepConfig("iterations").xs == tuple(range(1000, 10001, 1000))
    assert SweepConfig("demos").xs == tuple(range(500, 5001, 500))
    with pytest.raises(ValueError, match="sweep='steps' is unknown"):
        SweepConfig("steps")
    with pytest.raises(ValueError, match="seeds"):
        SweepConfig("episodes", seeds=0)
    with pytest.raises(ValueError, match="paper variant"):
        SweepConfig("episodes", ril=RILConfig(variant="guided"))
    with pytest.raises(ValueError, match="increasing"):
        SweepConfig("episodes", xs=(200, 100))


@pytest.fixture(scope="module")
def added_db(tmp_path_factory):
    """Sweeps with learners other than the paper's: SQIL beside RL over episodes, DAgger beside IL and RIL over
    demonstrations, JSRL alone over updates."""
    from rilnav.experiments.sweep import run_sweeps

    db = tmp_path_factory.mktemp("added") / "results.db"
    configs = [tiny("episodes", algos=("sqil", "rl")), tiny("demos", seeds=1, algos=("dagger", "il", "ril")),
               tiny("iterations", seeds=1, algos=("jsrl",))]
    return db, configs, run_sweeps(SMALL, configs, db, workers=1)


@pytest.mark.slow
def test_a_sweep_of_added_algorithms_writes_each_cell_once_and_dagger_takes_rils_labels(added_db):
    db, configs, written = added_db
    store = ResultsStore(db, create=False)
    rows = [r for r in store.rows() if r["sweep"] != REFERENCE]
    cells = [(r["sweep"], r["algo"], r["x"], r["seed"]) for r in rows]
    expected = {("episodes", a, x, s) for a in ("rl", "sqil") for x in (20, 40) for s in (0, 1)}
    expected |= {("demos", a, x, 0) for a in ("il", "ril", "dagger") for x in (10, 20)}
    expected |= {("iterations", "jsrl", x, 0) for x in (50, 100)}
    assert sorted(cells) == sorted(expected) and written == len(expected) + 3  # and the expert, random x 2
    by_cell = {(r["sweep"], r["algo"], r["x"], r["seed"]): r for r in rows}
    for x in (20, 40):
        for seed in (0, 1):  # SQIL: its own run of x episodes on the first x demonstrations
            details = by_cell[("episodes", "sqil", x, seed)]["details"]
            assert x <= details["episodes"] < x + TINY_RIL.dqn.num_envs and details["demonstrations"] == x
    for x in (10, 20):  # DAgger: as many expert labels per round as RIL's IL part got in the same cell
        ril, dagger = by_cell[("demos", "ril", x, 0)]["details"], by_cell[("demos", "dagger", x, 0)]["details"]
        assert dagger["dagger_labels"] == ril["dagger_transitions"] and dagger["demonstrations"] == x
        assert dagger["labels_from_ril"] is True
    assert all(by_cell[("iterations", "jsrl", x, 0)]["details"]["updates"] == x for x in (50, 100))
    assert {g.sweep for g in store.gate_weights()} == {"demos"}  # only RIL has a gate
    described = store.sweep_configs()
    assert described["episodes"]["algos"] == ["rl", "sqil"] and described["demos"]["algos"] == ["il", "ril", "dagger"]
    assert "SQIL: a run of its own at each x" in described["episodes"]["method"]
    assert "RIL's DAgger label counts" in described["demos"]["method"]
    assert "RIL at x" not in described["iterations"]["method"]  # RIL is not in that sweep
    assert "JSRL: a run of its own at each x" in described["iterations"]["method"]
    assert run_sweeps_again(db, configs) == 0


def run_sweeps_again(db, configs):
    from rilnav.experiments.sweep import run_sweeps

    return run_sweeps(SMALL, configs, db, workers=1)


def test_an_added_algorithms_cell_computed_alone_equals_the_same_cell_of_a_whole_task(added_db):
    db, configs, _ = added_db
    whole = [r for r in ResultsStore(db, create=False).rows("demos") if r["x"] == 20 and r["algo"] != "il"]
    alone, _ = run_cells(SMALL, configs[1], (0,), [[("dagger", 20), ("ril", 20)]])
    assert comparable(sorted(alone, key=lambda r: r["algo"])) == comparable(sorted(whole, key=lambda r: r["algo"]))


def test_the_report_renders_a_database_with_added_algorithms(added_db, tmp_path):
    from rilnav.experiments.report import build_report

    db, _, _ = added_db
    paths = build_report(db, tmp_path / "report")
    text = (tmp_path / "report" / "REPORT.md").read_text()
    assert paths[-1].name == "REPORT.md" and "| x | RL (DQN) | SQIL |" in text
    assert "| x | IL (BC) | RIL | DAgger |" in text
    assert "JSRL" in text


def test_an_algorithm_is_refused_on_a_sweep_its_entry_does_not_list():
    with pytest.raises(ValueError, match=r"'dagger' does not apply to the iterations sweep \(it runs on the episodes "
                                         r"and demos sweeps only\): the iterations sweep allows rl, ril, dqfd, jsrl, "
                                         r"sqil, threshold$"):
        SweepConfig("iterations", algos=("dagger",))
    with pytest.raises(ValueError, match="'rl' does not apply to the demos sweep"):
        SweepConfig("demos", algos=("rl", "ril"))
    with pytest.raises(ValueError, match="'qtable' does not apply to the episodes sweep .it runs on no sweep."):
        SweepConfig("episodes", algos=("qtable",))
    with pytest.raises(ValueError, match="'ppo' is unknown: the episodes sweep allows rl, il, ril, dqfd, jsrl, "
                                         "sqil, dagger, threshold"):
        SweepConfig("episodes", algos=("ril", "ppo"))
    with pytest.raises(ValueError, match="must be a list of algorithm names"):
        SweepConfig("episodes", algos="ril")
    assert SweepConfig("episodes", algos=("sqil", "rl", "sqil")).trained == ("rl", "sqil")  # registry order


def test_the_default_sweeps_config_hashes_are_unchanged_by_the_algos_field():
    """The hashes of the paper's sweeps (and --quick's), which naming the paper's algorithms must not change: a
    database of a default sweep must stay resumable. (They change where the rows do: with RIL's default gate fit,
    with the networks' width as a config field and seeds trained together, with DQN's env-step budget, and with
    DQN's defaults of 2026-12-25 (replay ratio 0.5, gamma 0.97), so an older database is rightly refused; and
    with DQN's `double_q` switch and `exploration_fraction`, whose defaults keep the rows, and the gate's `hidden`
    widths, whose default is the paper's linear gate, in the same unreleased version.)"""
    world = GridNavConfig()
    before = {"episodes": ("f844e5548346e68d", "9d2bb18d4828927b"),
              "iterations": ("aa45f7053343ea41", "13c33c54be25b604"), "demos": ("b387d2e9b26015e8", "09dffa0f3ce79a86")}
    for sweep, (paper, quick) in before.items():
        assert "algos" not in SweepConfig(sweep).identity(world)
        assert SweepConfig(sweep).config_hash(world) == paper
        assert SweepConfig.for_quick(sweep).config_hash(world) == quick
        same = SweepConfig(sweep, algos=tuple(reversed(SweepConfig(sweep).trained)))  # the paper's, named
        assert same.config_hash(world) == paper and "algos" not in same.identity(world)
    with_sqil = SweepConfig("episodes", algos=("rl", "il", "ril", "sqil"))
    assert with_sqil.identity(world)["algos"] == ["rl", "il", "ril", "sqil"]
    assert with_sqil.config_hash(world) != before["episodes"][0]


def test_check_memory_counts_the_added_algorithms_training(monkeypatch):
    from rilnav.agents.base import needs as limits
    from rilnav.experiments.sweep import check_memory

    seen = []
    real = limits.training_needs

    def spy(entry, world, settings, *args, **kwargs):
        seen.append((entry.name, settings, kwargs.get("num_demos")))
        return real(entry, world, settings, *args, **kwargs)

    monkeypatch.setattr(limits, "training_needs", spy)
    check_memory(SMALL, [tiny("episodes", algos=("rl", "sqil", "dagger")), tiny("iterations", algos=("jsrl",))], 1)
    added = {name: (settings, demos) for name, settings, demos in seen if name in ("sqil", "dagger", "jsrl")}
    assert added["sqil"][0].dqn.episodes == 40 and added["sqil"][1] == 40  # the largest x of episodes and demos
    assert added["dagger"][1] == 40
    assert added["jsrl"][0].dqn.iterations == 100 and added["jsrl"][0].dqn.episodes is None
    assert added["jsrl"][1] == 20  # num_demos


def test_near_agents_counts_moving_agents_within_manhattan_distance_two():
    world = GridNavConfig(height=7, width=7, n_obstacles=0, n_agents=3)
    state = core.reset(world, np.array([0, 1], dtype=np.uint64))
    state.agent[:] = [3, 3]
    state.others[0] = [[3, 5], [4, 4], [0, 0]]  # distances 2, 2, 6
    state.others[1] = [[3, 6], [6, 3], [1, 2]]  # distances 3, 3, 3
    assert near_agents(state).tolist() == [2, 0]


def _cli(*args, timeout=120, **kwargs):
    return subprocess.run([sys.executable, "-m", "rilnav", *args], capture_output=True, text=True, timeout=timeout,
                          **kwargs)


@pytest.mark.slow
def test_an_unreachable_ray_cluster_is_refused_before_the_database_is_made(tmp_path):
    pytest.importorskip("ray")
    result = _cli("sweep", "demos", "--quick", "--backend", "ray", "--address", "ray://127.0.0.1:1", "--db",
                  "o.db", "--range", "50:50:50", "--seeds", "1", "--test-maps", "5", "--no-progress", cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    last = result.stderr.strip().splitlines()[-1]  # Ray may print its own warnings first
    # "cannot reach the Ray cluster at ray://127.0.0.1:1", or, where Ray lacks its client, that ray[client] is needed
    assert last.startswith("rilnav: error:") and ("cannot reach the Ray cluster" in last or "ray[client]" in last), \
        result.stderr
    assert list(tmp_path.iterdir()) == []


def test_another_programs_sqlite_database_is_refused_and_left_unchanged(tmp_path):
    foreign = tmp_path / "theirs.db"
    with closing(sqlite3.connect(foreign)) as connection:
        connection.execute("CREATE TABLE customers (name TEXT)")
        connection.execute("INSERT INTO customers VALUES ('ada')")
        connection.commit()
    before = foreign.read_bytes()
    for create in (True, False):
        with pytest.raises(StoreError, match="theirs.db is not a rilnav results database .*customers"):
            ResultsStore(foreign, create=create)
    assert foreign.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["theirs.db"]



@pytest.mark.parametrize("args, message", [
    (["sweep", "steps"], "invalid choice: 'steps'"),
    (["sweep", "episodes", "--range", "10:5:1"], "range 10:5:1 is not valid"),
    (["sweep", "episodes", "--range", "x"], "--range 'x' is not valid"),
    (["sweep", "episodes", "--seeds", "0"], "--seeds 0 must be >= 1"),
    (["sweep", "episodes", "--address", "auto"], "--address is for --backend ray only"),
    (["report", "missing.db", "--out", "rep"], "cannot read results database missing.db: no such file"),
    (["report", "garbage.db", "--out", "rep"], "cannot use results database garbage.db"),
    (["results", "export", "garbage.db", "--csv", "x.csv"], "cannot use results database garbage.db"),
    (["reproduce", "--test-maps", "-3"], "--test-maps -3 must be >= 1"),
    (["reproduce", "--test-maps", str(2**41)], "test_maps=2199023255552 is too large: allowed 1..1099511627776"),
    (["sweep", "demos", "--seeds", "70000"], "seeds=70000 is too large: allowed 1..65536"),
    (["sweep", "iterations", "--algos", "rl", "dagger"], "'dagger' does not apply to the iterations sweep"),
    (["sweep", "episodes", "--algos", "nope"], "'nope' is unknown: the episodes sweep allows rl, il, ril"),
    (["reproduce", "--algos", "ril", "nope"], "--algos nope is unknown: allowed rl, il, ril, dqfd"),
    (["reproduce", "--algos", "dagger"], "--algos dagger leaves the iterations sweep with no algorithm"),
    # the world and the backend are refused before the output folder or the database is made
    (["reproduce", "--config", "bad.toml"], "n_obstacles=500"),
    (["reproduce", "--quick", "--backend", "ray", "--address", "auto", "--layout", "bad.txt"], "bad.txt"),
    (["sweep", "demos", "--config", "bad.toml", "--db", "new/results.db"], "n_obstacles=500"),
])
def test_bad_sweep_arguments_give_one_line_and_exit_2(cli, tmp_path, args, message):
    (tmp_path / "garbage.db").write_bytes(b"garbage" * 50)
    (tmp_path / "bad.toml").write_text("n_obstacles = 500\n")
    (tmp_path / "bad.txt").write_text("A..\nZ.G\n")
    result = cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "bad.txt", "garbage.db"]


def _count_rows(db):
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as connection:
            return connection.execute("SELECT COUNT(*) FROM results WHERE sweep = 'episodes'").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_a_sweep_killed_mid_way_and_run_again_has_every_row_exactly_once(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    db = tmp_path / "results.db"
    command = [sys.executable, "-m", "rilnav", "sweep", "episodes", "--config", "small.toml", "--quick",
               "--range", "20:60:20", "--seeds", "4", "--test-maps", "30", "--workers", "2", "--db", str(db),
               "--no-progress"]
    total = 3 * 3 * 4
    process = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while _count_rows(db) == 0 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    partial = _count_rows(db)
    assert 0 < partial < total, "the sweep was not killed mid-way"
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert f"wrote {total - partial} row(s)" in result.stderr
    with sqlite3.connect(db) as connection:
        cells = connection.execute("SELECT algo, x, seed FROM results WHERE sweep = 'episodes'").fetchall()
    assert sorted(cells) == sorted((a, x, s) for a in ("il", "ril", "rl") for x in (20, 40, 60) for s in range(4))


@pytest.mark.slow
def test_the_ray_backend_gives_the_process_backends_rows(tmp_path):
    ray = pytest.importorskip("ray")
    config = tiny("iterations")
    run_sweep(SMALL, config, tmp_path / "process.db", backend="process", workers=2)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        run_sweep(SMALL, config, tmp_path / "ray.db", backend="ray")
    finally:
        ray.shutdown()
    by_process = ResultsStore(tmp_path / "process.db").rows()
    by_ray = ResultsStore(tmp_path / "ray.db").rows()
    assert len(by_ray) == 2 * 2 * 2 + 3 and comparable(by_ray) == comparable(by_process)
    assert ResultsStore(tmp_path / "ray.db").gate_weights() == ResultsStore(tmp_path / "process.db").gate_weights()


@pytest.mark.slow
def test_an_error_in_the_consumer_stops_every_running_task_at_once():
    """A Ctrl-C or failure while a result is being stored must not wait for the other tasks to finish."""
    from rilnav.experiments.backends import run_tasks

    def fail(_result):
        raise RuntimeError("consumer failed")

    start = time.monotonic()
    with pytest.raises(RuntimeError, match="consumer failed"):
        run_tasks(time.sleep, [(0.1,), (120,), (120,)], fail, "process", workers=2)
    assert time.monotonic() - start < 30
    import multiprocessing

    deadline = time.monotonic() + 20
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not multiprocessing.active_children()  # the sleeping workers were terminated, not left to finish


@pytest.mark.slow
def test_reproduce_quick_runs_the_three_sweeps_and_writes_the_report(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    result = _cli("reproduce", "--quick", "--config", "small.toml", "--seeds", "1", "--test-maps", "30", "--out",
                  "rep", "--no-progress", cwd=tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr
    rows = ResultsStore(tmp_path / "rep" / "results.db", create=False).rows()
    cells = {(r["sweep"], r["algo"], r["x"]) for r in rows if r["sweep"] != REFERENCE}
    assert cells == {("episodes", a, x) for a in ("rl", "il", "ril") for x in (100, 200, 300)} | {
        ("iterations", a, x) for a in ("rl", "ril") for x in (1000, 2000, 3000)} | {
        ("demos", a, x) for a in ("il", "ril") for x in (500, 1000, 1500)}
    pngs = sorted(p.name for p in (tmp_path / "rep").glob("*.png"))
    assert len(pngs) == 13 and "gate_weight.png" in pngs
    report = (tmp_path / "rep" / "REPORT.md").read_text()
    assert all(f"## Sweep `{sweep}`" in report for sweep in ("episodes", "iterations", "demos"))
