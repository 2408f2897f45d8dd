"""Learners that did not learn are an error, never a saved policy acting at random; and the cause of BC's
seed-3 collapse on grid observations (the paper's step size on the CNN) is fixed."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

import rilnav
from rilnav import GridNavConfig
from rilnav.agents.base.quality import FitFailed, check_beats_random
from rilnav.agents.bc.bc import BCConfig, accuracy, fit_bc, learned, majority_share, train_bc
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.expert.collect import collect_demonstrations
from rilnav.policy import RandomPolicy
from rilnav.worlds import as_world

GRID = GridNavConfig(obs_mode="grid")
EGO = GridNavConfig(obs_mode="egocentric")


@pytest.fixture(autouse=True)
def one_torch_thread():
    """The CLI's setting; BC's trajectory at the paper's step size depends on the thread count."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def grid_seed3_demos():
    return collect_demonstrations(GRID, 2000, seed=3)


def test_the_default_step_size_learns_grid_bc_on_seed_3(grid_seed3_demos):
    """`rilnav train il --num-demos 2000 --seed 3` (grid observations) evaluated at chance: at the old default,
    the paper's SGD step 0.5 with momentum 0.9, BC stayed at the majority action's accuracy for all 60 epochs
    on this machine. The default step size (0.1) learns from the same demonstrations and initialisation
    within 4 epochs. On the old code, where the default was 0.5, this test fails."""
    _, log = train_bc(grid_seed3_demos, BCConfig(max_epochs=4, min_gain=0), seed=3)
    assert max(log.validation_accuracy) > 0.55


def test_the_paper_step_size_is_what_collapses_seed_3(grid_seed3_demos):
    """The cause: at 0.5 the first epoch leaves the CNN at chance, and it stays there. Whether a seed falls in
    depends on floating-point details (two torch threads instead of one avoid it on this seed), so on a CPU
    whose arithmetic differs this seed may learn: the test then says so instead of failing."""
    majority = majority_share(grid_seed3_demos.split(0.1, seed=3)[1].actions)
    _, log = train_bc(grid_seed3_demos, BCConfig(learning_rate=0.5, max_epochs=4, min_gain=0), seed=3)
    if max(log.validation_accuracy) >= majority + 0.02:
        pytest.skip("this CPU's arithmetic does not put seed 3 at chance at step size 0.5")
    assert log.validation_accuracy[-1] < majority + 0.02  # still at chance after 4 epochs


def test_a_fit_at_chance_raises_after_every_epoch_without_early_stopping():
    """Labels unrelated to the observations cannot be learned: patience does not count at chance (no early
    stop on the epoch-0 plateau), and the end is `FitFailed`. On the old code it stopped early and returned."""
    demos = collect_demonstrations(EGO, 200, seed=0)
    shuffled = dataclasses.replace(demos, actions=np.random.default_rng(0).integers(0, 4, len(demos.actions)))
    with pytest.raises(FitFailed, match=r"behaviour cloning did not learn: .* after 6 epochs .* most common"):
        train_bc(shuffled, BCConfig(max_epochs=6, patience=1), seed=0)


def test_learned_is_the_share_of_the_gap_to_one_closed():
    assert majority_share(np.array([0, 0, 0, 1])) == 0.75
    assert learned(0.80, 0.75, 0.1) and not learned(0.77, 0.75, 0.1)
    assert learned(0.3, 0.3, 0.0) and learned(1.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="min_gain"):
        BCConfig(min_gain=1.5)


def test_bc_on_too_little_data_raises_and_check_learning_false_returns_it():
    with pytest.raises(FitFailed, match="did not learn"):
        rilnav.train("il", EGO, num_demos=20, iterations=3)
    policy = rilnav.train("il", EGO, num_demos=20, iterations=3, algo_config=BCConfig(check_learning=False))
    assert policy.metrics["validation_accuracy"] >= 0


def test_bc_that_copies_its_demonstrator_but_acts_no_better_than_random_raises():
    """Accuracy is not enough: a demonstrator that always takes action 0 is cloned perfectly, and the clone
    still does worse than random actions on validation maps (MiniGrid's BC at step size 0.5 was such a case:
    validation accuracy 0.785, success 0.000)."""
    class Always:
        def act(self, observations):
            return np.zeros(len(observations), dtype=np.int64)

    demos = collect_demonstrations(EGO, 30, seed=0, policy=Always(), include_failures=True)
    with pytest.raises(FitFailed, match=r"behaviour cloning \(30 demonstrations, validation accuracy 1.000\) did "
                                        r"not learn: .* for random actions; give more demonstrations"):
        rilnav.train("il", EGO, demos=demos)


def test_dqn_no_better_than_random_raises_and_check_learning_false_returns_it():
    with pytest.raises(FitFailed, match=r"DQN \(\d+ episodes, \d+ updates\) did not learn: .* random actions"):
        rilnav.train("rl", EGO, episodes=2)
    policy = rilnav.train("rl", EGO, episodes=2, algo_config=DQNConfig(check_learning=False))
    assert policy.metrics["episodes"] >= 2


def test_check_beats_random_passes_a_planner_and_fails_random_actions():
    world = as_world(EGO)
    check_beats_random(world.require_expert("a test"), world, seed=0, what="the expert", advice="")
    with pytest.raises(FitFailed, match="random actions did not learn: .*; try harder"):
        check_beats_random(RandomPolicy(seed=1), world, seed=0, what="random actions", advice="try harder")


def test_cli_says_so_in_one_line_exit_2_and_saves_nothing(tmp_path):
    (tmp_path / "ego.toml").write_text('[world]\nobs_mode = "egocentric"\n')
    result = subprocess.run([sys.executable, "-m", "rilnav", "train", "rl", "--config", str(tmp_path / "ego.toml"),
                             "--episodes", "2", "--no-progress", "--out", str(tmp_path / "run")], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().count("\n") == 0 and "did not learn" in result.stderr
    assert not (tmp_path / "run" / "model.safetensors").exists()


def test_accuracy_of_a_constant_network_is_the_majority_share():
    class Constant(torch.nn.Module):
        def forward(self, obs):
            return torch.tensor([[0.0, 1.0, 0.0, 0.0]]).repeat(len(obs), 1)

    actions = np.array([1, 1, 0, 2, 1])
    assert accuracy(Constant(), np.zeros((5, 3), dtype=np.float32), actions, torch.device("cpu")) == \
        majority_share(actions)


def test_fine_tuning_that_collapses_restarts_from_its_best_weights_and_never_ends_below_its_start():
    """DAgger on MiniGrid 8x8 (suite seed 2) scored 0.000: its BC fine-tuning fell onto the majority action in
    its first epoch, where the squared error of a saturated softmax has no gradient, and kept the best of its
    collapsed epochs. Here a step size far too large does the same to a learned egocentric network: the fit
    goes back to its best weights at half the step each time, and ends at or above where it started. On the old
    code it ended at chance."""
    demos = collect_demonstrations(EGO, 200, seed=0)
    network, _ = train_bc(demos, BCConfig(max_epochs=10), seed=0)
    train, validation = demos.split(0.1, seed=0)
    cpu = torch.device("cpu")
    start = accuracy(network, validation.observations, validation.actions, cpu)
    assert learned(start, majority_share(validation.actions), 0.1)
    log = fit_bc(network, (train.observations, train.actions), (validation.observations, validation.actions),
                 BCConfig(learning_rate=5.0, max_epochs=6), seed=1, keep_start=True)
    assert log.collapses >= 1
    assert min(log.validation_accuracy) < majority_share(validation.actions) + 0.02  # it did collapse
    assert accuracy(network, validation.observations, validation.actions, cpu) >= start


def test_a_policy_that_stands_clear_but_reaches_nothing_fails_the_check():
    """In MiniGrid a DQN can learn to turn on the spot: no collision, a better return than random actions (which
    walk into balls), and no goal ever. Where success is what learning is for, that is not learning."""
    import numpy as np

    from rilnav.agents.base.quality import FitFailed, beats, check_beats_random
    from rilnav.evaluate import run_episodes
    from rilnav.policy import RandomPolicy
    from rilnav.worlds import as_world

    class TurnOnTheSpot:
        def act(self, observations):
            return np.zeros(len(observations), dtype=np.int64)  # MiniGrid's "left"

    world = as_world("rilnav/DynamicObstacles-8x8-v0")
    maps = world.seeds.validation(200, 400_000)
    still, chance = run_episodes(TurnOnTheSpot(), world, maps), run_episodes(RandomPolicy(0, 3), world, maps)
    assert beats(still.returns, chance.returns) and still.success.sum() == 0  # what the old check passed
    with pytest.raises(FitFailed, match="success on 200 validation maps is 0.000 .* within chance's"):
        check_beats_random(TurnOnTheSpot(), world, 0, "a spinning policy", "train longer")
    world.success_meaningful = False  # where success says nothing, the return alone decides, as before
    check_beats_random(TurnOnTheSpot(), world, 0, "a spinning policy", "train longer")
