"""Gymnasium registration of `rilnav/GridNav-v0` (entry point and native vector entry point)."""

from __future__ import annotations

import gymnasium

ENV_ID = "rilnav/GridNav-v0"


def register_envs() -> None:
    """Register the ids once; importing rilnav calls this."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="rilnav.env.gym_env:GridNavEnv",
        vector_entry_point="rilnav.env.vector:GridNavVectorEnv",
    )
