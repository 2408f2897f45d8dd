"""`GridNavConfig`: the world's typed, validated configuration, and loading it from TOML."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from rilnav.env.layouts import Layout, LayoutError, parse_layout

OBS_MODES = ("grid", "egocentric")
GENERATORS = ("random", "rooms")
"""How random maps are laid out: obstacles anywhere, or rooms of `room_size` cells a side joined by one-cell doors."""
MAX_SIDE = 512
MAX_STEPS = 2**31 - 1
"""The core counts an episode's steps in int32: a larger `max_steps` could never be reached."""
SMALL_VIEW = 7
"""Egocentric windows up to this side are allowed on any grid (149 values), so one config suits small layouts
too; a larger window may reach at most 2 * max(height, width) - 1, which sees the whole grid from any cell."""
MAX_OBSTACLE_FRACTION = 0.4
"""Random maps may cover at most this share of the cells with obstacles, so that a map whose goal is
reachable is found in a few attempts (past about 40% the free cells stop forming one connected region)."""


def _require_int(name: str, value: Any, low: int, high: int | None = None, what: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}={value!r} is not an integer{what}")
    if value < low or (high is not None and value > high):
        allowed = f">= {low}" if high is None else f"between {low} and {high}"
        raise ValueError(f"{name}={value!r} is out of range: allowed {allowed}{what}")
    return value


def _require_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}={value!r} must be a finite number")
    return float(value)


def _require_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name}={value!r} must be true or false")
    return value


@dataclass(frozen=True)
class GridNavConfig:
    """The grid world. Invalid values raise `ValueError` naming the field, the value and what is allowed."""

    height: int = 10
    """Rows of the grid (overridden by `layout`)."""
    width: int = 10
    """Columns of the grid (overridden by `layout`)."""
    n_obstacles: int = 10
    """Static obstacles placed at random on each map (overridden by `layout`)."""
    n_agents: int = 3
    """Other agents that move at random (overridden by `layout`)."""
    max_steps: int = 100
    """Steps after which an episode is truncated."""
    reward_goal: float = 1.0
    """Added on the step that reaches the goal."""
    reward_collision: float = -1.0
    """Added on a step with a collision (obstacle, another agent, or the wall when `wall_is_obstacle`)."""
    reward_step: float = -0.01
    """Added on every step."""
    collision_ends_episode: bool = True
    """End the episode on a collision; when False the agent is put back where it was and goes on."""
    wall_is_obstacle: bool = False
    """Count a move off the grid as a collision (it always leaves the agent in place)."""
    obs_mode: str = "grid"
    """"grid": uint8 (4, H, W) planes; "egocentric": a float32 window around the agent plus the goal offset."""
    view_size: int = 5
    """Side of the egocentric window (odd)."""
    layout: str | None = None
    """A fixed text map (A G X o .); when set it decides the size, start, goal, obstacles and movers."""
    min_goal_distance: int = 1
    """Least Manhattan distance from start to goal on random maps (ignored with a `layout`)."""
    generator: str = "random"
    """Random maps' layout: "random" (`n_obstacles` anywhere) or "rooms" (walls cut the grid into rooms of
    `room_size` a side, each wall between two rooms has one door at a random place, and `n_obstacles` more lie
    in the rooms). Ignored with a `layout`."""
    room_size: int = 4
    """Side of a room's interior with the "rooms" generator (the last room of a row or column takes what is left)."""
    parsed_layout: Layout | None = field(default=None, init=False, repr=False, compare=False)
    """The parsed `layout`, filled in at construction."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.layout is not None:
            try:
                parsed = parse_layout(self.layout)
            except LayoutError as error:
                raise ValueError(f"layout: {error}") from None
            set_(self, "parsed_layout", parsed)
            set_(self, "height", parsed.height)
            set_(self, "width", parsed.width)
            set_(self, "n_obstacles", len(parsed.obstacles))
            set_(self, "n_agents", len(parsed.movers))
        height = _require_int("height", self.height, 1, MAX_SIDE)
        width = _require_int("width", self.width, 1, MAX_SIDE)
        cells = height * width
        if cells < 2:
            raise ValueError(f"height={height}, width={width}: the grid needs at least 2 cells (start and goal)")
        _require_int("n_agents", self.n_agents, 0, cells - 2, f" (a {height}x{width} grid also holds start and goal)")
        if self.generator not in GENERATORS:
            raise ValueError(f"generator={self.generator!r} is unknown: allowed {' or '.join(map(repr, GENERATORS))}")
        _require_int("room_size", self.room_size, 2, MAX_SIDE)
        if self.layout is None and self.generator == "rooms":
            if max(height, width) < 2 * self.room_size + 1:
                raise ValueError(f"room_size={self.room_size} leaves one room on a {height}x{width} grid: the rooms "
                                 f"generator needs a side of at least 2 * room_size + 1 = {2 * self.room_size + 1}")
            cells = room_cells(height, width, self.room_size)  # walls are not free cells; doors are
            free = cells + door_count(height, width, self.room_size)
            _require_int("n_agents", self.n_agents, 0, free - 2,
                         f" (a {height}x{width} rooms grid has {free} free cells, doors included, and also holds "
                         "start and goal)")
        else:
            free = cells
        if self.layout is None:
            most = min(int(MAX_OBSTACLE_FRACTION * cells), free - 2 - self.n_agents)
            _require_int(
                "n_obstacles", self.n_obstacles, 0, most,
                f": too many obstacles for a {height}x{width} grid with {self.n_agents} moving agents "
                f"(at most {int(MAX_OBSTACLE_FRACTION * 100)}% of the cells, leaving room for start, goal and agents)",
            )
            _require_int(
                "min_goal_distance", self.min_goal_distance, 1, height + width - 2,
                f" (Manhattan distance on a {height}x{width} grid)",
            )
        _require_int("max_steps", self.max_steps, 1, MAX_STEPS, " (the core counts steps in int32)")
        for name in ("reward_goal", "reward_collision", "reward_step"):
            set_(self, name, _require_float(name, getattr(self, name)))
        _require_bool("collision_ends_episode", self.collision_ends_episode)
        _require_bool("wall_is_obstacle", self.wall_is_obstacle)
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode={self.obs_mode!r} is unknown: allowed {' or '.join(map(repr, OBS_MODES))}")
        _require_int("view_size", self.view_size, 1, max_view_size(height, width),
                     f" (a wider window sees only cells outside a {height}x{width} grid, which read as obstacles)")
        if self.view_size % 2 == 0:
            raise ValueError(f"view_size={self.view_size} must be odd, so the window is centred on the agent")

    def replace(self, **changes: Any) -> GridNavConfig:
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.init}
        unknown = sorted(set(changes) - set(values))
        if unknown:
            raise ValueError(f"unknown config field(s) {', '.join(unknown)}: allowed {', '.join(values)}")
        values.update(changes)
        return GridNavConfig.from_dict(values)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain JSON/TOML values (without the derived `parsed_layout`)."""
        values = asdict(self)
        values.pop("parsed_layout")
        for name in ("generator", "room_size"):  # at their defaults they are left out, so that every random-map
            if values[name] == _ROOMS_DEFAULTS[name]:  # world keeps the identity (and hash) it had before them
                del values[name]
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> GridNavConfig:
        """Build from a mapping of field names; unknown keys are an error, not silently dropped."""
        names = [f.name for f in fields(cls) if f.init]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"unknown config field(s) {', '.join(unknown)}: allowed {', '.join(names)}")
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> GridNavConfig:
        """Load a world from TOML: field names at the top level or under `[world]`.

        `layout_file = "map.txt"` (relative to the TOML file) may stand in for an inline `layout`.
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"config file {path} does not exist") from None
        except (OSError, UnicodeDecodeError) as error:
            raise ValueError(f"config file {path} cannot be read: {error}") from None
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"config file {path} is not valid TOML: {error}") from None
        if "world" in data:
            if not isinstance(data["world"], dict):
                raise ValueError(f"config file {path}: [world] must be a table")
            extra = sorted(set(data) - {"world"})
            if extra:
                raise ValueError(f"config file {path}: keys {', '.join(extra)} outside [world]")
            data = data["world"]
        if "layout_file" in data:
            if "layout" in data:
                raise ValueError(f"config file {path}: give layout or layout_file, not both")
            layout_path = path.parent / str(data.pop("layout_file"))
            try:
                data["layout"] = layout_path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as error:
                raise ValueError(f"config file {path}: layout_file {layout_path} cannot be read: {error}") from None
        try:
            return cls.from_dict(data)
        except ValueError as error:
            raise ValueError(f"config file {path}: {error}") from None


_ROOMS_DEFAULTS = {"generator": "random", "room_size": 4}
"""The rooms fields' defaults (`GridNavConfig.to_dict` leaves them out)."""


def wall_lines(side: int, room_size: int) -> tuple[int, ...]:
    """The rows (or columns) that the rooms generator fills with wall: one after every `room_size` cells, with
    at least one cell of room after the last."""
    return tuple(range(room_size, side - 1, room_size + 1))


def room_cells(height: int, width: int, room_size: int) -> int:
    """Cells inside the rooms (not wall) of a rooms map, doors not counted."""
    return (height - len(wall_lines(height, room_size))) * (width - len(wall_lines(width, room_size)))


def door_count(height: int, width: int, room_size: int) -> int:
    """Doors of a rooms map: one in each stretch of wall between two neighbouring rooms."""
    rows, cols = wall_lines(height, room_size), wall_lines(width, room_size)
    return len(cols) * (len(rows) + 1) + len(rows) * (len(cols) + 1)


def max_view_size(height: int, width: int) -> int:
    """The widest useful egocentric window: 2 * max(height, width) - 1 sees every cell from any cell (or
    `SMALL_VIEW`, allowed everywhere)."""
    return max(2 * max(height, width) - 1, SMALL_VIEW)


def config_from_kwargs(config: GridNavConfig | Mapping[str, Any] | None, overrides: dict[str, Any]) -> GridNavConfig:
    """The config an env constructor was given: `config=` and/or field keyword arguments.

    `max_episode_steps` (Gymnasium's name) is accepted as `max_steps`. `config` may also be the mapping that a
    Gymnasium spec's JSON round trip (`EnvSpec.to_json`, as Minari stores it) makes of a `GridNavConfig`: its
    fields, with the derived `parsed_layout` ignored.
    """
    overrides = dict(overrides)
    if "max_episode_steps" in overrides:
        overrides["max_steps"] = overrides.pop("max_episode_steps")
    if config is None:
        return GridNavConfig.from_dict(overrides)
    if isinstance(config, Mapping):
        fields_ = {name: value for name, value in config.items() if name != "parsed_layout"}
        return GridNavConfig.from_dict({**fields_, **overrides})
    if not isinstance(config, GridNavConfig):
        raise ValueError(f"config={config!r} must be a GridNavConfig or a mapping of its fields")
    return config.replace(**overrides) if overrides else config
