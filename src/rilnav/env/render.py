"""Drawing the grid world: RGB frames and a window with pygame-ce (imported lazily), GIF files with Pillow.

Headless use never imports pygame; tests run it with `SDL_VIDEODRIVER=dummy`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image

from rilnav.atomic import atomic_write, check_writable
from rilnav.env.layouts import grid_to_text

if TYPE_CHECKING:  # annotations only: importing the renderer needs no Numba
    from rilnav.env.core import EnvState  # start-up: annotations only, no Numba

CELL_PIXELS = 32
BACKGROUND = (245, 245, 240)
GRID_LINE = (210, 210, 200)
OBSTACLE = (70, 70, 80)
GOAL = (60, 170, 90)
AGENT = (220, 60, 50)
MOVER = (50, 110, 210)


def _pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame  # lazy: pygame starts SDL and greets on stdout; headless use never needs it

    return pygame


def text_frame(state: EnvState, index: int = 0) -> str:
    """The `ansi` render of env `index`: the map in the text format, `A` at the agent's current cell."""
    return grid_to_text(
        state.obstacles[index], tuple(state.goal[index]), tuple(state.agent[index]), state.others[index].tolist()
    )


def _draw(pygame: Any, surface: Any, state: EnvState, index: int, cell: int) -> None:
    height, width = state.obstacles.shape[1:]
    surface.fill(BACKGROUND)
    for row in range(height):
        for col in range(width):
            rect = pygame.Rect(col * cell, row * cell, cell, cell)
            if state.obstacles[index, row, col]:
                pygame.draw.rect(surface, OBSTACLE, rect)
            pygame.draw.rect(surface, GRID_LINE, rect, 1)
    goal_row, goal_col = state.goal[index]
    pygame.draw.rect(surface, GOAL, pygame.Rect(goal_col * cell + 3, goal_row * cell + 3, cell - 6, cell - 6))
    radius = max(cell // 2 - 4, 2)
    for row, col in state.others[index]:
        pygame.draw.circle(surface, MOVER, (col * cell + cell // 2, row * cell + cell // 2), radius)
    row, col = state.agent[index]
    pygame.draw.circle(surface, AGENT, (col * cell + cell // 2, row * cell + cell // 2), radius)


def rgb_frame(state: EnvState, index: int = 0, cell: int = CELL_PIXELS) -> np.ndarray:
    """The `rgb_array` render of env `index`: uint8 (H * cell, W * cell, 3)."""
    pygame = _pygame()
    height, width = state.obstacles.shape[1:]
    surface = pygame.Surface((width * cell, height * cell))
    _draw(pygame, surface, state, index, cell)
    return np.ascontiguousarray(pygame.surfarray.array3d(surface).transpose(1, 0, 2))


class Window:
    """The `human` render: a pygame window showing frames at a fixed rate."""

    def __init__(self, title: str = "rilnav", fps: int = 8) -> None:
        self._pygame = _pygame()
        self._fps = fps
        self._title = title
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Blit an RGB frame (H, W, 3) and wait for the frame rate."""
        pygame = self._pygame
        if self._screen is None:
            pygame.display.init()
            pygame.display.set_caption(self._title)
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        pygame.surfarray.blit_array(self._screen, frame.transpose(1, 0, 2))
        pygame.display.flip()
        self._clock.tick(self._fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: int = 8) -> Path:
    """Write RGB frames as an animated GIF, atomically (a temporary file in the same folder, then rename)."""
    if not frames:
        raise ValueError("no frames to save")
    path = check_writable(path)
    images = [Image.fromarray(frame) for frame in frames]
    with atomic_write(path) as file:
        images[0].save(file, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(int(1000 / fps), 20), loop=0)
    return path
