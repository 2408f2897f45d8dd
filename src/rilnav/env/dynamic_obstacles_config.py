"""`DynamicObstaclesConfig`: MiniGrid's Dynamic-Obstacles env (minigrid 3.3 `DynamicObstaclesEnv`) as the typed,
validated configuration of rilnav's native version of it (`rilnav.env.dynamic_obstacles`).

No Numba here: a world can be described, compared and rebuilt from its description without loading the kernels.
The fields are MiniGrid's constructor arguments, with its defaults; `env_id_config` maps the registered ids (and
rilnav's native ids for them) to their fields, as MiniGrid's `register` calls do.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

KIND = "dynamic-obstacles"
"""The `kind` of the native world's description (`rilnav.worlds.from_dict`)."""
MIN_SIZE, MAX_SIZE = 4, 256
"""Grid sides allowed: 4 leaves two free cells inside the walls (the start and one for a ball); the upper bound
keeps a batch's cell maps small (size**2 bytes an env)."""
MAX_STEPS = 2**31 - 1
"""Steps are counted in int32."""
VIEW_SIZE = 7
"""MiniGrid's `agent_view_size` (its default; Dynamic-Obstacles does not change it)."""

REGISTERED: dict[str, dict[str, Any]] = {
    "5x5": {"size": 5, "n_obstacles": 2},
    "Random-5x5": {"size": 5, "agent_start_pos": None, "n_obstacles": 2},
    "6x6": {"size": 6, "n_obstacles": 3},
    "Random-6x6": {"size": 6, "agent_start_pos": None, "n_obstacles": 3},
    "8x8": {},
    "16x16": {"size": 16, "n_obstacles": 8},
}
"""The keyword arguments of MiniGrid's registered `MiniGrid-Dynamic-Obstacles-<name>-v0` ids (minigrid/__init__.py)."""
MINIGRID_PREFIX = "MiniGrid-Dynamic-Obstacles-"
NATIVE_PREFIX = "rilnav/DynamicObstacles-"


def minigrid_id(name: str) -> str:
    """MiniGrid's id of a registered configuration name ("8x8" -> "MiniGrid-Dynamic-Obstacles-8x8-v0")."""
    return f"{MINIGRID_PREFIX}{name}-v0"


def native_id(name: str) -> str:
    """rilnav's native id of a registered configuration name ("8x8" -> "rilnav/DynamicObstacles-8x8-v0")."""
    return f"{NATIVE_PREFIX}{name}-v0"


NATIVE_IDS = tuple(native_id(name) for name in REGISTERED)
MINIGRID_IDS = tuple(minigrid_id(name) for name in REGISTERED)


def registered_name(env_id: str) -> str | None:
    """The configuration name of a MiniGrid or native Dynamic-Obstacles id, or None for any other string."""
    for prefix in (MINIGRID_PREFIX, NATIVE_PREFIX):
        if isinstance(env_id, str) and env_id.startswith(prefix) and env_id.endswith("-v0"):
            name = env_id[len(prefix):-len("-v0")]
            if name in REGISTERED:
                return name
    return None


def _require_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}={value!r} is not an integer: allowed {low}..{high}")
    if not low <= value <= high:
        raise ValueError(f"{name}={value!r} is out of range: allowed {low}..{high}")
    return int(value)


@dataclass(frozen=True)
class DynamicObstaclesConfig:
    """One Dynamic-Obstacles world: a `size` x `size` room inside walls, the goal in its bottom-right inner corner,
    moving balls. Invalid values raise `ValueError` naming the field, the value and what is allowed."""

    size: int = 8
    """Side of the grid, walls included (MiniGrid's `size`)."""
    n_obstacles: int = 4
    """Balls asked for; MiniGrid keeps `n_obstacles` when it is at most size / 2 + 1, else uses size // 2 (`balls`)."""
    agent_start_pos: tuple[int, int] | None = (1, 1)
    """The agent's start cell (x, y), or None for a uniformly random free cell and direction (the Random ids)."""
    agent_start_dir: int = 0
    """The start direction with a fixed start: 0 east, 1 south, 2 west, 3 north (ignored with a random start)."""
    max_steps: int | None = None
    """Truncation; None is MiniGrid's default, 4 * size**2 (`step_limit`)."""

    def __post_init__(self) -> None:
        size = _require_int("size", self.size, MIN_SIZE, MAX_SIZE)
        inner = (size - 2) ** 2
        _require_int("n_obstacles", self.n_obstacles, 0, MAX_STEPS)
        if self.balls > inner - 2:
            raise ValueError(f"n_obstacles={self.n_obstacles} gives {self.balls} balls, more than the {inner - 2} "
                             f"free cells of a {size}x{size} grid: allowed at most {inner - 2}")
        _require_int("agent_start_dir", self.agent_start_dir, 0, 3)
        if self.max_steps is not None:
            _require_int("max_steps", self.max_steps, 1, MAX_STEPS)
        start = self.agent_start_pos
        if start is not None:
            if isinstance(start, (str, bytes)) or not isinstance(start, (tuple, list)) or len(start) != 2 or any(
                    isinstance(v, bool) or not isinstance(v, int) for v in start):
                raise ValueError(f"agent_start_pos={start!r} must be two integers (x, y) or None")
            start = (int(start[0]), int(start[1]))
            if not all(1 <= v <= size - 2 for v in start):
                raise ValueError(f"agent_start_pos={start!r} is not inside the walls: allowed x and y in "
                                 f"1..{size - 2}, or None (random)")
            if start == self.goal:
                raise ValueError(f"agent_start_pos={start!r} is the goal's cell: allowed any other cell inside "
                                 "the walls, or None (random)")
            object.__setattr__(self, "agent_start_pos", start)

    @property
    def balls(self) -> int:
        """The number of balls MiniGrid places (DynamicObstaclesEnv.__init__'s "reduce obstacles" rule)."""
        return int(self.n_obstacles) if self.n_obstacles <= self.size / 2 + 1 else int(self.size / 2)

    @property
    def step_limit(self) -> int:
        """The step count at which an episode is truncated."""
        return self.max_steps if self.max_steps is not None else 4 * self.size**2

    @property
    def goal(self) -> tuple[int, int]:
        """The goal's cell (x, y): the bottom-right cell inside the walls."""
        return self.size - 2, self.size - 2

    @property
    def random_start(self) -> bool:
        return self.agent_start_pos is None

    @property
    def registered(self) -> str | None:
        """The name of the registered configuration this is ("8x8", "Random-5x5", ...), or None."""
        for name, kwargs in REGISTERED.items():
            if self == DynamicObstaclesConfig(**kwargs):
                return name
        return None

    def minigrid_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of MiniGrid's `DynamicObstaclesEnv` for the same world."""
        return {"size": self.size, "n_obstacles": self.n_obstacles, "agent_start_pos": self.agent_start_pos,
                "agent_start_dir": self.agent_start_dir, "max_steps": self.max_steps}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the kind and every field (`from_dict` gives the same config back)."""
        start = None if self.agent_start_pos is None else list(self.agent_start_pos)
        return {"kind": KIND, "size": self.size, "n_obstacles": self.n_obstacles, "agent_start_pos": start,
                "agent_start_dir": self.agent_start_dir, "max_steps": self.max_steps}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DynamicObstaclesConfig:
        """Inverse of `to_dict` (the kind may be left out); unknown keys raise `ValueError` naming them."""
        values = dict(data)
        kind = values.pop("kind", KIND)
        if kind != KIND:
            raise ValueError(f"kind={kind!r} is not a Dynamic-Obstacles description: allowed {KIND!r}")
        return cls(**_known_fields(values))


def _known_fields(values: Mapping[str, Any]) -> dict[str, Any]:
    allowed = [f.name for f in fields(DynamicObstaclesConfig)]
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(f"unknown Dynamic-Obstacles field(s) {', '.join(unknown)}: allowed {', '.join(allowed)}")
    values = dict(values)
    if isinstance(values.get("agent_start_pos"), list):
        values["agent_start_pos"] = tuple(values["agent_start_pos"])
    return values


def env_id_config(env_id: str, kwargs: Mapping[str, Any] | None = None) -> DynamicObstaclesConfig:
    """The config of a registered id, MiniGrid's ("MiniGrid-Dynamic-Obstacles-8x8-v0") or the native one
    ("rilnav/DynamicObstacles-8x8-v0"), with `kwargs` (MiniGrid's constructor arguments) over its own."""
    name = registered_name(env_id)
    if name is None:
        allowed = ", ".join(NATIVE_IDS + MINIGRID_IDS)
        raise ValueError(f"env id {env_id!r} is not a Dynamic-Obstacles id: allowed {allowed}")
    return DynamicObstaclesConfig(**_known_fields({**REGISTERED[name], **dict(kwargs or {})}))
