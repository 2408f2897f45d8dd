"""Learners that did not learn are an error, not a saved policy acting at random (docs/reliability.md).

`FitFailed` is raised by behaviour cloning whose validation accuracy stays at the majority-action share, and by
a DQN or a behaviour-cloned policy whose greedy policy does not beat a uniform-random one on held-out validation
maps (`check_beats_random`: BC can agree with the expert on most states and still collide on the rest).
"""

from __future__ import annotations

import numpy as np

from rilnav.agents.base.validation_maps import LEARNING_CHECK
from rilnav.evaluate import run_episodes
from rilnav.policy import Policy, RandomPolicy
from rilnav.worlds import World


class FitFailed(ValueError):
    """Training ended at chance level; the message says what was measured and what to change."""


CHECK_MAPS = 200
"""Validation maps (of the learning-check block) the greedy policy and the random one both play."""


def beats(learner: np.ndarray, chance: np.ndarray) -> bool:
    """Whether the learner's mean beats chance's on the same maps by two standard errors of the paired
    difference."""
    difference = np.asarray(learner, dtype=np.float64) - np.asarray(chance, dtype=np.float64)
    margin = 2 * float(difference.std(ddof=1)) / np.sqrt(len(difference))
    return float(difference.mean()) > margin


def check_beats_random(policy: Policy, world: World, seed: int, what: str, advice: str,
                       maps: int = CHECK_MAPS) -> None:
    """Raise `FitFailed` unless `policy`'s mean return on `maps` validation maps beats a uniform-random policy's
    on the same maps by two standard errors of the paired difference, and, where the world's success means
    learning (`World.success_meaningful`), its success rate too: a DQN that learned to stand still and stay clear
    of collisions beats random on return and reaches nothing."""
    seeds = LEARNING_CHECK.maps(world, seed, maps)
    learner = run_episodes(policy, world, seeds)
    chance = run_episodes(RandomPolicy(seed, world.n_actions), world, seeds)
    if world.success_meaningful and not beats(learner.success, chance.success):
        raise FitFailed(f"{what} did not learn: its greedy policy's success on {maps} validation maps is "
                        f"{learner.success.mean():.3f} (return {learner.returns.mean():+.3f}), within chance's "
                        f"{chance.success.mean():.3f} (return {chance.returns.mean():+.3f}) for random actions; "
                        f"{advice}")
    if not beats(learner.returns, chance.returns):
        raise FitFailed(f"{what} did not learn: its greedy policy's mean return on {maps} validation maps is "
                        f"{learner.returns.mean():+.3f} (success {learner.success.mean():.3f}), against "
                        f"{chance.returns.mean():+.3f} (success {chance.success.mean():.3f}) for random actions; "
                        f"{advice}")
