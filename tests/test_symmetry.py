"""Mirror symmetries: a mirrored map observed from the mirrored state is the transformed observation, and
the mapped action leads to the mirrored next state; DQN trains with them."""

import numpy as np
import pytest

from rilnav import GridNavConfig
from rilnav.agents.dqn.dqn import DQNConfig, train_dqn
from rilnav.env import core
from rilnav.env.symmetry import _mirror_ops, _transform, mirror_symmetries
from rilnav.worlds import as_world

MAP = ["A...X.", ".X....", "...X..", "X.....", "..X..G", "......"]


def _world(rows, view=5, mode="egocentric"):
    return GridNavConfig(layout="\n".join(rows), obs_mode=mode, view_size=view, n_agents=0)


@pytest.mark.parametrize("view, mode", [(3, "egocentric"), (5, "egocentric"), (5, "grid")])
def test_mirrored_maps_give_transformed_observations_step_after_step(view, mode):
    symmetries = mirror_symmetries(_world(MAP, view, mode))
    assert len(symmetries.actions) == 8 and np.array_equal(symmetries.actions[0], [0, 1, 2, 3])
    grid = np.array([list(row) for row in MAP])
    rng = np.random.default_rng(0)
    for k, op in enumerate(_mirror_ops(square=True)):
        mirrored = _world(["".join(row) for row in _transform(grid, *op)], view, mode)
        state, other = core.reset(_world(MAP, view, mode), [0]), core.reset(mirrored, [0])
        for _ in range(12):
            obs = core.observe(state)
            expected, _ = symmetries.apply(obs, np.zeros(1, dtype=np.int64), np.array([k]))
            assert expected.dtype == obs.dtype and expected.shape == obs.shape
            np.testing.assert_array_equal(core.observe(other), expected)
            action = rng.integers(0, 4, size=1)
            first = core.step_inplace(state, action)
            second = core.step_inplace(other, symmetries.actions[k, action])
            assert first.reward[0] == second.reward[0] and first.terminated[0] == second.terminated[0]
            if first.terminated[0]:
                break


def test_a_rectangular_map_has_only_the_four_flips():
    for mode in ("egocentric", "grid"):
        assert len(mirror_symmetries(GridNavConfig(height=6, width=9, obs_mode=mode)).actions) == 4


def test_dqn_trains_with_augmentation_and_it_changes_the_updates():
    world = GridNavConfig(height=5, width=5, n_obstacles=2, n_agents=1, obs_mode="egocentric", max_steps=30)
    config = DQNConfig(episodes=None, iterations=40, learning_starts=64, batch_size=16)
    assert config.augment  # the default
    augmented, log = train_dqn(as_world(world), config, seed=0)
    plain, _ = train_dqn(as_world(world), DQNConfig(**{**config.to_dict(), "augment": False}), seed=0)
    assert log.updates == 40
    assert any(not np.array_equal(a, b) for a, b in zip(plain.state_dict().values(),
                                                          augmented.state_dict().values(), strict=True))
