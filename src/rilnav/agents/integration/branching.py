"""What an action is worth in a state: its return when taken there and a given policy plays on, estimated from
re-seeded rollouts of the saved episode (`World.save_envs` / `World.branch`).

Every action of a state is played out under the same re-seedings (common random numbers): rollout r of each
action sees the same moving agents' draws, so the difference of two actions' returns carries no noise from the
movers where the two futures coincide, and identical actions get identical returns. Rollouts are always
re-seeded (reseed >= 1), so an estimate never uses the episode's own future. Cost: states x actions x rollouts
episodes, each from its state to its end, played in batches of at most `chunk` episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rilnav.rollout import play
from rilnav.worlds import World

CHUNK = 8192
"""Branched episodes played at once (bounds the memory of an estimate of any size)."""
ActFn = Callable[[np.ndarray], np.ndarray]
"""observations (B, ...) -> greedy actions (B,): the policy that plays on after the first action (given the
observations of the episodes still running only)."""


def action_returns(world: World, saved: Sequence[Any], steps_taken: np.ndarray, actions: np.ndarray,
                   play_on: ActFn, rollouts: int, first_rollout: int = 0, chunk: int = CHUNK) -> np.ndarray:
    """(states, actions, rollouts) returns: from saved state i, action `actions[i, j]`, then `play_on` to the end,
    under re-seeding `first_rollout + r + 1` for rollout r (so later calls with `first_rollout` moved on add
    independent rollouts). `steps_taken[i]`: the steps state i's episode had taken when it was saved."""
    actions = np.asarray(actions, dtype=np.int64)
    states, per_state = actions.shape
    if len(saved) != states or len(steps_taken) != states:
        raise ValueError(f"{len(saved)} saved states and {len(steps_taken)} step counts for {states} rows of actions")
    if rollouts < 1:
        raise ValueError(f"rollouts={rollouts} must be >= 1")
    # Episode e = ((i * per_state) + j) * rollouts + r: state i, its action j, rollout r.
    state_of = np.repeat(np.arange(states), per_state * rollouts)
    first = np.repeat(actions.reshape(-1), rollouts)
    reseed = np.tile(np.arange(rollouts, dtype=np.uint64) + np.uint64(first_rollout + 1), states * per_state)
    returns = np.empty(len(state_of))
    for start in range(0, len(state_of), chunk):
        part = slice(start, start + chunk)
        batch = world.branch([saved[i] for i in state_of[part]], reseed[part])
        outcomes = play(world, batch, _first_then(first[part], play_on), steps_taken=steps_taken[state_of[part]])
        returns[part] = outcomes.returns
    return returns.reshape(states, per_state, rollouts)


def _first_then(first: np.ndarray, play_on: ActFn) -> Callable:
    """`choose` for a branch: the given action on its first step, then `play_on`'s."""
    started = [False]

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        if not started[0]:
            started[0] = True
            return first[rows]
        return np.asarray(play_on(batch.observations()[rows]))

    return choose


def return_difference(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """From (states, 2, rollouts) returns: per state, the mean of action 0's return minus action 1's over the
    paired rollouts, and that mean's standard error (0 with one rollout)."""
    difference = returns[:, 0, :] - returns[:, 1, :]
    n = difference.shape[1]
    error = difference.std(axis=1, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(len(difference))
    return difference.mean(axis=1), error
