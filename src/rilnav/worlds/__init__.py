"""Worlds: the interface rilnav's learners see (`World`), GridNav's native world, and an adapter for any
Gymnasium env (MiniGrid's Dynamic-Obstacles with an expert). `as_world` takes a `GridNavConfig`, a world or a
registered env id; `from_dict` rebuilds a world from its `to_dict` (run directories, demonstration files)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rilnav.env.config import GridNavConfig, config_from_kwargs
from rilnav.env.registration import ENV_ID
from rilnav.worlds.base import (FILE_FIELDS, DemonstrationsFile, EpisodeBatch, SeedRanges, StatePolicy, StepOutcome,
                                World, WorldError)
from rilnav.worlds.gym_adapter import GymWorld, Reading

if TYPE_CHECKING:  # start-up: the names below load when first used (`__getattr__`)
    from rilnav.worlds.dynamic_obstacles import DynamicObstaclesWorld, native_dynamic_obstacles  # start-up
    from rilnav.worlds.gridnav import GridNavWorld  # start-up

__all__ = ["DemonstrationsFile", "DynamicObstaclesWorld", "EpisodeBatch", "GridNavWorld", "GymWorld", "Reading",
           "SeedRanges", "StatePolicy", "StepOutcome", "World", "WorldError", "as_world", "from_dict", "make",
           "native_dynamic_obstacles"]


def __getattr__(name: str) -> Any:
    if name == "GridNavWorld":  # imported on first use: it brings in the Numba kernels (rilnav/env/core.py)
        from rilnav.worlds.gridnav import GridNavWorld  # start-up

        return GridNavWorld
    if name in ("DynamicObstaclesWorld", "native_dynamic_obstacles"):  # MiniGrid's rules natively; Numba on first step
        from rilnav.worlds import dynamic_obstacles  # start-up

        return getattr(dynamic_obstacles, name)
    raise AttributeError(f"module 'rilnav.worlds' has no attribute {name!r}")


def make(env_id: str, **kwargs: Any) -> World:
    """The world of a Gymnasium id: rilnav's own (native), MiniGrid's (with its adapter), or any other; and the
    native Dynamic-Obstacles ids ("rilnav/DynamicObstacles-8x8-v0": MiniGrid's rules on a batched core)."""
    if not isinstance(env_id, str) or not env_id:
        raise WorldError(f"env id must be a non-empty string, got {env_id!r}")
    if env_id == ENV_ID:
        from rilnav.worlds.gridnav import GridNavWorld  # start-up: Numba

        return GridNavWorld(config_from_kwargs(kwargs.pop("config", None), kwargs))
    if env_id.startswith("rilnav/DynamicObstacles-"):
        from rilnav.worlds.dynamic_obstacles import native_dynamic_obstacles  # start-up

        return native_dynamic_obstacles(env_id, **kwargs)
    if env_id.startswith("MiniGrid-"):
        from rilnav.worlds.minigrid import MiniGridWorld, import_minigrid  # optional: MiniGrid

        import_minigrid()
        return MiniGridWorld(env_id, kwargs)
    return GymWorld(env_id, kwargs)


def as_world(world: World | GridNavConfig | str) -> World:
    """A world from what a user gives: a world, a `GridNavConfig`, or a registered env id."""
    if isinstance(world, World):
        return world
    if isinstance(world, GridNavConfig):
        from rilnav.worlds.gridnav import GridNavWorld  # start-up: Numba

        return GridNavWorld(world)
    if isinstance(world, str):
        return make(world)
    raise WorldError(f"must be a GridNavConfig, a World or a registered env id, got {type(world).__name__}")


def from_dict(data: dict[str, Any]) -> World:
    """Inverse of `World.to_dict` (a GridNav config's fields, or a Gymnasium id with its kwargs)."""
    if not isinstance(data, dict):
        raise WorldError(f"a world description must be a JSON object, got {type(data).__name__}")
    data = dict(data)
    recorded = [data.pop(key, None) for key in FILE_FIELDS]
    if any(value is not None for value in recorded):  # as recorded: the file is read (and re-hashed) when used
        if not all(isinstance(value, str) for value in recorded):
            raise WorldError(f"a world description's {' and '.join(FILE_FIELDS)} must both be strings")
        return from_dict(data).with_demonstrations(DemonstrationsFile(*recorded))
    kind = data.get("kind")
    if kind is None:
        from rilnav.worlds.gridnav import DEMONSTRATOR_FIELDS, GridNavWorld  # start-up: Numba

        fields = dict(data)
        demonstrator = {key: fields.pop(key) for key in DEMONSTRATOR_FIELDS if key in fields}
        return GridNavWorld(GridNavConfig.from_dict(fields), **demonstrator)
    if kind == "dynamic-obstacles":
        from rilnav.env.dynamic_obstacles_config import DynamicObstaclesConfig  # start-up
        from rilnav.worlds.dynamic_obstacles import DynamicObstaclesWorld  # start-up

        try:
            return DynamicObstaclesWorld(DynamicObstaclesConfig.from_dict(data))
        except (TypeError, ValueError) as error:
            raise WorldError(f"bad dynamic-obstacles world description {data!r}: {error}") from None
    if kind in ("gymnasium", "minigrid") and isinstance(data.get("id"), str) and isinstance(data.get("kwargs"), dict):
        return make(data["id"], **data["kwargs"])
    raise WorldError(f"unknown world description {data!r}: expected GridNav fields, kind gymnasium/minigrid "
                     "with id and kwargs, or kind dynamic-obstacles with its fields")
