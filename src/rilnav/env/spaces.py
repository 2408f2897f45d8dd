"""Gymnasium spaces of the grid world, derived from its config."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from rilnav.env import core
from rilnav.env.config import GridNavConfig


def observation_space(config: GridNavConfig) -> spaces.Box:
    """`grid`: uint8 {0, 1} planes (4, H, W); `egocentric`: float32 vector in [-1, 1]."""
    shape = core.observation_shape(config)
    if config.obs_mode == "grid":
        return spaces.Box(low=0, high=1, shape=shape, dtype=np.uint8)
    return spaces.Box(low=-1.0, high=1.0, shape=shape, dtype=np.float32)


def action_space() -> spaces.Discrete:
    """0 up, 1 down, 2 left, 3 right."""
    return spaces.Discrete(len(core.ACTIONS))
