"""MiniGrid's Dynamic-Obstacles envs as worlds: MiniGrid's own env and dynamics, its 3 actions (left, right,
forward), its 7x7 egocentric image flattened to 147 values in [0, 1], and an expert planner.

Success: the episode terminates with a positive reward (the goal). Collision: it terminates with a negative one
(MiniGrid gives -1 for moving forward into an obstacle or a wall)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from rilnav.expert.minigrid_planner import DynamicObstaclesExpert
from rilnav.worlds.base import WorldError
from rilnav.worlds.gym_adapter import GymWorld, Reading, terminated_with_penalty, terminated_with_reward

DYNAMIC_OBSTACLES = tuple(f"MiniGrid-Dynamic-Obstacles-{size}-v0" for size in ("5x5", "6x6", "8x8", "16x16"))
IMAGE_SCALE = 10.0
"""The largest value of MiniGrid's image encoding (object type; colours and states are smaller)."""


def import_minigrid() -> None:
    """Import minigrid (which registers its ids), or say how to get it."""
    try:
        import minigrid  # noqa: F401
    except ImportError:
        raise WorldError("MiniGrid worlds need the minigrid package: pip install 'rilnav[minigrid]'") from None


def flat_image(env: gymnasium.Env) -> gymnasium.Env:
    """MiniGrid's dict observation -> its (7, 7, 3) image, flattened and scaled to float32 in [0, 1]."""
    from minigrid.wrappers import ImgObsWrapper  # optional dependency: rilnav[minigrid]

    image = ImgObsWrapper(env)
    size = int(np.prod(image.observation_space.shape))
    box = spaces.Box(0.0, 1.0, shape=(size,), dtype=np.float32)
    return gymnasium.wrappers.TransformObservation(image, scaled_flat, box)


def scaled_flat(image: np.ndarray) -> np.ndarray:
    """MiniGrid's (7, 7, 3) image encoding as 147 float32 values in [0, 1]."""
    return (image.reshape(-1) / IMAGE_SCALE).astype(np.float32)


MINIGRID_READING = Reading(success=terminated_with_reward, collision=terminated_with_penalty)


class MiniGridExpert:
    """The Dynamic-Obstacles planner over a batch's envs (see `rilnav.expert.minigrid_planner`)."""

    def __init__(self) -> None:
        self.planner = DynamicObstaclesExpert()

    def act_state(self, envs: list[gymnasium.Env]) -> np.ndarray:
        return self.planner.act_envs(envs)


class MiniGridWorld(GymWorld):
    """A MiniGrid env id as a world (flattened image observations); the expert exists for Dynamic-Obstacles."""

    def __init__(self, env_id: str, kwargs: dict[str, Any] | None = None) -> None:
        import_minigrid()
        super().__init__(env_id, kwargs, reading=MINIGRID_READING, wrappers=(flat_image,), name=env_id)

    def expert(self) -> MiniGridExpert | None:
        return MiniGridExpert() if "Dynamic-Obstacles" in self.env_id else None

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "minigrid", "id": self.env_id, "kwargs": self.kwargs} | self.file_fields()

    def describe(self) -> str:
        return f"{self.env_id} (MiniGrid, flattened 7x7 image)"
