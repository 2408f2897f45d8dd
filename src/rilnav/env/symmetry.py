"""The grid world's mirror symmetries, as transforms of observations (both modes) and of actions.

The rules do not change when the map is mirrored up-down or left-right, or (on a square map) transposed: moving
agents pick among the four directions uniformly, and the grid's edges mirror with it. So a transition seen in
one frame is a valid transition in each mirrored frame, with the action mapped alike. Replaying transitions in
random mirrored frames gives DQN up to 8 times the experience from the same episodes (data augmentation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rilnav.env.config import GridNavConfig

DIRECTIONS = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)])
"""(d_row, d_col) of the actions 0 up, 1 down, 2 left, 3 right."""


@dataclass(frozen=True)
class Symmetries:
    """Transform k maps a flattened observation `obs` to `obs[source[k]] * sign[k]` and action a to
    `actions[k, a]`; transform 0 is the identity."""

    source: np.ndarray
    """(K, D) int64: which input feature each output feature reads."""
    sign: np.ndarray | None
    """(K, D) float32: +1 or -1 (the egocentric goal offset changes sign under a mirror); None: all +1."""
    actions: np.ndarray
    """(K, 4) int64: the mapped action."""

    def apply(self, obs: np.ndarray, actions: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row i of a batch in frame `which[i]`: (observations, actions), in the observations' shape and dtype."""
        flat = obs.reshape(len(obs), -1)
        moved = flat[np.arange(len(obs))[:, None], self.source[which]]
        if self.sign is not None:
            moved = moved * self.sign[which]
        return moved.reshape(obs.shape), self.actions[which, actions]


def _mirror_ops(square: bool) -> list[tuple[bool, bool, bool]]:
    """(transpose, flip rows, flip columns) for each symmetry: 8 on a square map, 4 otherwise."""
    return [(t, r, c) for t in ((False, True) if square else (False,)) for r in (False, True) for c in (False, True)]


def _transform(grid: np.ndarray, transpose: bool, flip_rows: bool, flip_cols: bool) -> np.ndarray:
    if transpose:
        grid = grid.T
    if flip_rows:
        grid = grid[::-1]
    if flip_cols:
        grid = grid[:, ::-1]
    return grid


def _mapped_directions(op: tuple[bool, bool, bool]) -> np.ndarray:
    """Where each action's direction points after the transform: mark the cell one step that way from the
    centre of a 3 x 3 grid and find it again."""
    mapped = []
    for d_row, d_col in DIRECTIONS:
        marker = np.zeros((3, 3), dtype=np.int64)
        marker[1 + d_row, 1 + d_col] = 1
        row, col = np.argwhere(_transform(marker, *op))[0]
        mapped.append((row - 1, col - 1))
    return np.array(mapped)


def mirror_symmetries(world: GridNavConfig) -> Symmetries:
    """The symmetries of `world`'s observation: 8 on a square map, 4 otherwise."""
    ops = _mirror_ops(world.height == world.width)
    action_maps = [[int(np.flatnonzero((DIRECTIONS == m).all(axis=1))[0]) for m in _mapped_directions(op)]
                   for op in ops]
    if world.obs_mode == "grid":  # four H x W planes of the whole map
        plane = np.arange(world.height * world.width).reshape(world.height, world.width)
        size = plane.size
        sources = [np.concatenate([_transform(plane, *op).ravel() + p * size for p in range(4)]) for op in ops]
        return Symmetries(np.array(sources, dtype=np.int64), None, np.array(action_maps, dtype=np.int64))
    v = world.view_size
    plane = np.arange(v * v).reshape(v, v)
    sources, signs = [], []
    for op in ops:
        moved = _transform(plane, *op).ravel()
        mapped = _mapped_directions(op)
        # the goal offset (d_row, d_col) moves like a direction: d_row along where "down" went, d_col "right"
        down, right = mapped[1], mapped[3]
        offset_source = [3 * v * v + int(np.flatnonzero(np.array([down[k], right[k]]))[0]) for k in range(2)]
        offset_sign = [float(down[k] + right[k]) for k in range(2)]
        sources.append(np.concatenate([moved + p * v * v for p in range(3)] + [np.array(offset_source)]))
        signs.append(np.concatenate([np.ones(3 * v * v), offset_sign]))
    return Symmetries(np.array(sources, dtype=np.int64), np.array(signs, dtype=np.float32),
                      np.array(action_maps, dtype=np.int64))
