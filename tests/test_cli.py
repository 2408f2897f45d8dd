"""The command line: --version, python -m rilnav, env show, and bad input as one line with exit 2."""

import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest

from rilnav import __version__
from rilnav.cli.main import main


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rilnav", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def assert_refused(cli, tmp_path, args, message):
    """Bad input: exit 2, one line on stderr naming the problem, no traceback, nothing written (`cli` runs the
    command in this process: `test_bad_input_is_refused_by_the_real_entry_point_too` runs one as a subprocess)."""
    (tmp_path / "bad.toml").write_text("n_obstacles = 500\n")
    (tmp_path / "bad.txt").write_text("A..\nZ.G\n")
    result = cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "bad.txt"]


def test_version():
    result = run_cli("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"rilnav {__version__}"


def test_env_show_prints_the_map_and_an_outcome(capsys):
    assert main(["env", "show", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "10x10 world, 10 obstacles, 3 moving agents" in out
    assert out.count("A") >= 2 and "G" in out
    assert any(word in out for word in ("reached the goal", "collided", "ran out of steps"))


def test_env_show_is_deterministic_per_seed(capsys):
    main(["env", "show", "--seed", "5"])
    first = capsys.readouterr().out
    main(["env", "show", "--seed", "5"])
    assert capsys.readouterr().out == first


def test_env_show_gif_and_config(tmp_path, capsys):
    config = tmp_path / "world.toml"
    config.write_text("height = 6\nwidth = 9\nn_obstacles = 5\nn_agents = 1\n")
    gif = tmp_path / "episode.gif"
    assert main(["env", "show", "--config", str(config), "--gif", str(gif)]) == 0
    assert "6x9 world, 5 obstacles, 1 moving agents" in capsys.readouterr().out
    assert gif.stat().st_size > 0


def test_env_show_layout_file(tmp_path, capsys):
    layout = tmp_path / "map.txt"
    layout.write_text("A..\n.X.\n..G\n")
    assert main(["env", "show", "--layout", str(layout)]) == 0
    assert "3x3 world, 1 obstacles, 0 moving agents (fixed layout)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["env", "show", "--seed", "x"], "invalid int value"),
        (["env", "show", "--seed", "-1"], "--seed -1"),
        (["env", "show", "--config", "missing.toml"], "does not exist"),
        (["env", "show", "--layout", "missing.txt"], "does not exist"),
        (["env", "show", "--gif", "no/such/dir/a.gif"], "does not exist"),
        (["env", "show", "--config", "bad.toml"], "n_obstacles=500"),
        (["env", "show", "--layout", "bad.txt"], "line 2, column 1"),
        (["env", "dance"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_on_stderr_and_exit_2(cli, tmp_path, args, message):
    assert_refused(cli, tmp_path, args, message)


def test_bad_input_is_refused_by_the_real_entry_point_too(tmp_path):
    (tmp_path / "bad.toml").write_text("n_obstacles = 500\n")
    result = run_cli("train", "rl", "--out", "r", "--config", "bad.toml", cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "n_obstacles=500" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_demos_collect_and_info(tmp_path, capsys):
    out = tmp_path / "demos.npz"
    assert main(["demos", "collect", "--episodes", "30", "--out", str(out), "--seed", "2", "--no-progress"]) == 0
    assert "wrote 30 episodes" in capsys.readouterr().out
    assert main(["demos", "info", str(out), "--json"]) == 0
    import json

    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 30 and info["transitions"] > 30
    assert 0.9 <= info["success_rate"] <= 1.0 and info["collision_rate"] <= 0.1 and info["mean_length"] > 1
    assert main(["demos", "info", str(out)]) == 0
    table = capsys.readouterr().out
    assert "episodes        30" in table and "config" in table


def test_demos_collect_with_failures_reports_the_experts_success_rate(tmp_path, capsys):
    out = tmp_path / "all.npz"
    config = tmp_path / "hard.toml"
    config.write_text("n_obstacles = 20\nn_agents = 6\n")
    args = ["demos", "collect", "--episodes", "200", "--out", str(out), "--config", str(config),
            "--include-failures", "--no-progress"]
    assert main(args) == 0
    capsys.readouterr()
    main(["demos", "info", str(out), "--json"])
    import json

    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 200 and info["attempts"] == 200
    assert 0.8 < info["success_rate"] < 1.0  # the expert fails now and then in the hard world


@pytest.mark.parametrize(
    "args, message",
    [
        (["demos", "collect", "--episodes", "0", "--out", "d.npz"], "--episodes 0"),
        (["demos", "collect", "--episodes", "x", "--out", "d.npz"], "invalid int value"),
        (["demos", "collect", "--episodes", "5", "--out", "d.npz", "--seed", "-1"], "--seed -1"),
        (["demos", "collect", "--episodes", "5"], "--out"),
        (["demos", "collect", "--episodes", "5", "--out", "no/dir/d.npz"], "does not exist"),
        (["demos", "collect", "--episodes", "5", "--out", "d.npz", "--config", "bad.toml"], "n_obstacles=500"),
        (["demos", "info", "missing.npz"], "does not exist"),
        (["demos", "info", "bad.toml"], "not a readable demonstrations file"),
        (["play", "--config", "bad.toml"], "n_obstacles=500"),
        (["play", "--seed", "-2"], "--seed -2"),
    ],
)
def test_demos_and_play_bad_input_is_one_line_and_exit_2(cli, tmp_path, args, message):
    assert_refused(cli, tmp_path, args, message)


def test_train_and_eval_every_algorithm(tmp_path, capsys):
    import json

    (tmp_path / "ego.toml").write_text('obs_mode = "egocentric"\n')
    (tmp_path / "maze.txt").write_text("A..\n.X.\n..G\n")
    runs = {
        "il": ["train", "il", "--config", str(tmp_path / "ego.toml"), "--num-demos", "40", "--no-learning-check"],
        "rl": ["train", "rl", "--config", str(tmp_path / "ego.toml"), "--iterations", "30", "--no-progress",
               "--no-learning-check"],  # (budgets too small to learn)
        "qtable": ["train", "qtable", "--layout", str(tmp_path / "maze.txt"), "--episodes", "50"],
    }
    for algo, args in runs.items():
        out = tmp_path / algo
        assert main([*args, "--out", str(out)]) == 0
        assert f"trained {algo}" in capsys.readouterr().out
        assert main(["eval", str(out), "--test-maps", "20", "--json", str(tmp_path / f"{algo}.json")]) == 0
        table = capsys.readouterr().out
        assert "success_rate" in table and "timeout_rate" in table
        metrics = json.loads((tmp_path / f"{algo}.json").read_text())
        assert set(metrics) == {"success_rate", "collision_rate", "average_reward", "time_to_goal_steps",
                                "time_to_goal_seconds", "timeout_rate", "episodes"} and metrics["episodes"] == 20
    assert json.loads((tmp_path / "qtable.json").read_text())["success_rate"] == 1.0


def test_train_il_from_a_demonstrations_file(tmp_path, capsys):
    demos = tmp_path / "d.npz"
    assert main(["demos", "collect", "--episodes", "40", "--out", str(demos), "--no-progress"]) == 0
    assert main(["train", "il", "--demos", str(demos), "--out", str(tmp_path / "run")]) == 0
    assert "demonstrations 40" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "rl", "--out", "r", "--episodes", "0"], "--episodes 0"),
        (["train", "rl", "--out", "r", "--iterations", "-5"], "--iterations -5"),
        (["train", "il", "--out", "r", "--num-demos", "0"], "--num-demos 0"),
        (["train", "il", "--out", "r", "--demos", "missing.npz"], "does not exist"),
        (["train", "il", "--out", "r", "--demos", "bad.toml"], "not a readable demonstrations file"),
        (["train", "rl", "--out", "r", "--demos", "bad.toml"], "does not apply to rl (only to il, ril, dqfd, jsrl, sqil, dagger, threshold, advantage-weighted, ril-dqfd and ibrl-switch)"),
        (["train", "qtable", "--out", "r"], "fixed text map"),
        (["train", "rl", "--out", "no/such/dir/r"], "does not exist"),
        (["train", "rl", "--out", "r", "--config", "bad.toml"], "n_obstacles=500"),
        (["train", "rl", "--out", "r", "--seed", "-1"], "--seed -1 is out of range: allowed 0..65535"),
        (["train", "rl", "--out", "r", "--seed", str(2**64)], "is out of range: allowed 0..65535"),
        (["train", "ppo", "--out", "r"], "argument ALGO: invalid choice: 'ppo' (choose from 'rl', 'il', 'ril', 'qtable'"),
        (["train", "il", "--out", "r", "--variant", "paper"], "--variant does not apply to il (only to ril)"),
        (["train", "ril", "--out", "r", "--variant", "both"], "invalid choice"),
        (["train", "ril", "--out", "r", "--num-demos", "0"], "--num-demos 0"),
        (["compare", "--seeds", "0"], "--seeds 0"),
        (["compare", "--episodes", "-3"], "--episodes -3"),
        (["compare", "--test-maps", "0"], "test_maps=0"),
        (["compare", "--test-maps", str(2**41)], "test_maps=2199023255552 is too large"),
        (["compare", "--workers", "-1"], "workers=-1"),
        (["compare", "--variant", "none"], "invalid choice"),
        (["compare", "--config", "bad.toml"], "n_obstacles=500"),
        (["compare", "--layout", "bad.txt"], "bad.txt"),
        (["compare", "--out", "bad.toml"], "is a file"),
        (["compare", "--json", "no/such/dir/x.json"], "does not exist"),
        (["eval", "missing_run"], "does not exist"),
        (["eval", ".", "--test-maps", "0"], "--test-maps 0"),
        (["eval", ".", "--test-maps", str(2**41)], "--test-maps 2199023255552 is out of range"),
        (["demos", "collect", "--episodes", "20000000", "--out", "d.npz"], "allowed 1..16777216"),
        (["train", "rl", "--out", "bad.toml"], "--out bad.toml is a file, not a folder"),
        (["train", "il", "--out", "bad.toml", "--num-demos", "10"], "--out bad.toml is a file, not a folder"),
        (["train", "rl", "--resume", "bad.toml"], "--resume bad.toml is a file, not a run directory"),
        (["eval", "bad.toml"], "run directory bad.toml is a file, not a run directory"),
        (["sweep", "demos", "--db", "bad.toml/o.db"], "--db's folder bad.toml is a file, not a folder"),
    ],
)
def test_train_and_eval_bad_input_is_one_line_and_exit_2(cli, tmp_path, args, message):
    assert_refused(cli, tmp_path, args, message)


NO_MAP = "height = 1\nwidth = 5\nn_obstacles = 2\nn_agents = 0\nmin_goal_distance = 4\n"
"""Valid fields, but no map of this world has a reachable goal."""


@pytest.mark.parametrize("args", [
    ["env", "show", "--config", "nomap.toml"],
    ["demos", "collect", "--episodes", "5", "--out", "d.npz", "--config", "nomap.toml"],
    ["train", "rl", "--out", "r", "--config", "nomap.toml"],
    ["compare", "--quick", "--out", "c", "--config", "nomap.toml"],
    ["sweep", "demos", "--quick", "--db", "s.db", "--config", "nomap.toml"],
])
def test_a_world_that_cannot_make_a_map_is_refused_before_anything_is_written(cli, tmp_path, args):
    (tmp_path / "nomap.toml").write_text(NO_MAP)
    result = cli(*args, cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines() == [
        "rilnav: error: no map with a reachable goal found in 10000 attempts for seed 0, episode 0 (1x5, "
        "n_obstacles=2, min_goal_distance=4): lower n_obstacles or min_goal_distance"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nomap.toml"]


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is not None, reason="tensorboard is installed")
def test_tensorboard_without_the_package_is_refused_before_anything_is_written(cli, tmp_path):
    assert_refused(cli, tmp_path, ["train", "rl", "--out", "r", "--tensorboard", "tb"], "needs the tensorboard package")


SMALL_WORLD = 'height = 6\nwidth = 6\nn_obstacles = 3\nn_agents = 2\nmax_steps = 30\nobs_mode = "egocentric"\n'


@pytest.mark.slow
def test_train_ril_and_eval_it(tmp_path, capsys):
    import json

    (tmp_path / "small.toml").write_text(SMALL_WORLD)
    out = tmp_path / "ril"
    args = ["train", "ril", "--config", str(tmp_path / "small.toml"), "--episodes", "60", "--num-demos", "100",
            "--variant", "guided", "--no-progress", "--out", str(out)]
    assert main(args) == 0
    assert "trained ril" in capsys.readouterr().out
    assert main(["eval", str(out), "--test-maps", "50", "--json", str(tmp_path / "ril.json")]) == 0
    assert "ril run" in capsys.readouterr().out
    assert json.loads((tmp_path / "ril.json").read_text())["success_rate"] > 0.3
    meta = json.loads((out / "config.json").read_text())
    assert meta["algo"] == "ril" and meta["algo_config"]["variant"] == "guided"


@pytest.mark.slow
def test_compare_quick_writes_every_output(tmp_path, capsys):
    import json

    from PIL import Image

    out = tmp_path / "cmp"
    assert main(["compare", "--quick", "--out", str(out), "--json", str(tmp_path / "results.json")]) == 0
    printed = capsys.readouterr().out
    assert "RIL" in printed and "expert" in printed and "random" in printed
    document = json.loads((tmp_path / "results.json").read_text())
    assert (out / "compare.json").read_text() == (tmp_path / "results.json").read_text()
    assert set(document["results"]) == {"rl", "il", "ril", "dqfd", "jsrl", "sqil", "dagger", "threshold", "expert",
                                        "random"}
    assert "config" in document
    for algo, metrics in document["results"].items():
        assert set(metrics) >= {"success_rate", "collision_rate", "average_reward", "time_to_goal_steps"}
        for summary in metrics.values():
            assert set(summary) == {"mean", "ci_low", "ci_high", "per_seed"}
        assert len(metrics["success_rate"]["per_seed"]) == 1, algo
    results = document["results"]
    assert results["expert"]["success_rate"]["mean"] > results["random"]["success_rate"]["mean"] + 0.5
    assert results["ril"]["success_rate"]["mean"] > results["random"]["success_rate"]["mean"]
    assert [(pair["subject"], pair["other"]) for pair in document["paired"]] == [
        ("ril", "rl"), ("ril", "il"), ("ril", "dqfd"), ("ril", "jsrl"), ("ril", "sqil"), ("ril", "dagger"),
        ("ril", "threshold"), ("ril", "ril_fixed_0.5"), ("ril_il_part", "il"),
        ("ril_fixed_0.5", "ril_il_part"), ("ril_rl_part", "rl")]
    assert "RIL's IL part (after DAgger) vs" not in printed  # the terminal shows RIL's own pairs
    assert document["paired"][0]["differences"]["success_rate"]["verdict"] == "one seed"
    assert "RIL vs RL (DQN) on success rate:" in printed and "on one seed, so not tested" in printed
    assert len(document["per_seed"][0]["outcomes"]["ril"]["success"]) == 500  # the per-map record of each policy
    assert set(document["switching"]) == {"ril", "threshold"}  # every integration's choice by crowding
    markdown = (out / "compare.md").read_text()
    assert "## Paired comparisons" in markdown and "compare.png" in markdown and "ril.gif" in markdown
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    with Image.open(out / "ril.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames >= 2
    assert "gate_map.png" in markdown and (out / "gate_map.png").read_bytes()[:4] == b"\x89PNG"
    gate = document["gate"]  # the learned gate against the best fixed policy between RIL's parts
    assert gate["best_fixed"] in ("ril_rl_part", "ril_il_part", "ril_fixed_0.5")
    assert set(gate["against_best_fixed"]) == {"ril", "threshold"} and "headroom" not in gate  # no --gate-study
    assert 0 <= gate["analysis"]["disagreement_share"]["mean"] <= 1
    assert "Gates against the best fixed policy" in markdown
    for algo in ("rl", "il", "ril", "dqfd", "jsrl", "sqil", "dagger", "threshold"):
        assert (out / "runs" / "seed0" / algo / "model.safetensors").is_file()
    assert document["per_seed"][0]["dagger_labels"] == document["per_seed"][0]["dagger_transitions"]
    assert not [p for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]


def _children(pid):
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry))
    return found


def _running(pid):
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGKILL])
def test_stopping_compare_stops_its_seed_workers(tmp_path, stop):
    command = [sys.executable, "-m", "rilnav", "compare", "--seeds", "2", "--workers", "2", "--episodes", "400",
               "--num-demos", "50", "--test-maps", "20", "--out", str(tmp_path / "out")]
    # A shell's background job inherits SIGINT ignored, and Python then keeps ignoring it: start from the default.
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while len(_children(process.pid)) < 3 and time.monotonic() < deadline:  # 2 workers + the resource tracker
        time.sleep(0.5)
    workers = _children(process.pid)
    assert len(workers) >= 3
    time.sleep(3)  # let them get to work
    process.send_signal(stop)
    _, stderr = process.communicate(timeout=60)
    if stop == signal.SIGINT:
        assert process.returncode == 130 and stderr.strip().splitlines()[-1] == "rilnav: interrupted"
    deadline = time.monotonic() + 20
    while any(_running(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in workers if _running(pid)]
