"""Does the gate lean on RL where the world is more dynamic (the paper's claim)? The gate's weight w on the
RL policy, averaged by the number of moving agents near the agent, on the states the RIL policy visits."""

from __future__ import annotations

import numpy as np

from rilnav.env import core
from rilnav.rollout import rollout
from rilnav.worlds import World

NEAR = 2
"""Manhattan distance within which a moving agent counts as near: it can collide with the agent next step."""


def near_agents(state: core.EnvState, radius: int = NEAR) -> np.ndarray:
    """(B,) the number of moving agents within Manhattan distance `radius` of the agent."""
    if state.others.shape[1] == 0:
        return np.zeros(state.batch_size, dtype=np.int64)
    distance = np.abs(state.others - state.agent[:, None, :]).sum(axis=2)
    return (distance <= radius).sum(axis=1).astype(np.int64)


def weight_by_crowding(policy, world: World, seeds: np.ndarray) -> list[tuple[int, int, float]]:
    """(near agents, decisions, mean w) for each crowding level seen while `policy` (an `IntegratedPolicy`)
    plays one greedy episode per map of a GridNav world."""
    near_seen, weights_seen = [], []

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()
        near_seen.append(near_agents(batch.state)[rows])
        weights_seen.append(policy.weights(obs)[rows])
        return policy.act(obs)[rows]

    rollout(world, seeds, choose)
    near, weights = np.concatenate(near_seen), np.concatenate(weights_seen).astype(np.float64)
    return [(int(level), int((near == level).sum()), float(weights[near == level].mean()))
            for level in np.unique(near)]
