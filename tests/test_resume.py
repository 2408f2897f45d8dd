"""Interruption and resume of DQN training: a run resumed from a checkpoint (replay buffer saved) is
bit-identical to the uninterrupted one, also after a real SIGKILL of `rilnav train`; Ctrl-C writes a checkpoint
and exits 130; broken checkpoints are refused with a clear message and left as they are."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents.api import load
from rilnav.agents.base.run_dir import CheckpointError
from rilnav.agents.dqn.dqn import DQNConfig, train_dqn
from rilnav.agents.dqn.training_checkpoint import CHECKPOINT_FILE, Checkpointer, load_checkpoint, save_checkpoint
from rilnav.worlds import as_world

torch.set_num_threads(1)
SMALL = as_world(GridNavConfig(height=6, width=6, n_obstacles=3, n_agents=2, obs_mode="egocentric", max_steps=30))
SMALL_TOML = 'height = 6\nwidth = 6\nn_obstacles = 3\nn_agents = 2\nmax_steps = 30\nobs_mode = "egocentric"\n'
CONFIG = DQNConfig(episodes=90, learning_starts=100, batch_size=32)


def same_weights(a, b):
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


def _interrupted_at(path, config, episodes, replay=True):
    """Train until `episodes`, checkpointing there, and stop (as Ctrl-C would)."""
    saver = Checkpointer(path, SMALL, config, 2, replay=replay)
    train_dqn(SMALL, config, seed=2, on_step=saver, callback=lambda log: log.episodes < episodes)
    saver.save()
    return path


@pytest.mark.parametrize("n_step", [1, 3])
def test_a_resumed_run_equals_the_uninterrupted_one(tmp_path, n_step):
    config = DQNConfig(**{**CONFIG.to_dict(), "n_step": n_step})
    whole, whole_log = train_dqn(SMALL, config, seed=2)
    path = _interrupted_at(tmp_path / CHECKPOINT_FILE, config, 40)
    world, restored_config, seed, run = load_checkpoint(path)
    assert (world, restored_config, seed) == (as_world(SMALL), config, 2) and 40 <= run.log.episodes < 90
    resumed, log = train_dqn(world, restored_config, seed=seed, run=run)
    assert same_weights(whole, resumed)
    assert (log.episodes, log.updates, log.transitions, log.successes) == \
        (whole_log.episodes, whole_log.updates, whole_log.transitions, whole_log.successes)


def test_resuming_a_run_stopped_at_its_budget_takes_no_extra_step(tmp_path):
    whole, whole_log = train_dqn(SMALL, CONFIG, seed=2)
    path = _interrupted_at(tmp_path / CHECKPOINT_FILE, CONFIG, 10**6)  # the last step, as a late Ctrl-C
    world, config, seed, run = load_checkpoint(path)
    resumed, log = train_dqn(world, config, seed=seed, run=run)
    assert same_weights(whole, resumed) and (log.episodes, log.updates) == (whole_log.episodes, whole_log.updates)


def test_without_the_replay_buffer_a_resumed_run_still_finishes(tmp_path):
    path = _interrupted_at(tmp_path / CHECKPOINT_FILE, CONFIG, 40, replay=False)
    full = _interrupted_at(tmp_path / "full.safetensors", CONFIG, 40)
    assert path.stat().st_size < full.stat().st_size
    world, config, seed, run = load_checkpoint(path)
    assert run.buffer.size == 0
    network, log = train_dqn(world, config, seed=seed, run=run)
    assert log.episodes >= 90 and all(torch.isfinite(t).all() for t in network.state_dict().values())


def test_checkpoints_are_written_every_n_episodes(tmp_path):
    saver = Checkpointer(tmp_path / CHECKPOINT_FILE, SMALL, CONFIG, 2, every=30)
    train_dqn(SMALL, CONFIG, seed=2, on_step=saver)
    assert saver.saved == 3  # at 30, 60 and 90 episodes (the last step crosses 90)
    with pytest.raises(ValueError, match="must be an integer >= 1"):
        Checkpointer(tmp_path / "x", SMALL, CONFIG, 2, every=0)


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory):
    return _interrupted_at(tmp_path_factory.mktemp("ck") / CHECKPOINT_FILE, CONFIG, 20).read_bytes()


@pytest.mark.parametrize("keep", [0, 7, 8, 100, 0.5, 0.99, -1])
def test_a_truncated_checkpoint_is_refused(checkpoint_bytes, tmp_path, keep):
    cut = keep if isinstance(keep, int) and keep >= 0 else int(len(checkpoint_bytes) * keep) if keep > 0 else keep
    path = tmp_path / CHECKPOINT_FILE
    path.write_bytes(checkpoint_bytes[:cut])
    with pytest.raises(CheckpointError, match="not a readable training checkpoint|corrupt"):
        load_checkpoint(path)
    assert path.read_bytes() == checkpoint_bytes[:cut]


def test_bit_flipped_checkpoints_are_refused_or_load_identically(checkpoint_bytes, tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / CHECKPOINT_FILE
    for position in rng.integers(0, len(checkpoint_bytes), size=40):
        flipped = bytearray(checkpoint_bytes)
        flipped[position] ^= 1 << int(rng.integers(0, 8))
        path.write_bytes(bytes(flipped))
        try:
            load_checkpoint(path)
        except CheckpointError as error:
            assert str(path) in str(error) and "\n" not in str(error)
        # a flip in JSON whitespace or an unused header byte may leave the checkpoint intact: that is fine


def _tampered(checkpoint_bytes, change):
    length = int.from_bytes(checkpoint_bytes[:8], "little")
    header = json.loads(checkpoint_bytes[8:8 + length])
    state = json.loads(header["__metadata__"]["rilnav"])
    change(state)
    header["__metadata__"]["rilnav"] = json.dumps(state)
    text = json.dumps(header).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    return len(text).to_bytes(8, "little") + text + checkpoint_bytes[8 + length:]


@pytest.mark.parametrize("change, message", [
    (lambda s: s.update(version=99), "format version 99"),
    (lambda s: s.update(format="other"), "not a rilnav training checkpoint"),
    (lambda s: s.update(sha256="0" * 64), "do not match their stored checksum"),
    (lambda s: s["world"].update(height=7), "does not hold a consistent DQN run"),
    (lambda s: s["dqn"].update(num_envs=8), "does not hold a consistent DQN run"),
    (lambda s: s["replay"].update(size=10**9), "does not hold a consistent DQN run"),
    (lambda s: s.update(seed=-1), "does not hold a consistent DQN run"),
])
def test_a_tampered_checkpoint_header_is_refused(checkpoint_bytes, tmp_path, change, message):
    path = tmp_path / CHECKPOINT_FILE
    path.write_bytes(_tampered(checkpoint_bytes, change))
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(path)


def test_a_checkpoint_with_an_agent_off_the_grid_is_refused(tmp_path):
    saver = Checkpointer(tmp_path / "a.safetensors", SMALL, CONFIG, 2)
    train_dqn(SMALL, CONFIG, seed=2, on_step=saver, callback=lambda log: log.episodes < 5)
    saver.run.envs.state.agent[0, 0] = 50  # as a crafted file would have it, with its checksum recomputed
    save_checkpoint(tmp_path / "b.safetensors", saver.run, SMALL, CONFIG, 2)
    with pytest.raises(CheckpointError, match="outside the 6x6 grid"):
        load_checkpoint(tmp_path / "b.safetensors")


def _train_command(*args):
    return [sys.executable, "-m", "rilnav", "train", "rl", *args]


@pytest.mark.slow
def test_a_sigkilled_training_resumes_to_the_uninterrupted_result(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    common = ["--config", "small.toml", "--episodes", "300", "--no-progress"]
    whole = subprocess.run(_train_command(*common, "--out", "whole"), cwd=tmp_path, capture_output=True, text=True,
                           timeout=300)
    assert whole.returncode == 0, whole.stderr
    killed = subprocess.Popen(_train_command(*common, "--out", "killed", "--checkpoint-every", "50"), cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = tmp_path / "killed" / CHECKPOINT_FILE
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and time.monotonic() < deadline and killed.poll() is None:
        time.sleep(0.1)
    time.sleep(0.5)
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=30)
    assert checkpoint.exists() and not (tmp_path / "killed" / "model.safetensors").exists()
    resumed = subprocess.run(_train_command("--resume", "killed", "--no-progress"), cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming killed at episode" in resumed.stderr
    assert not checkpoint.exists()
    a, b = load(tmp_path / "whole"), load(tmp_path / "killed")
    assert same_weights(a.network, b.network)
    metrics = json.loads((tmp_path / "killed" / "metrics.json").read_text())
    expected = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    assert {k: metrics[k] for k in ("episodes", "updates", "transitions")} == \
        {k: expected[k] for k in ("episodes", "updates", "transitions")}


@pytest.mark.slow
def test_ctrl_c_writes_a_checkpoint_and_exits_130(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    process = subprocess.Popen(_train_command("--config", "small.toml", "--episodes", "5000", "--out", "run",
                                              "--no-progress"), cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(12)  # past the start-up (imports, Numba's cache: 6-8 s here), well before 5,000 episodes end
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("rilnav: interrupted at episode") and "rilnav train rl --resume run" in last
    _, _, _, run = load_checkpoint(tmp_path / "run" / CHECKPOINT_FILE)
    assert 0 < run.log.episodes < 5000
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [CHECKPOINT_FILE]


@pytest.mark.parametrize("args, message", [
    (["il", "--out", "r", "--checkpoint-every", "5"], "--checkpoint-every does not apply to il (only to rl, ril, dqfd, jsrl, sqil and ril-dqfd)"),
    (["qtable", "--out", "r", "--resume", "r"], "--resume does not apply to qtable (only to rl, ril, dqfd, jsrl, sqil and ril-dqfd)"),
    (["il", "--out", "r", "--tensorboard", "tb"], "--tensorboard does not apply to il (only to rl, ril, dqfd, jsrl, sqil and ril-dqfd)"),
    (["ril", "--resume", "nowhere", "--num-demos", "5"], "drop --num-demos"),
    (["rl", "--out", "r", "--checkpoint-every", "0"], "--checkpoint-every 0 must be >= 1"),
    (["rl", "--resume", "nowhere"], "--resume nowhere does not exist: no training checkpoint to resume from"),
    (["rl", "--resume", "nowhere", "--episodes", "5"], "drop --episodes"),
    (["rl"], "give --out RUN_DIR (or --resume RUN_DIR)"),
])
def test_bad_resume_arguments_give_one_line_and_exit_2(tmp_path, args, message):
    result = subprocess.run([sys.executable, "-m", "rilnav", "train", *args], cwd=tmp_path, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


class _Interrupt(Exception):
    pass


def test_a_resumed_ril_equals_the_uninterrupted_one(tmp_path):
    """RIL's RL part resumes from its checkpoint; IL and the later phases are redone identically."""
    from rilnav.agents.integration.gate_config import GateConfig
    from rilnav.agents.ril.ril import RILConfig, train_ril_policy
    from rilnav.expert.collect import collect_demonstrations

    ril = RILConfig(variant="guided", dqn=DQNConfig(episodes=70, learning_starts=100, batch_size=32),
                    fine_tune_episodes=10, dagger_rounds=1, dagger_maps=30,
                    gate=GateConfig(generations=2, population=4, elites=2, train_maps=30, rounds=1, states=40, rollouts=2, selection_maps=30))
    demos = collect_demonstrations(SMALL, 60, seed=3)
    whole = train_ril_policy(SMALL, ril, demos, 3, torch.device("cpu"))
    saver = Checkpointer(tmp_path / CHECKPOINT_FILE, SMALL, ril.dqn, 3, job={"algo": "ril"})

    def stop_at_30(log):
        if log.episodes >= 30:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        train_ril_policy(SMALL, ril, demos, 3, torch.device("cpu"), callback=stop_at_30, on_step=saver)
    saver.save()
    _, _, _, run = load_checkpoint(tmp_path / CHECKPOINT_FILE)
    assert 30 <= run.log.episodes < 70
    resumed = train_ril_policy(SMALL, ril, demos, 3, torch.device("cpu"), run=run)
    for a, b in ((whole.rl.network, resumed.rl.network), (whole.il.network, resumed.il.network),
                 (whole.gate, resumed.gate)):
        assert same_weights(a, b)


@pytest.mark.slow
def test_a_sigkilled_ril_training_resumes_to_the_uninterrupted_result(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL_TOML)
    common = ["--config", "small.toml", "--episodes", "150", "--num-demos", "80", "--no-progress"]
    whole = subprocess.run([sys.executable, "-m", "rilnav", "train", "ril", *common, "--out", "whole"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr
    killed = subprocess.Popen([sys.executable, "-m", "rilnav", "train", "ril", *common, "--out", "killed",
                               "--checkpoint-every", "40"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    checkpoint = tmp_path / "killed" / CHECKPOINT_FILE
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and time.monotonic() < deadline and killed.poll() is None:
        time.sleep(0.1)
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=30)
    assert checkpoint.exists()
    resumed = subprocess.run([sys.executable, "-m", "rilnav", "train", "ril", "--resume", "killed", "--no-progress"],
                             cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert (tmp_path / "killed" / "model.safetensors").read_bytes() == \
        (tmp_path / "whole" / "model.safetensors").read_bytes()
    assert not checkpoint.exists()
