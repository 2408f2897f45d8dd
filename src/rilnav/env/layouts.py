"""Text maps: parse and emit the format of docs/environment.md, "Maps" (`A` start, `G` goal, `X` obstacle,
`o` mover, `.` free).

One row a line. Leading and trailing blank lines and surrounding spaces on a line are ignored, so a map
can sit indented inside a TOML multi-line string; every error names the line and column it found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

START, GOAL, OBSTACLE, MOVER, FREE = "A", "G", "X", "o", "."
ALLOWED = (START, GOAL, OBSTACLE, MOVER, FREE)

Cell = tuple[int, int]


class LayoutError(ValueError):
    """A text map that cannot be used; the message names the line and column."""


@dataclass(frozen=True)
class Layout:
    """A fixed map: grid size, start, goal, static obstacles and the moving agents' starting cells."""

    height: int
    """Number of rows."""
    width: int
    """Number of columns."""
    start: Cell
    """(row, col) of the agent's start `A`."""
    goal: Cell
    """(row, col) of the goal `G`."""
    obstacles: tuple[Cell, ...]
    """(row, col) of every `X`, in reading order."""
    movers: tuple[Cell, ...]
    """(row, col) of every moving agent's start `o`, in reading order (this is the agents' index order)."""

    def obstacle_mask(self) -> np.ndarray:
        """(height, width) bool array, True on obstacles."""
        mask = np.zeros((self.height, self.width), dtype=np.bool_)
        for row, col in self.obstacles:
            mask[row, col] = True
        return mask


def _where(line_numbers: list[int], row: int, col: int) -> str:
    return f"line {line_numbers[row]}, column {col + 1}"


def parse_layout(text: str) -> Layout:
    """Parse a text map; raises `LayoutError` naming the line and column of the first problem."""
    if not isinstance(text, str):
        raise LayoutError(f"layout must be a text map (str), got {type(text).__name__}")
    numbered = [(number, line.strip()) for number, line in enumerate(text.splitlines(), start=1)]
    while numbered and not numbered[0][1]:
        numbered.pop(0)
    while numbered and not numbered[-1][1]:
        numbered.pop()
    if not numbered:
        raise LayoutError("layout is empty: expected rows of A G X o .")
    line_numbers = [number for number, _ in numbered]
    rows = [line for _, line in numbered]
    width = len(rows[0])
    found: dict[str, list[Cell]] = {char: [] for char in ALLOWED}
    for row, line in enumerate(rows):
        if not line:
            raise LayoutError(f"line {line_numbers[row]}: empty row inside the map")
        if len(line) != width:
            raise LayoutError(
                f"{_where(line_numbers, row, min(len(line), width))}: ragged rows: this row has {len(line)} "
                f"cells but line {line_numbers[0]} has {width}"
            )
        for col, char in enumerate(line):
            if char not in found:
                raise LayoutError(
                    f"{_where(line_numbers, row, col)}: unknown character {char!r} (allowed: A G X o .)"
                )
            if char in (START, GOAL) and found[char]:
                first = found[char][0]
                raise LayoutError(
                    f"{_where(line_numbers, row, col)}: a second {char!r} "
                    f"(the first is at {_where(line_numbers, *first)}); a map has exactly one"
                )
            found[char].append((row, col))
    for char, name in ((START, "start"), (GOAL, "goal")):
        if not found[char]:
            raise LayoutError(f"no {name} {char!r} in the map (lines {line_numbers[0]}-{line_numbers[-1]})")
    layout = Layout(
        height=len(rows),
        width=width,
        start=found[START][0],
        goal=found[GOAL][0],
        obstacles=tuple(found[OBSTACLE]),
        movers=tuple(found[MOVER]),
    )
    from rilnav.env.reach import is_reachable  # start-up: importing rilnav needs no Numba

    if not is_reachable(layout.obstacle_mask(), *layout.start, *layout.goal):
        raise LayoutError(
            f"{_where(line_numbers, *layout.goal)}: goal 'G' is not reachable from the start 'A' at "
            f"{_where(line_numbers, *layout.start)} around the obstacles"
        )
    return layout


def grid_to_text(
    obstacles: np.ndarray, goal: Cell, agent: Cell | None, movers: np.ndarray | list[Cell]
) -> str:
    """Emit a map in the text format from arrays: the inverse of `parse_layout` (and the `ansi` render).

    Where the agent shares a cell with a mover (a collision), the agent's `A` is shown.
    """
    chars = np.where(np.asarray(obstacles, dtype=bool), OBSTACLE, FREE).astype("<U1")
    chars[goal[0], goal[1]] = GOAL
    for row, col in movers:
        chars[row, col] = MOVER
    if agent is not None:
        chars[agent[0], agent[1]] = START
    return "\n".join("".join(line) for line in chars)


def format_layout(layout: Layout) -> str:
    """Emit a `Layout` as text; `parse_layout(format_layout(x)) == x`."""
    return grid_to_text(layout.obstacle_mask(), layout.goal, layout.start, list(layout.movers))
