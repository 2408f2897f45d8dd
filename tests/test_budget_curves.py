"""A world's budget from learning curves: the rule, and curves of every DQN-family learner from one run."""

import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents.api import train_group
from rilnav.agents.dqn.dqn import Snapshots
from rilnav.experiments.budget_curves import (choose_budget, curve_config, doubling, first_learning, learner_curves,
                                              world_budget)
from rilnav.worlds import as_world, catalog

torch.set_num_threads(1)
STEPS = (5_000, 10_000, 20_000, 40_000, 80_000)


def test_checkpoints_double_up_to_the_cap():
    assert doubling(5_000, 40_000) == (5_000, 10_000, 20_000, 40_000)
    assert doubling(5_000, 500_000)[-3:] == (160_000, 320_000, 500_000)
    with pytest.raises(ValueError, match="start=0 must be in 1..cap=100"):
        doubling(0, 100)


def test_the_budget_is_where_the_best_learner_stops_rising():
    curves = {"rl": [0.10, 0.40, 0.70, 0.705, 0.708], "dqfd": [0.50, 0.60, 0.65, 0.66, 0.66]}
    choice = choose_budget(STEPS, curves)
    assert (choice.env_steps, choice.learner) == (20_000, "rl")  # the envelope: 0.5, 0.6, 0.7, 0.705, 0.708
    assert choice.success == pytest.approx(0.70) and "at most +0.008 from 20,000 env steps to 80,000" in choice.reason


def test_an_early_plateau_is_not_the_budget_when_success_rises_after_it():
    rooms = {"rl": [0.048, 0.062, 0.069, 0.417, 0.628, 0.643]}  # RL in rooms, replay ratio 0.5, gamma 0.97
    steps = (5_000, 10_000, 20_000, 40_000, 80_000, 160_000)
    assert choose_budget(steps, rooms, cap=160_000).env_steps == 160_000
    assert choose_budget(steps, {"rl": [0.048, 0.062, 0.069, 0.417, 0.628, 0.633]}, cap=160_000).env_steps == 80_000


def test_a_curve_still_at_chance_has_not_stopped_rising():
    curves = {"rl": [0.0, 0.0, 0.0, 0.3, 0.301]}
    assert choose_budget(STEPS, curves).env_steps == 40_000
    flat = {"rl": [0.021, 0.024, 0.025, 0.026, 0.026]}  # random actions reach 0.02 on these maps
    assert choose_budget(STEPS, flat).env_steps == 5_000
    at_chance = choose_budget(STEPS, flat, chance=0.02)
    assert at_chance.env_steps is None and at_chance.reason.startswith("at chance at 80,000 env steps")


def test_a_curve_rising_to_the_end_gives_the_cap_or_asks_for_more():
    rising = {"rl": [0.1, 0.2, 0.3, 0.4, 0.5]}
    assert choose_budget(STEPS, rising, cap=80_000).env_steps == 80_000
    short = choose_budget(STEPS, rising, cap=500_000)
    assert short.env_steps is None and "measure further" in short.reason
    with pytest.raises(ValueError, match="every checkpoint"):
        choose_budget(STEPS, {"rl": [0.1]})


def test_the_worlds_budget_waits_until_every_learner_learns_on_every_seed():
    # MiniGrid 8x8's shape: DQfD at its plateau from the first checkpoint, RL at chance on a seed until 20,000
    means = {"dqfd": [0.995, 1.0, 1.0, 1.0, 1.0], "rl": [0.0, 0.013, 0.804, 0.97, 1.0]}
    lowest = {"dqfd": [0.98, 1.0, 1.0, 1.0, 1.0], "rl": [0.0, 0.0, 0.61, 0.95, 1.0]}
    assert choose_budget(STEPS, means).env_steps == 5_000
    assert first_learning(STEPS, lowest) == 20_000
    choice = world_budget(STEPS, means, lowest)
    assert (choice.env_steps, choice.learner) == (20_000, "dqfd") and choice.reason.startswith("raised from 5,000")
    # the first checkpoint at which every seed of every learner is above chance (0.1 is within 0.02 of 0.09)
    assert first_learning(STEPS, {"rl": [0.0, 0.3, 0.0, 0.4, 0.5]}) == 10_000
    assert first_learning(STEPS, {"rl": [0.0, 0.1, 0.12, 0.4, 0.5]}, chance=0.09) == 20_000
    # a learner at chance on some seed at every checkpoint does not hold the budget back, and is named
    stuck = world_budget(STEPS, means, {**lowest, "jsrl": [0.0, 0.0, 0.0, 0.0, 0.01]})
    assert stuck.env_steps == 20_000 and stuck.reason.endswith("jsrl at chance on some seed at every checkpoint")
    assert world_budget(STEPS, means, {"jsrl": [0.0] * 5}).env_steps == 5_000  # no learner learns: the plateau
    # a plateau that comes after every learner learns is the budget as it was
    assert world_budget(STEPS, means, {"dqfd": lowest["dqfd"]}) == choose_budget(STEPS, means)


def test_snapshots_through_the_registry_are_the_dqn_familys_networks_on_the_way():
    world = as_world(GridNavConfig(height=5, width=5, n_obstacles=2, n_agents=1, obs_mode="egocentric",
                                   max_steps=30))
    config = curve_config(catalog.get("default"), "sqil", 600, ("dqn.learning_starts=200", "dqn.batch_size=16"))
    taken = [Snapshots("transitions", (300, 600)) for _ in range(2)]
    policies = train_group("sqil", world, [0, 1], algo_config=config, num_demos=20, snapshots=taken)
    for policy, snapshots in zip(policies, taken, strict=True):
        final = snapshots.taken[600][0]
        assert all(torch.equal(final[key], value) for key, value in policy.network.state_dict().items())
        assert not all(torch.equal(snapshots.taken[300][0][key], value) for key, value in final.items())
    with pytest.raises(ValueError, match="snapshots apply to the DQN family .rl, dqfd, jsrl, sqil., not il"):
        train_group("il", world, [0], num_demos=20, snapshots=[Snapshots("transitions", (10,))])


def test_learner_curves_score_each_checkpoint_and_list_what_else_the_learner_used():
    named = catalog.get("default")
    runs = learner_curves(named, "dqfd", (0,), (400, 800), maps=10, num_demos=20,
                          settings=("dqn.learning_starts=200", "dqn.batch_size=16"))
    points = runs[0]["points"]
    assert [point["env_steps"] for point in points] == [400, 800]
    assert 400 <= points[0]["transitions"] < 400 + 16 and 0 <= points[1]["success"] <= 1
    assert runs[0]["extra"]["pretrain_updates"] > 0
