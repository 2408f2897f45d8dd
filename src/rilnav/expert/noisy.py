"""A demonstrator that errs: another state policy's action, replaced by a uniformly random one with probability
`noise` (the recorded action is the one taken). The draws are counter-based on (seed, episode, step) of each
GridNav env, so a batch of any size and any order of calls gives each env the same actions."""

from __future__ import annotations

import numpy as np

from rilnav.env.counter_rng import GOLDEN, mix
from rilnav.policy import StatePolicy

_NOISE_STREAM = np.uint64(0xD5)
"""Kept apart from the map and mover streams of `rilnav.env.counter_rng`."""


class NoisyPolicy:
    """`inner`'s action, or with probability `noise` one of the `n_actions` drawn uniformly (it may equal the
    inner one), per GridNav env state."""

    def __init__(self, inner: StatePolicy, noise: float, n_actions: int = 4) -> None:
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise={noise!r} must be between 0 and 1")
        self.inner, self.noise, self.n_actions = inner, float(noise), int(n_actions)

    def act_state(self, state) -> np.ndarray:
        actions = np.asarray(self.inner.act_state(state), dtype=np.int64).copy()
        with np.errstate(over="ignore"):
            key = mix(mix(mix(state.seed.astype(np.uint64) + GOLDEN) ^ _NOISE_STREAM) ^ state.episode.astype(np.uint64))
            key = mix(key ^ state.steps.astype(np.uint64))
            explore = (key >> np.uint64(11)).astype(np.float64) / float(2**53) < self.noise
            random_action = (mix(key ^ np.uint64(1)) >> np.uint64(32)) % np.uint64(self.n_actions)
        actions[explore] = random_action[explore].astype(np.int64)
        return actions
