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


def check_beats_random(policy: Policy, world: World, seed: int, what: str, advice: str,
                       maps: int = CHECK_MAPS) -> None:
    """Raise `FitFailed` unless `policy`'s mean return on `maps` validation maps beats a uniform-random policy's
    on the same maps by two standard errors of the paired difference."""
    seeds = LEARNING_CHECK.maps(world, seed, maps)
    learner = run_episodes(policy, world, seeds)
    chance = run_episodes(RandomPolicy(seed, world.n_actions), world, seeds)
    difference = learner.returns - chance.returns
    margin = 2 * float(difference.std(ddof=1)) / np.sqrt(len(difference))
    if not float(difference.mean()) > margin:
        raise FitFailed(f"{what} did not learn: its greedy policy's mean return on {maps} validation maps is "
                        f"{learner.returns.mean():+.3f} (success {learner.success.mean():.3f}), against "
                        f"{chance.returns.mean():+.3f} (success {chance.success.mean():.3f}) for random actions; "
                        f"{advice}")
