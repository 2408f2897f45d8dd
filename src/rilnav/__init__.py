"""rilnav: Reinforcement Imitation Learning (DQN + behaviour cloning + a learned gate) in dynamic grid worlds.

Importing rilnav registers the Gymnasium id `rilnav/GridNav-v0` (single and native vector env).
"""

from typing import Any

from rilnav._version import __version__
from rilnav.env.config import GridNavConfig
from rilnav.env.registration import register_envs
from rilnav.evaluate import (
    evaluate,  # the function; the module stays importable as rilnav.evaluate
)

__all__ = ["GridNavConfig", "__version__", "evaluate", "load", "train"]

register_envs()


def __getattr__(name: str) -> Any:
    """`rilnav.train` and `rilnav.load`, imported on first use: they bring in torch (a lazy boundary,
    docs/architecture.md)."""
    if name in ("train", "load"):
        from rilnav.agents import api  # start-up: torch

        return getattr(api, name)
    raise AttributeError(f"module 'rilnav' has no attribute {name!r}")
