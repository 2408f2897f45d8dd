"""What evaluation and data collection consume: a policy maps a batch of observations (or core states) to
actions. Learning modules, the expert and the random baseline all satisfy these protocols."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from rilnav.env.core import EnvState


@runtime_checkable
class Policy(Protocol):
    """Observations (B, *obs_shape) in, actions (B,) int64 in 0..3 out."""

    def act(self, observations: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class StatePolicy(Protocol):
    """A policy that can read the full batched core state (the expert does; learners do not)."""

    def act_state(self, state: EnvState) -> np.ndarray: ...


class RandomPolicy:
    """Uniformly random actions from its own seeded generator (the reference line below every learner)."""

    def __init__(self, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, observations: np.ndarray) -> np.ndarray:
        return self._rng.integers(0, 4, size=len(observations), dtype=np.int64)
