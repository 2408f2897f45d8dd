"""What an algorithm declares next to its code (`ENTRY = Algorithm(...)`, collected by `rilnav.agents.registry`),
what its train function receives (`TrainRequest`), and the methods its config offers the registry
(`LearnerConfig`): behaviour that varies by algorithm lives on its config, not in the entry."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

from rilnav.demos import Demonstrations
from rilnav.memory import Need
from rilnav.worlds import World

if TYPE_CHECKING:
    import torch

BUDGETS = ("episodes", "iterations")
DEMONSTRATION_ARGUMENTS = ("demos", "num_demos")
ONLINE_ARGUMENTS = ("on_step", "run", "tensorboard", "checkpoint_every", "no_checkpoint_replay", "resume")
"""Checkpointing and resuming a training run, and its live scalars: online learners only (the API's `on_step`
and `run`; the CLI's flags)."""
SWEEP_AXES = ("episodes", "iterations", "demos")
DEFAULT_NUM_DEMOS = 2000
"""Demonstrations collected from the world's expert when a learner that takes them is given none."""


class Role(enum.Enum):
    """What an algorithm is in the paper's experiments, so that experiments ask the registry for "the RL
    baseline" instead of naming it."""

    RL = "the paper's RL module (its RL baseline)"
    IL = "the paper's IL module (its IL baseline)"
    RIL = "the paper's system, the subject of every comparison"
    INTEGRATION = "another integration of RIL's RL and IL parts (studied beside RIL's gate)"


class LearnerConfig:
    """The methods every algorithm's config dataclass offers the registry; an algorithm overrides those that
    differ (a DQN learner's budgets, a learner's memory needs)."""

    def with_budgets(self, episodes: int | None, iterations: int | None) -> Any:
        """This config with these budgets applied (None: unchanged); only the entry's `budgets` are ever given."""
        return self

    def unchecked(self) -> Any:
        """This config with its learning checks off (`--no-learning-check`; the sweeps always): as it is for an
        algorithm that has none."""
        if "check_learning" not in {f.name for f in fields(self)}:
            return self
        return replace(self, check_learning=False)

    @classmethod
    def has_learning_check(cls) -> bool:
        """Whether `unchecked` turns anything off (a `check_learning` field, or an `unchecked` of its own)."""
        return "check_learning" in {f.name for f in fields(cls)} or cls.unchecked is not LearnerConfig.unchecked

    @classmethod
    def matched(cls, ril: Any) -> Any:
        """The config in a comparison whose RIL config is `ril`: the same DQN and BC settings and budgets, so
        every learner of `compare`, the sweeps and the suite gets the same budget."""
        return cls()

    def needs(self, world: World, transitions: int) -> list[Need] | None:
        """The memory a training run holds at its peak (`rilnav.memory.Need`s), given the demonstrations'
        transitions; None: not estimated."""
        return None

    def check_world(self, world: World) -> None:
        """Raise `ValueError` for a world the algorithm cannot learn in (default: it learns in any)."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Any:
        """Inverse of `to_dict` (raises `ValueError`/`TypeError` on unknown or bad fields)."""
        return cls(**data)


@dataclass(frozen=True)
class TrainRequest:
    """Everything a train function gets, checked against its registry entry by `rilnav.train`."""

    world: World
    algo_config: Any
    """The algorithm's config, with the given budgets already applied."""
    seed: int
    device: torch.device
    iterations: int | None = None
    demos: Demonstrations | None = None
    """The demonstrations (given, or collected from the world's expert), for algorithms that take them."""
    callback: Callable | None = None
    """Called with the training log as it goes (returning False stops); online learners."""
    on_step: Callable | None = None
    run: Any = None
    on_phase: Callable[[str], None] | None = None
    parts: dict[str, Any] = field(default_factory=dict)
    """Policies of the algorithms in the entry's `reuses`, trained in the same run, to start from."""
    snapshots: Any = None
    """A `Snapshots` the run fills with its network at each budget on the way (a learning curve from one run; the
    DQN family)."""


@dataclass(frozen=True, kw_only=True)
class Algorithm:
    """One registry entry: plain data, declared by the algorithm's module as `ENTRY`."""

    name: str
    label: str
    """How tables and figures name it."""
    summary: str
    """One line for `--help`, the README's table and the docs."""
    config_type: type
    """The `algo_config` dataclass (a `LearnerConfig`)."""
    train: Callable[[TrainRequest], Any]
    """train(request) -> the trained policy."""
    train_group: Callable[[list[TrainRequest]], list[Any]] | None = None
    """train_group(requests) -> their policies: the requests' seeds (one world, one config) trained together, each
    as it would be alone (docs/algorithms.md, "Seeds trained together"); None: one after the other."""
    policy_type: type
    """Has `algo == name`, and `from_run(meta, world, tensors, metrics, where, device)` to load a run."""
    budgets: tuple[str, ...] = ()
    """Which of `episodes` and `iterations` apply."""
    demonstrations: bool = False
    """Learns from demonstrations (`demos` or `num_demos`; default: `DEFAULT_NUM_DEMOS` from the world's expert)."""
    labels: bool = False
    """Asks the world's expert to label the states it visits (DAgger; RIL's DAgger rounds), so it needs an expert
    even where the demonstrations come from a file."""
    online: bool = False
    """Trains from interaction with a DQN run: progress callback, checkpoints and resume; its config's
    `run_dqn` is the `DQNConfig` that run trains with (what a training checkpoint holds)."""
    options: tuple[str, ...] = ()
    """Algorithm-specific options of `rilnav train` (fields of its config), e.g. RIL's `variant`."""
    any_world: bool = True
    """Learns in any world (so `compare` and the suite run it); False: its config's `check_world` says where."""
    reuses: tuple[str, ...] = ()
    """Algorithms whose policies, trained in the same comparison, this one starts from (RIL: its RL and IL
    parts), so that its extra cost is its own work; each must come earlier in the registry."""
    sweep_axes: tuple[str, ...] = ()
    """The sweep axes it can be run on: "episodes" and "iterations" where those budgets apply, "demos" where it
    learns from demonstrations."""
    role: Role | None = None
    """Its part in the paper's experiments, if any."""
    by_default: bool = True
    """Trained by `compare`, the sweeps and the suite when no learners are named; False: only when named
    (`--algos`), as an integration still being judged is (docs/algorithms.md)."""

    def __post_init__(self) -> None:
        for name, allowed in (("budgets", BUDGETS), ("sweep_axes", SWEEP_AXES)):
            unknown = sorted(set(getattr(self, name)) - set(allowed))
            if unknown:
                raise ValueError(f"algorithm {self.name!r}: {name} {unknown} unknown: allowed {', '.join(allowed)}")
        if not issubclass(self.config_type, LearnerConfig):
            raise ValueError(f"algorithm {self.name!r}: config_type {self.config_type.__name__} must subclass "
                             "rilnav.agents.base.entry.LearnerConfig")
        if getattr(self.policy_type, "algo", None) != self.name:
            raise ValueError(f"algorithm {self.name!r}: policy_type {self.policy_type.__name__}.algo must be "
                             f"{self.name!r}")
