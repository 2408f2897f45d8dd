"""The algorithm registry: each algorithm declares once its name, config type, train function, policy class,
and which budgets and arguments apply to it. The API (`rilnav.train`), the CLI, checkpoints, `compare`, the
sweeps and the reports read this table; none keeps a list of algorithm names of its own.

Adding an algorithm is one module (its config dataclass, `train_<name>(request) -> policy`, a policy class
with `algo`, `act`, `save` and `from_run`) plus one `register(Algorithm(...))` line here
(docs/architecture.md shows a worked example)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rilnav.worlds import World

if TYPE_CHECKING:
    import torch

    from rilnav.demos import Demonstrations

BUDGETS = ("episodes", "iterations")
DEMONSTRATION_ARGUMENTS = ("demos", "num_demos")
ONLINE_ARGUMENTS = ("on_step", "run", "tensorboard", "checkpoint_every", "no_checkpoint_replay", "resume")
"""Checkpointing and resuming a training run, and its live scalars: online learners only (the API's `on_step`
and `run`; the CLI's flags)."""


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


@dataclass(frozen=True)
class Algorithm:
    """One registry entry."""

    name: str
    label: str
    """How tables and figures name it."""
    summary: str
    """One line for `--help` and the docs."""
    config_type: type
    """The `algo_config` dataclass; `with_budgets(config, episodes, iterations)` applies the budgets."""
    train: Callable[[TrainRequest], Any]
    policy_type: type
    """Has `algo == name`, and `from_run(meta, world, tensors, metrics, where, device)` to load a run."""
    budgets: tuple[str, ...]
    """Which of `episodes` and `iterations` apply."""
    with_budgets: Callable[[Any, int | None, int | None], Any]
    """(config, episodes, iterations) -> the config with these budgets (None: unchanged)."""
    demonstrations: bool = False
    """Learns from demonstrations (`demos` or `num_demos`; default: 2,000 collected from the world's expert)."""
    labels: bool = False
    """Asks the world's expert to label the states it visits (DAgger; RIL's DAgger rounds), so it needs an expert
    even where the demonstrations come from a file."""
    online: bool = False
    """Trains from interaction with a DQN run: progress callback, checkpoints and resume."""
    options: tuple[str, ...] = ()
    """Algorithm-specific options of `rilnav train` (fields of its config), e.g. RIL's `variant`."""
    check_world: Callable[[World], None] | None = None
    """Raises `ValueError` for a world the algorithm cannot learn in; None: it learns in any world (and
    `compare` runs it)."""
    reuses: tuple[str, ...] = ()
    """Algorithms whose policies, trained in the same comparison, this one starts from (RIL: its RL and IL
    parts), so that its extra cost is its own work."""
    memory: Callable[[World, Any, int], list] | None = None
    """(world, config with budgets, demonstration transitions) -> the `rilnav.memory.Need`s of a training run,
    checked before it starts (`rilnav.agents.limits`); None: not estimated."""
    matched: Callable[[Any], Any] | None = None
    """(RIL's config in a comparison) -> this algorithm's config with the same DQN and BC settings and budgets, so
    every learner of `compare` and the sweeps gets the same budget; None: its default config."""
    unchecked: Callable[[Any], Any] | None = None
    """config -> the config with its learning checks off (`--no-learning-check`); None: its `check_learning`
    field set to False, if it has one."""
    dqn_of: Callable[[Any], Any] | None = None
    """Online learners: config -> the `DQNConfig` its DQN run trains with (what a training checkpoint holds)."""
    sweep_axes: tuple[str, ...] = ()
    """The sweep axes it can be run on (`experiments.sweep.AXES`): "episodes" and "iterations" where those budgets
    apply, "demos" where it learns from demonstrations."""


ALGORITHMS: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    if algorithm.name in ALGORITHMS:
        raise ValueError(f"algorithm {algorithm.name!r} is already registered")
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


def get(name: str) -> Algorithm:
    """The entry of `name`, or a `ValueError` listing the registered names."""
    _register_builtins()
    if name not in ALGORITHMS:
        raise ValueError(f"algo={name!r} is unknown: allowed {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def names() -> tuple[str, ...]:
    _register_builtins()
    return tuple(ALGORITHMS)


def learners() -> tuple[str, ...]:
    """The algorithms that learn in any world (what `compare` and the sweeps run by default)."""
    return tuple(name for name in names() if ALGORITHMS[name].check_world is None)


def online_algorithms() -> tuple[str, ...]:
    return tuple(name for name in names() if ALGORITHMS[name].online)


def demonstration_algorithms() -> tuple[str, ...]:
    return tuple(name for name in names() if ALGORITHMS[name].demonstrations)


def _others(names_: tuple[str, ...]) -> str:
    return " and ".join(names_) if len(names_) <= 2 else ", ".join(names_[:-1]) + " and " + names_[-1]


def check_applicable(algo: str, given: dict[str, bool], spell: Callable[[str], str] = str) -> None:
    """Refuse an argument that does not apply to `algo` (`given`: argument name -> whether it was given).
    `spell` writes a name as the caller's user knows it (the API's `num_demos`, the CLI's `--num-demos`)."""
    entry = get(algo)
    for name, was_given in given.items():
        if not was_given:
            continue
        if name in BUDGETS and name not in entry.budgets:
            use = " or ".join(spell(b) for b in entry.budgets) or "no budget"
            raise ValueError(f"{spell(name)} does not apply to {algo} (it takes {use})")
        if name in DEMONSTRATION_ARGUMENTS and not entry.demonstrations:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(demonstration_algorithms())})")
        if name in ONLINE_ARGUMENTS and not entry.online:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(online_algorithms())})")
        option_owners = tuple(n for n in names() if name in ALGORITHMS[n].options)
        if option_owners and name not in entry.options:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(option_owners)})")


_BUILTINS_DONE = False


def _register_builtins() -> None:
    """The built-in algorithms (imported on first use: each module brings in torch)."""
    global _BUILTINS_DONE
    if _BUILTINS_DONE:
        return
    _BUILTINS_DONE = True
    from dataclasses import replace

    from rilnav.agents import arbitration, dagger, dqfd, il, jsrl, limits, qtable, ril, rl, sqil
    from rilnav.agents.policies import BCPolicy, DQNPolicy, RILPolicy, TablePolicy

    def check_off(config: Any) -> Any:
        return replace(config, check_learning=False)

    def same(config: Any) -> Any:
        return config

    register(Algorithm("rl", "RL (DQN)", "DQN (paper Alg. 1): Double-DQN from interaction", rl.DQNConfig, rl.train_rl,
                       DQNPolicy, ("episodes", "iterations"), rl.with_budget, online=True,
                       memory=limits.dqn_needs, matched=lambda config: config.dqn, unchecked=check_off, dqn_of=same,
                       sweep_axes=("episodes", "iterations")))
    register(Algorithm("il", "IL (BC)", "behaviour cloning (paper Alg. 2) from demonstrations", il.BCConfig, il.train_il,
                       BCPolicy, ("iterations",), il.with_budget, demonstrations=True,
                       memory=limits.bc_needs, matched=lambda config: config.bc, unchecked=check_off,
                       sweep_axes=("episodes", "demos")))
    register(Algorithm("ril", "RIL", "RIL (paper Alg. 4): DQN + BC + the learned gate", ril.RILConfig, ril.train_ril_request,
                       RILPolicy, ("episodes", "iterations"), ril.with_budget, demonstrations=True, online=True,
                       labels=True, options=("variant",), reuses=("rl", "il"), memory=limits.ril_needs, matched=same,
                       unchecked=ril.unchecked, dqn_of=lambda config: config.dqn,
                       sweep_axes=("episodes", "iterations", "demos")))
    register(Algorithm("qtable", "Q-table", "tabular Q-learning on a fixed map without movers (a reference)",
                       qtable.QTableConfig, qtable.train_table, TablePolicy, ("episodes",), qtable.with_budget,
                       check_world=qtable.check_world, memory=limits.qtable_needs))
    register(Algorithm("dqfd", "DQfD", "DQfD (Hester et al. 2018): DQN with demonstrations kept in replay, "
                       "n-step and large-margin losses, pre-training", dqfd.DQfDConfig, dqfd.train_dqfd,
                       dqfd.DQfDPolicy, ("episodes", "iterations"), rl.with_dqn_budget, demonstrations=True,
                       online=True, memory=dqfd.memory, matched=dqfd.matched, unchecked=rl.without_dqn_check,
                       dqn_of=lambda config: config.run_dqn, sweep_axes=("episodes", "iterations", "demos")))
    register(Algorithm("jsrl", "JSRL", "JSRL (Uchendu et al. 2022): a BC guide plays the first h steps, h falling "
                       "by a curriculum", jsrl.JSRLConfig, jsrl.train_jsrl, jsrl.JSRLPolicy, ("episodes", "iterations"),
                       rl.with_dqn_budget, demonstrations=True, online=True, reuses=("il",), memory=jsrl.memory,
                       matched=jsrl.matched, unchecked=jsrl.unchecked, dqn_of=lambda config: config.dqn,
                       sweep_axes=("episodes", "iterations", "demos")))
    register(Algorithm("sqil", "SQIL", "SQIL (Reddy et al. 2020): DQN with reward 1 on demonstrations, 0 on its own "
                       "transitions", sqil.SQILConfig, sqil.train_sqil, sqil.SQILPolicy, ("episodes", "iterations"),
                       rl.with_dqn_budget, demonstrations=True, online=True, memory=sqil.memory, matched=sqil.matched,
                       unchecked=rl.without_dqn_check, dqn_of=lambda config: config.dqn,
                       sweep_axes=("episodes", "iterations", "demos")))
    register(Algorithm("dagger", "DAgger", "DAgger (Ross et al. 2011): BC plus expert labels of the states it visits, "
                       "as many as RIL's IL part gets", dagger.DAggerConfig, dagger.train_dagger, dagger.DAggerPolicy,
                       (), dagger.with_budget, demonstrations=True, labels=True, reuses=("il", "ril"),
                       memory=dagger.memory,
                       matched=dagger.matched, unchecked=dagger.unchecked, sweep_axes=("episodes", "demos")))
    register(Algorithm("threshold", "Q-threshold", "Q-threshold (after Nair et al. 2018's Q-filter, and IBRL): RIL's "
                       "RL action where its Q-advantage over IL's exceeds a threshold fitted on validation maps",
                       arbitration.ThresholdConfig, arbitration.train_threshold, arbitration.ThresholdPolicy,
                       ("episodes", "iterations"), arbitration.with_budget, demonstrations=True, reuses=("ril",),
                       memory=arbitration.memory, matched=arbitration.matched, unchecked=arbitration.unchecked,
                       sweep_axes=("episodes", "iterations", "demos")))
