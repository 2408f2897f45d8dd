"""What evaluation and data collection consume: a policy maps a batch of observations (or core states) to
actions. Learning modules, the expert and the random baseline all satisfy these protocols."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Observations (B, *obs_shape) in, actions (B,) int64 in 0..n-1 out."""

    def act(self, observations: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class StatePolicy(Protocol):
    """A policy that reads a running batch's state (`EpisodeBatch.state`: a world's expert does; learners do not)."""

    def act_state(self, state: Any) -> np.ndarray: ...


class RandomPolicy:
    """Uniformly random actions from its own seeded generator (the reference line below every learner)."""

    def __init__(self, seed: int = 0, n_actions: int = 4) -> None:
        self._rng = np.random.default_rng(seed)
        self.n_actions = n_actions

    def act(self, observations: np.ndarray) -> np.ndarray:
        return self._rng.integers(0, self.n_actions, size=len(observations), dtype=np.int64)
