"""`rollout.copies`: several candidates scored on the same maps in one batch, where a Python-stepped world lets
the copies that have acted alike share one env. Its outcomes must be those of one env per copy, exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rilnav.rollout import copies, play, rollout
from rilnav.worlds import as_world


def _candidates(maps: int, actions: int = 3):
    """Three deterministic candidates: 0 and 1 always agree, 2 departs from them at some observations."""
    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()[rows].reshape(len(rows), -1)
        key = (obs * np.arange(1, obs.shape[1] + 1)).sum(axis=1)
        chosen = (key * 7).astype(np.int64) % actions
        departs = (rows // maps == 2) & ((key * 13).astype(np.int64) % 4 == 0)
        return np.where(departs, (chosen + 1) % actions, chosen)
    return choose


def _same(a, b) -> None:
    for name in ("returns", "steps", "success", "collided", "truncated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("env_id", ["MiniGrid-Dynamic-Obstacles-5x5-v0", "CartPole-v1"])
def test_copies_that_share_envs_give_exactly_the_outcomes_of_one_env_per_copy(env_id):
    if env_id.startswith("MiniGrid"):
        pytest.importorskip("minigrid")
    world = as_world(env_id)
    seeds = world.seeds.validation(12)
    choose = _candidates(len(seeds), int(world.action_space.n))
    batch = world.copied_episodes(seeds, 3)
    shared = play(world, batch, choose)
    _same(shared, rollout(world, np.tile(seeds, 3), choose))
    _same(shared, copies(world, seeds, 3, choose))
    assert len(set(batch.env_of[:12]) & set(batch.env_of[12:24])) == 12  # candidates 0 and 1 never parted
    assert 12 < len(batch.envs) < 36  # candidate 2 parted from them on some maps, not all at the start


def test_a_gridnav_world_plays_its_copies_as_the_tiled_batch():
    world = as_world("rilnav/GridNav-v0")
    seeds = world.seeds.validation(10)
    choose = _candidates(len(seeds), 4)
    _same(copies(world, seeds, 3, choose), rollout(world, np.tile(seeds, 3), choose))


class Linear:
    """Scores from a fixed random projection of the observation: a deterministic stand-in for a network."""

    def __init__(self, inputs: int, actions: int, seed: int) -> None:
        self.weights = torch.as_tensor(np.random.default_rng(seed).normal(size=(inputs, actions)), dtype=torch.float32)

    def scores(self, observations: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(observations), dtype=torch.float32).reshape(len(observations), -1) @ \
            self.weights


def test_the_threshold_candidates_score_the_same_with_shared_envs_as_with_one_env_each(monkeypatch):
    pytest.importorskip("minigrid")
    from rilnav.agents.integration import arbitration

    world = as_world("MiniGrid-Dynamic-Obstacles-5x5-v0")
    rl, il = Linear(147, 3, 0), Linear(147, 3, 1)
    seeds, thresholds = world.seeds.validation(10), np.array([0.0, 0.5, 1.0, 2.0, np.inf])
    shared = arbitration.candidate_returns(rl, il, world, seeds, thresholds)
    monkeypatch.setattr(arbitration, "copies", lambda world, seeds, count, choose:
                        rollout(world, np.tile(seeds, count), choose))
    assert np.array_equal(shared, arbitration.candidate_returns(rl, il, world, seeds, thresholds))
    assert len(set(np.round(shared, 9))) > 1  # the candidates differ, so the envs were shared and then parted
