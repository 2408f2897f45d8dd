"""Rendering in all three modes, headless (SDL_VIDEODRIVER=dummy), and GIF files."""

import sys

import numpy as np
import pytest
from PIL import Image

from rilnav.env import render
from rilnav.env.gym_env import GridNavEnv

LAYOUT = "A..o\n.X..\n...G"


def test_ansi_is_the_text_map_with_the_agent_where_it_is():
    env = GridNavEnv(layout=LAYOUT, render_mode="ansi", n_agents=0)
    env.reset(seed=0)
    assert env.render() == LAYOUT
    env.step(3)  # right
    assert env.render().splitlines()[0].startswith(".A")


def test_rgb_array_draws_each_kind_of_cell():
    env = GridNavEnv(layout=LAYOUT, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    cell = render.CELL_PIXELS
    assert frame.shape == (3 * cell, 4 * cell, 3) and frame.dtype == np.uint8

    def centre(row, col):
        return tuple(frame[row * cell + cell // 2, col * cell + cell // 2])

    assert centre(0, 0) == render.AGENT
    assert centre(1, 1) == render.OBSTACLE
    assert centre(2, 3) == render.GOAL
    assert centre(2, 0) == render.BACKGROUND
    assert render.MOVER in {centre(r, c) for r in range(3) for c in range(4)}


def test_pygame_is_not_imported_until_a_frame_is_drawn():
    import subprocess

    code = ("import sys, rilnav, gymnasium; e = gymnasium.make('rilnav/GridNav-v0'); e.reset(seed=0); e.step(0); "
            "print('pygame' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_human_mode_opens_a_window_headless():
    import pygame

    env = GridNavEnv(render_mode="human")
    env.metadata = {**env.metadata, "render_fps": 1000}
    env.reset(seed=0)
    env.step(1)
    assert pygame.display.get_surface().get_size() == (320, 320)
    env.close()
    assert not pygame.display.get_init()


def test_save_gif_writes_every_frame(tmp_path):
    env = GridNavEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    for action in (0, 1, 2):
        env.step(action)
        frames.append(env.render())
    path = render.save_gif(frames, tmp_path / "episode.gif")
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames) and gif.size == (320, 320)
    assert [p.name for p in tmp_path.iterdir()] == ["episode.gif"]  # no temporary left behind
    assert path.stat().st_mode & 0o044  # readable by others, as a plain open() would make it



def test_save_gif_into_a_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        render.save_gif([np.zeros((4, 4, 3), np.uint8)], tmp_path / "missing" / "a.gif")
