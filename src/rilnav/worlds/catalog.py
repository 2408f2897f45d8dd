"""Named worlds: the suite's worlds shipped as TOML files with the package (`rilnav worlds` lists them), or any
world file a user writes in the same format.

A world file holds a one-line `description`, its expert's measured success (`expert_success`, on 1,000 test maps,
`benchmarks/suite_experts.py`), and one of:
- `[world]`: GridNav config fields (docs/environment.md), with `demonstrator` ("expert", "blind" or "noisy") and
  `demo_noise` beside them;
- `env = "ID"`: a registered Gymnasium env (MiniGrid's Dynamic-Obstacles), with an optional `[env_kwargs]` table
  passed to `gymnasium.make` (e.g. MiniGrid's `max_steps`);
- `train = "NAME"` and `test = "NAME"`: learners are trained in one named world and tested in another
  (generalisation, e.g. `transfer`).

With `[world]` or `env`, `demonstrations = "FILE"` (a path relative to the world file) makes a demonstrations
file the world's demonstrator: every learner's demonstrations come from it, and only DAgger's labels and RIL's
DAgger rounds still ask the world's expert.

Optional, with any of them:
- `[algorithm]`: the learners' hyper-parameters in this world, by section (`[algorithm.dqn]`, `[algorithm.ril]`:
  docs/cli.md, "Hyper-parameters"; checked against the learners' configs by `rilnav.agents.base.overrides`);
- `reference_env = "ID"` beside `env`: another env of the same rules (MiniGrid's own, where `env` is rilnav's
  native Dynamic-Obstacles), on which the suite also evaluates every learner once, as the record that the two
  agree;
- `[budget]`: the suite's training budget in this world (`WorldBudget`): `env_steps` for every DQN of the
  online learners, in place of the suite's episodes and update cap, and `demonstrations` for the learners that
  take them. A transfer world without its own takes its training world's.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from rilnav import worlds
from rilnav.env.config import GridNavConfig
from rilnav.seeds import DATASET_STRIDE
from rilnav.worlds.base import DEMONSTRATOR_FIELDS, DemonstrationsFile, World, WorldError

_KEYS = {"description", "expert_success", "order", "world", "env", "env_kwargs", "train", "test", "demonstrations",
         "algorithm", "reference_env", "budget"}


@dataclass(frozen=True)
class WorldBudget:
    """A world's own training budget in the suite (its file's `[budget]`); None: the suite's."""

    env_steps: int | None = None
    """Env transitions of every DQN (RL's, and each hybrid's): the same experience for every online learner,
    whatever its replay ratio or episode length."""
    demonstrations: int | None = None
    """Demonstrations for IL and the hybrids that take them."""

    def __bool__(self) -> bool:
        return self.env_steps is not None or self.demonstrations is not None

    def to_dict(self) -> dict[str, int]:
        return {key: value for key, value in asdict(self).items() if value is not None}

    @classmethod
    def parse(cls, table: Any, label: str) -> WorldBudget:
        """A `[budget]` table; a wrong key or value is a `WorldError` naming it."""
        if not isinstance(table, dict):
            raise WorldError(f"{label}: [budget] must be a table, e.g. [budget] env_steps = 50000")
        allowed = [item.name for item in fields(cls)]
        for key, value in table.items():
            if key not in allowed:
                raise WorldError(f"{label}: [budget] {key} is unknown: allowed {', '.join(allowed)}")
            high = DATASET_STRIDE if key == "demonstrations" else None
            if isinstance(value, bool) or not isinstance(value, int) or value < 1 or (high and value > high):
                allowed = f"in 1..{high}" if high else ">= 1"
                raise WorldError(f"{label}: [budget] {key}={value!r} must be an integer {allowed}")
        return cls(**table)


@dataclass(frozen=True)
class NamedWorld:
    """A world of the suite: learners train in `world` and are tested in `test_world` (the same one, but for a
    transfer world)."""

    name: str
    description: str
    world: World
    test_world: World
    expert_success: float | None = None
    """The expert's success on 1,000 test maps of `test_world`, as measured when the file was written."""
    algorithm: dict[str, dict[str, Any]] = field(default_factory=dict)
    """The learners' hyper-parameters in this world (`[algorithm]`, by section), as written."""
    reference: World | None = None
    """Another env of the same rules (`reference_env`, e.g. MiniGrid's own), where the suite also evaluates."""
    budget: WorldBudget = field(default_factory=WorldBudget)
    """Its own training budget in the suite (`[budget]`); empty: the suite's."""

    @property
    def is_transfer(self) -> bool:
        return self.test_world != self.world

    def identity(self) -> dict[str, Any]:
        """What results in this world depend on: the two worlds' descriptions (a demonstrations file by its
        contents' hash, not its path, so that a database resumes wherever the file lies)."""
        def described(world: World) -> dict[str, Any]:
            return {key: value for key, value in world.to_dict().items() if key != "demonstrations"}

        identity = {"name": self.name, "train": described(self.world), "test": described(self.test_world)}
        if self.algorithm:
            identity["algorithm"] = self.algorithm
        if self.budget:
            identity["budget"] = self.budget.to_dict()
        return identity


def _named_folder():
    return resources.files("rilnav.worlds") / "named"


def names() -> tuple[str, ...]:
    """The shipped worlds in the suite's order (each file's `order`, then its name)."""
    files = [entry for entry in _named_folder().iterdir() if entry.name.endswith(".toml")]
    ranked = sorted((_read(entry, entry.name).get("order", 99), entry.name.removesuffix(".toml")) for entry in files)
    return tuple(name for _, name in ranked)


def get(name: str) -> NamedWorld:
    """A shipped world by name, or a world file by path; a `WorldError` naming the choices otherwise."""
    if not isinstance(name, str) or not name:
        raise WorldError(f"world name must be a non-empty string, got {name!r}")
    if "/" not in name and not name.endswith(".toml") and (_named_folder() / f"{name}.toml").is_file():
        return _shipped(name, (name,))
    path = Path(name)
    if path.suffix == ".toml" and path.is_file():
        return _parse(path.stem, _read(path, f"world file {path}"), (path.stem,), path.parent)
    raise WorldError(f"world {name!r} is unknown: allowed {', '.join(names())}, or a world file (.toml)")


def _read(entry, label: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(entry.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as error:
        raise WorldError(f"{label} cannot be read: {error}") from None
    except tomllib.TOMLDecodeError as error:
        raise WorldError(f"{label} is not valid TOML: {error}") from None
    return data


def _parse(name: str, data: dict[str, Any], resolving: tuple[str, ...], folder: Any = None) -> NamedWorld:
    label = f"world {name}"
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise WorldError(f"{label}: unknown key(s) {', '.join(unknown)}: allowed {', '.join(sorted(_KEYS))}")
    description = data.get("description")
    if not isinstance(description, str) or not description.strip():
        raise WorldError(f"{label}: description must be a non-empty string")
    expert = data.get("expert_success")
    if expert is not None and (isinstance(expert, bool) or not isinstance(expert, (int, float))
                               or not 0 <= expert <= 1):
        raise WorldError(f"{label}: expert_success={expert!r} must be a number between 0 and 1")
    kinds = [key for key in ("world", "env", "train") if key in data]
    if len(kinds) != 1 or ("test" in data) != ("train" in data):
        raise WorldError(f"{label}: give exactly one of [world], env = \"ID\", or train = \"NAME\" with "
                         "test = \"NAME\"")
    if "env_kwargs" in data and "env" not in data:
        raise WorldError(f"{label}: env_kwargs belongs beside env = \"ID\"")
    if "train" in data and "demonstrations" in data:
        raise WorldError(f"{label}: demonstrations = FILE belongs in the world that train = names")
    if "reference_env" in data and "env" not in data:
        raise WorldError(f"{label}: reference_env belongs beside env = \"ID\"")
    algorithm = data.get("algorithm", {})
    if not isinstance(algorithm, dict) or not all(isinstance(table, dict) for table in algorithm.values()):
        raise WorldError(f"{label}: [algorithm] must hold tables by section, e.g. [algorithm.dqn] gamma = 0.99")
    budget = WorldBudget.parse(data.get("budget", {}), label)
    if "train" in data:
        parts = []
        for key in ("train", "test"):
            other = data[key]
            if not isinstance(other, str) or other in resolving:
                raise WorldError(f"{label}: {key}={other!r} must name another world")
            parts.append(_shipped(other, (*resolving, other)))
        if any(part.is_transfer for part in parts):
            raise WorldError(f"{label}: train and test must name worlds that are not transfer worlds themselves")
        return NamedWorld(name, description, parts[0].world, parts[1].world, expert, algorithm,
                          budget=budget or parts[0].budget)
    world = _env_world(label, data["env"], data.get("env_kwargs", {})) if "env" in data else \
        _grid_world(label, data["world"])
    if "demonstrations" in data:
        world = _with_file(label, world, data["demonstrations"], _named_folder() if folder is None else folder)
    reference = _env_world(label, data["reference_env"], data.get("env_kwargs", {})) if "reference_env" in data \
        else None
    return NamedWorld(name, description, world, world, expert, algorithm, reference, budget)


def _with_file(label: str, world: World, path: Any, folder: Any) -> World:
    """`world` with its demonstrations from the file `path` (relative to `folder`, the world file's)."""
    if not isinstance(path, str) or not path:
        raise WorldError(f"{label}: demonstrations={path!r} must be the path of a demonstrations file")
    if getattr(world, "demonstrator", "expert") != "expert":
        raise WorldError(f"{label}: give demonstrator = {world.demonstrator!r} or demonstrations = FILE, not both")
    try:
        return world.with_demonstrations(DemonstrationsFile.of(Path(str(folder)) / Path(path).expanduser()))
    except WorldError as error:
        raise WorldError(f"{label}: {error}") from None


def _shipped(name: str, resolving: tuple[str, ...]) -> NamedWorld:
    """A shipped world named inside another world's file (`resolving`: the chain of names, against cycles)."""
    entry = _named_folder() / f"{name}.toml"
    if not entry.is_file():
        raise WorldError(f"world {resolving[0]}: {name!r} is not a shipped world: allowed {', '.join(names())}")
    return _parse(name, _read(entry, f"world {name}"), resolving)


def _env_world(label: str, env_id: Any, kwargs: Any) -> World:
    if not isinstance(env_id, str):
        raise WorldError(f"{label}: env={env_id!r} must be a Gymnasium env id")
    if not isinstance(kwargs, dict):
        raise WorldError(f"{label}: env_kwargs must be a table of {env_id}'s keyword arguments")
    try:
        return worlds.make(env_id, **kwargs)  # the world makes one env: a wrong argument or value is refused here
    except WorldError as error:
        raise WorldError(f"{label}: {error}") from None
    except (TypeError, ValueError, AssertionError) as error:
        raise WorldError(f"{label}: env_kwargs {kwargs} rejected by {env_id}: {error}") from None


def _grid_world(label: str, table: Any) -> World:
    if not isinstance(table, dict):
        raise WorldError(f"{label}: [world] must be a table of GridNav fields")
    fields = dict(table)
    demonstrator = {key: fields.pop(key) for key in DEMONSTRATOR_FIELDS if key in fields}
    try:
        return worlds.GridNavWorld(GridNavConfig.from_dict(fields), **demonstrator)
    except ValueError as error:
        raise WorldError(f"{label}: {error}") from None
