"""Breadth-first search on a grid of blocked cells (Numba): reachability and distance fields.

Shared by random-map generation (every map's goal must be reachable) and text-map validation, and by the
expert planner later, so the grid's connectivity is defined in one place: 4-neighbour moves, no diagonals.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Moves in action order: 0 up, 1 down, 2 left, 3 right (row 0 is the top).
ROW_DELTA = np.array([-1, 1, 0, 0], dtype=np.int32)
COL_DELTA = np.array([0, 0, -1, 1], dtype=np.int32)


@njit(cache=True, nogil=True)
def distance_field(blocked: np.ndarray, source_row: int, source_col: int, out: np.ndarray) -> None:
    """Fill `out` (H, W) int32 with the number of moves from the source to each cell; -1 where unreachable.

    `blocked` (H, W) bool marks cells that cannot be entered; the source itself is always counted as free.
    """
    height, width = blocked.shape
    out[:, :] = -1
    queue = np.empty(height * width, dtype=np.int32)
    out[source_row, source_col] = 0
    queue[0] = source_row * width + source_col
    head, tail = 0, 1
    while head < tail:
        cell = queue[head]
        head += 1
        row, col = cell // width, cell % width
        next_distance = out[row, col] + 1
        for move in range(4):
            r = row + ROW_DELTA[move]
            c = col + COL_DELTA[move]
            if 0 <= r < height and 0 <= c < width and not blocked[r, c] and out[r, c] < 0:
                out[r, c] = next_distance
                queue[tail] = r * width + c
                tail += 1


@njit(cache=True, nogil=True)
def is_reachable(blocked: np.ndarray, start_row: int, start_col: int, goal_row: int, goal_col: int) -> bool:
    """True when a 4-neighbour path of unblocked cells joins start to goal."""
    height, width = blocked.shape
    seen = np.empty((height, width), dtype=np.bool_)
    queue = np.empty(height * width, dtype=np.int32)
    return is_reachable_with(blocked, start_row, start_col, goal_row, goal_col, seen, queue)


@njit(cache=True, nogil=True)
def is_reachable_with(blocked, start_row, start_col, goal_row, goal_col, seen, queue) -> bool:
    """`is_reachable` with caller-owned scratch (`seen` (H, W) bool, `queue` (H*W,) int32), for hot loops;
    the search stops as soon as it meets the goal."""
    height, width = blocked.shape
    if start_row == goal_row and start_col == goal_col:
        return True
    seen[:, :] = False
    seen[start_row, start_col] = True
    queue[0] = start_row * width + start_col
    head, tail = 0, 1
    while head < tail:
        cell = queue[head]
        head += 1
        row, col = cell // width, cell % width
        for move in range(4):
            r = row + ROW_DELTA[move]
            c = col + COL_DELTA[move]
            if 0 <= r < height and 0 <= c < width and not blocked[r, c] and not seen[r, c]:
                if r == goal_row and c == goal_col:
                    return True
                seen[r, c] = True
                queue[tail] = r * width + c
                tail += 1
    return False
