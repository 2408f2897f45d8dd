"""The paper's sweeps (Section 4): RIL, RL and IL over training episodes, RIL and RL over gradient updates, RIL
and IL over expert demonstrations, each point over several seeds on the same fixed test maps.

How cells are trained (the report quotes `method`):
- RL over episodes or updates is a learning curve: one DQN run per seed to the largest budget, its network
  copied at each budget on the way (`rl.Snapshots`). No schedule depends on the total budget, so each copy is
  bit-identical to a run trained from scratch with that budget (tests/test_sweep.py proves it).
- IL over demonstrations trains once per x on the first x demonstrations of one collection per seed (the same
  episodes a collection of x would give). In the episodes sweep IL's x is expert episodes: every algorithm
  gets x episodes of experience (RL its own interaction, IL the expert's, RIL both).
- RIL at x starts from the RL and IL of that cell (the paper variant), then fine-tunes on validation maps and
  fits its gate with the smaller budgets of `sweep_ril_config`.
- Any other registered learner whose entry lists the axis in `sweep_axes` (`SweepConfig.algos`: DQfD, JSRL, SQIL,
  DAgger) is trained from scratch per cell with `rilnav.agents.api.train`, its config matched to RIL's (the same
  DQN and BC, its config's `matched`) with the learning checks off (its config's `unchecked`), the cell's budget
  (`_budget`) and demonstrations (`_demos_at`), and the parts it reuses from the same cell (JSRL's guide: the
  cell's IL; DAgger: the cell's IL, and RIL's label counts where RIL is in the sweep).
A task is one (sweep, seed) with the cells still missing; it returns rows, and only the coordinator writes them.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch

from rilnav._version import __version__
from rilnav.agents import registry
from rilnav.agents.api import train
from rilnav.agents.base import needs
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.dqn.dqn import Member, Snapshots, dqn_metrics, train_dqn, train_dqn_group
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.registry import IL, RIL, RL
from rilnav.agents.ril.ril import RILConfig, train_ril_policy
from rilnav.checks import require_bools, require_ints
from rilnav.evaluate import evaluate, run_episodes
from rilnav.experiments.backends import backend_session, check_backend, cores, run_tasks, seed_groups
from rilnav.experiments.crowding import weight_by_crowding
from rilnav.experiments.store import REFERENCE, GateWeight, ResultsStore
from rilnav.expert.collect import collect
from rilnav.memory import require_memory
from rilnav.policy import RandomPolicy
from rilnav.seeds import DATASET_STRIDE, MAX_DATASET_SEED, RANGE_SIZE, test_seeds
from rilnav.worlds import World


@dataclass(frozen=True)
class Axis:
    """A sweep's x axis and the algorithms it compares."""

    algos: tuple[str, ...]
    points: tuple[int, int, int]
    """start, stop, step (inclusive) of the paper's axis."""
    quick_points: tuple[int, int, int]
    label: str


AXES = {
    "episodes": Axis((RL, IL, RIL), (100, 1000, 100), (100, 300, 100), "training episodes"),
    "iterations": Axis((RL, RIL), (1000, 10000, 1000), (1000, 3000, 1000), "gradient updates"),
    "demos": Axis((IL, RIL), (500, 5000, 500), (500, 1500, 500), "expert demonstrations"),
}
SWEEPS = tuple(AXES)
_LONGEST_FIRST = ("demos", "episodes", "iterations")
"""The sweeps' tasks by measured duration (docs/BENCHMARKS.md), for scheduling."""


def points(start: int, stop: int, step: int) -> tuple[int, ...]:
    """start, start + step, ..., stop (inclusive)."""
    if min(start, stop, step) < 1 or stop < start:
        raise ValueError(f"range {start}:{stop}:{step} is not valid: need 1 <= start <= stop and step >= 1")
    return tuple(range(start, stop + 1, step))


def parse_range(text: str) -> tuple[int, ...]:
    """"START:STOP:STEP" (or "START:STOP" with step 1, or one number) as the points of an axis."""
    try:
        numbers = [int(part) for part in text.split(":")]
    except ValueError:
        numbers = []
    if not 1 <= len(numbers) <= 3:
        raise ValueError(f"--range {text!r} is not valid: give START:STOP:STEP, e.g. 100:1000:100")
    if len(numbers) == 1:
        numbers *= 2
    return points(*numbers[:2], numbers[2] if len(numbers) == 3 else 1)


def sweep_ril_config(quick: bool = False):
    """RIL's budgets in the sweeps: smaller validation-map work than `rilnav compare`'s (50 fine-tuning episodes,
    one DAgger round of 500 maps, a gate fitted on 500 maps in 3 counterfactual rounds of 1,000 states x 4 rollouts)
    so 150 RIL cells fit the time target. The learning
    check is off (`unchecked`)."""
    if quick:
        return RILConfig(fine_tune_episodes=30, dagger_rounds=1, dagger_maps=200,
                         gate=GateConfig(generations=3, population=8, elites=2, train_maps=200, selection_maps=300,
                                         rounds=2, states=300, rollouts=4))
    return RILConfig(fine_tune_episodes=50, dagger_rounds=1, dagger_maps=500,
                     gate=GateConfig(generations=4, population=8, elites=2, train_maps=500, selection_maps=500,
                                     rounds=3, states=1000, rollouts=4))


@dataclass(frozen=True)
class SweepConfig:
    """One sweep's axis, seeds and budgets; invalid values raise `ValueError` naming the field."""

    sweep: str
    xs: tuple[int, ...] = ()
    """The x values; empty: the paper's axis (or the quick one)."""
    seeds: int = 5
    """Training seeds per point."""
    test_maps: int = 500
    """Fixed test maps shared by every cell and the references."""
    quick: bool = False
    """Small budgets: the quick axis and RIL's quick validation budgets."""
    episodes: int = 1000
    """RL's training episodes where the axis is not episodes (RIL's RL part in the demos sweep)."""
    num_demos: int = 2000
    """Expert demonstrations where the axis is not demonstrations (RIL's IL part in the iterations sweep)."""
    ril: Any = None
    """A `RILConfig` (paper variant); None: `sweep_ril_config(quick)`."""
    algos: tuple[str, ...] = ()
    """The algorithms to run (`--algos`), each one whose registry entry lists this sweep in `sweep_axes`; kept in
    registry order (rl, il, ril first). Empty: the axis's paper algorithms (`AXES`)."""

    def __post_init__(self) -> None:
        if self.sweep not in AXES:
            raise ValueError(f"sweep={self.sweep!r} is unknown: allowed {', '.join(SWEEPS)}")
        require_ints(self, ("episodes",))
        require_ints(self, ("seeds",), high=MAX_DATASET_SEED + 1)  # dataset seeds 0 .. seeds - 1
        require_ints(self, ("test_maps",), high=RANGE_SIZE)
        require_ints(self, ("num_demos",), low=2, high=DATASET_STRIDE)  # one dataset's training maps
        require_bools(self, ("quick",))
        xs = tuple(self.xs) or points(*(AXES[self.sweep].quick_points if self.quick else AXES[self.sweep].points))
        if any(isinstance(x, bool) or not isinstance(x, int) or x < 1 for x in xs) or list(xs) != sorted(set(xs)):
            raise ValueError(f"xs={xs!r} must be distinct increasing integers >= 1")
        if self.sweep == "demos" and xs[0] < 2:
            raise ValueError("the demos sweep needs at least 2 demonstrations per point (one is held out)")
        if self.sweep in ("episodes", "demos") and xs[-1] > DATASET_STRIDE:  # x demonstrations per point
            raise ValueError(f"xs up to {xs[-1]} is too large for the {self.sweep} sweep: IL's demonstrations come "
                             f"from one dataset's {DATASET_STRIDE} training maps")
        object.__setattr__(self, "xs", xs)
        # a learning curve's small budgets at chance are measurements, not failures: no learning checks
        ril = (self.ril if self.ril is not None else sweep_ril_config(self.quick)).unchecked()
        if ril.variant != "paper":
            raise ValueError(f"the sweeps run RIL's paper variant (its RL part is the cell's RL), not {ril.variant!r}")
        vars(self).update(ril=ril)  # (a frozen dataclass normalising its own field)
        object.__setattr__(self, "algos", sweep_algorithms(self.sweep, self.algos))

    @classmethod
    def for_quick(cls, sweep: str, **overrides: Any) -> SweepConfig:
        """`--quick`: 2 seeds, 3 points per axis, 200 test maps, RL 300 episodes, IL 500 demonstrations."""
        return cls(**{"sweep": sweep, "seeds": 2, "test_maps": 200, "quick": True, "episodes": 300,
                      "num_demos": 500, **overrides})

    @property
    def trained(self) -> tuple[str, ...]:
        """The algorithms of this sweep's cells, in the order a cell set runs them: `algos`, or the paper's."""
        return self.algos or AXES[self.sweep].algos

    @property
    def added(self) -> tuple[str, ...]:
        """The trained algorithms other than rl, il and ril (trained from scratch per cell, `_learner_at`)."""
        return tuple(name for name in self.trained if name not in _PAPER)

    def identity(self, world: World) -> dict:
        """What the results depend on (not the x values or the seed count, which a resumed sweep may extend).
        The algorithms only where they are not the axis's paper ones, so a default sweep's hash is what it was
        before sweeps could run other algorithms."""
        identity = {"sweep": self.sweep, "world": world.to_dict(), "test_maps": self.test_maps, "quick": self.quick,
                    "episodes": self.episodes, "num_demos": self.num_demos, RIL: self.ril.to_dict()}
        if self.trained != AXES[self.sweep].algos:
            identity["algos"] = list(self.trained)
        return identity

    def config_hash(self, world: World) -> str:
        return _hash(self.identity(world))

    def describe(self, world: World) -> dict:
        """The sweeps table's record: identity plus axis, method, x values and seeds."""
        return {**self.identity(world), "axis": AXES[self.sweep].label, "method": method(self),
                "xs": list(self.xs), "seeds": self.seeds, "algos": list(self.trained)}


_PAPER = (RL, IL, RIL)
"""The paper's algorithms, whose cells share learning curves and parts (`_part`)."""


def sweep_algorithms(sweep: str, chosen: Sequence[str] = ()) -> tuple[str, ...]:
    """`chosen` checked against the registry (each must list `sweep` in its `sweep_axes`), without repeats, in
    registry order; () stays () (the axis's paper algorithms). A name that is unknown or does not apply to the
    axis is a `ValueError` naming it and the algorithms allowed."""
    if isinstance(chosen, str) or not all(isinstance(name, str) for name in chosen):
        raise ValueError(f"algos={chosen!r} must be a list of algorithm names")
    if not chosen:
        return ()
    allowed = tuple(name for name in registry.names() if sweep in registry.get(name).sweep_axes)
    for name in chosen:
        if name not in registry.names():
            raise ValueError(f"algos: {name!r} is unknown: the {sweep} sweep allows {', '.join(allowed)}")
        if name not in allowed:
            axes = registry.get(name).sweep_axes
            where = f"on the {' and '.join(axes)} sweeps only" if axes else "on no sweep"
            raise ValueError(f"algos: {name!r} does not apply to the {sweep} sweep (it runs {where}): the {sweep} "
                             f"sweep allows {', '.join(allowed)}")
    return tuple(name for name in allowed if name in chosen)


def _hash(document: dict) -> str:
    return hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()[:16]


def method(config: SweepConfig) -> str:
    """How this sweep's cells are trained, in a sentence or three for the report."""
    ril = config.ril
    ril_text = (f"RIL at x starts from that cell's RL and IL, fine-tunes RL for {ril.fine_tune_episodes} episodes "
                f"on validation maps (kept if it helps), runs {ril.dagger_rounds} DAgger round(s) of "
                f"{ril.dagger_maps} maps and fits its gate on {ril.gate.train_maps} maps (kept only if it wins on "
                f"{ril.gate.selection_maps} other maps).")
    curve = ("one DQN run per seed to the largest x, its network copied at each x on the way (a learning curve, "
             "bit-identical to training from scratch with budget x: no schedule depends on the total budget).")
    if config.sweep == "episodes":
        texts = [(RL, f"RL: {curve}"),
                 (IL, "IL: behaviour cloning on the first x expert demonstrations, a run per x (every algorithm "
                        "gets x episodes of experience).")]
    elif config.sweep == "iterations":
        texts = [(RL, f"RL: x gradient updates with no episode limit; {curve}"),
                 (RIL, f"RIL's IL part: behaviour cloning on {config.num_demos} demonstrations, shared by every x.")]
    else:
        texts = [(IL, "IL: behaviour cloning on the first x demonstrations of one collection per seed, a run per x."),
                 (RIL, f"RIL's RL part: one DQN run of {config.episodes} episodes per seed, shared by every x.")]
    texts.append((RIL, ril_text))
    return " ".join([*(text for algo, text in texts if algo in config.trained),
                     *(_added_text(config, name) for name in config.added)])


def _added_text(config: SweepConfig, name: str) -> str:
    """How the cells of an added algorithm (`SweepConfig.added`) are trained, for `method`."""
    entry = registry.get(name)
    budget = _budget(entry, config, None)
    spend = {"episodes": "x training episodes" if budget.get("episodes") == "x" else
             f"{budget.get('episodes')} training episodes",
             "iterations": "x gradient updates with no episode limit"}
    parts = [spend[key] for key in ("episodes", "iterations") if key in budget]
    if entry.demonstrations:
        parts.append("the first x demonstrations of the seed's collection" if config.sweep != "iterations" else
                     f"the seed's {config.num_demos} demonstrations")
    text = (f"{entry.label}: a run of its own at each x (not a learning curve) with RIL's DQN and BC settings "
            f"and no learning check, on {' and '.join(parts) or 'its own defaults'}")
    reused = [part for part in entry.reuses if part == IL or (part == RIL and RIL in config.trained)]
    if reused:
        text += f"; it starts from that cell's {' and '.join(registry.get(part).label for part in reused)}"
        if RIL in reused:
            text += " (taking RIL's DAgger label counts)"
    if RIL in entry.reuses and RIL not in config.trained:
        text += " (RIL is not in this sweep: its own rounds, not RIL's label counts)"
    return text + "."


def missing_cells(config: SweepConfig, done: set[tuple[str, int, int]]
                  ) -> list[tuple[int, tuple[tuple[str, int], ...]]]:
    """Per seed, the (algo, x) cells not in `done`: the tasks still to run."""
    tasks = []
    for seed in range(config.seeds):
        cells = tuple((algo, x) for x in config.xs for algo in config.trained if (algo, x, seed) not in done)
        if cells:
            tasks.append((seed, cells))
    return tasks


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


@dataclass
class _Cells:
    """One task's work: builds the RL and IL parts lazily (once each) and turns policies into rows."""

    world: World
    config: SweepConfig
    seed: int
    maps: Any
    config_hash: str
    rows: list[dict] = field(default_factory=list)
    gates: list[GateWeight] = field(default_factory=list)
    _cache: dict = field(default_factory=dict)

    def once(self, key: Any, make: Callable[[], Any]) -> Any:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def record(self, algo: str, x: int, policy: Any, started: str, seconds: float, details: dict) -> None:
        clock = time.perf_counter()
        outcomes = run_episodes(policy, self.world, self.maps)
        self.rows.append({"sweep": self.config.sweep, "algo": algo, "x": x, "seed": self.seed,
                          **outcomes.summary().to_dict(), "config_hash": self.config_hash, "version": __version__,
                          "duration_seconds": seconds + time.perf_counter() - clock, "started_at": started,
                          "finished_at": _now(), "details": details, "outcomes": outcomes.to_dict()})


def run_cells(world: World, config: SweepConfig, seeds: Sequence[int], cells: Sequence[Sequence[tuple[str, int]]]
              ) -> tuple[list[dict], list[GateWeight]]:
    """Train and evaluate a group of seeds' cells of a sweep (runs in a worker; `cells[i]` are `seeds[i]`'s);
    returns rows and gate weights. The seeds' RL learning curves are one DQN group (`_curves`)."""
    torch.set_num_threads(1)
    works = [_Cells(world, config, seed, test_seeds(config.test_maps), config.config_hash(world)) for seed in seeds]
    _curves([work for work, own in zip(works, cells, strict=True) if any(algo in (RL, RIL) for algo, _ in own)])
    rows, gates = [], []
    for work, own in zip(works, cells, strict=True):
        for x in sorted({x for _, x in own}):
            wanted = {algo for algo, at in own if at == x}
            for algo in config.trained:  # registry order: rl, il, ril, then the algorithms that may reuse them
                if algo in wanted:
                    started, clock = _now(), time.perf_counter()
                    policy, seconds, details = _part(work, algo, x)
                    work.record(algo, x, policy, started, seconds if seconds is not None else
                                time.perf_counter() - clock, details)
                    if algo == RIL:
                        work.gates += _crowding(work, x, policy)
        rows += work.rows
        gates += work.gates
    return rows, gates


def _curves(works: list[_Cells]) -> None:
    """The RL learning curves of these seeds' cells, trained together (each seed's as alone), into their caches."""
    if not works:
        return
    config = works[0].config
    budget, axis, at = _rl_budget(config)
    dqn = replace(config.ril.dqn, **budget)
    members = [Member(work.seed, snapshots=Snapshots(axis, tuple(at))) for work in works]
    train_dqn_group(works[0].world, dqn, members)
    for work, member in zip(works, members, strict=True):
        work.once("rl_curve", lambda member=member: member.snapshots)


def _crowding(work: _Cells, x: int, policy: Any) -> list[GateWeight]:
    """RIL's gate weight by crowding on (up to 200 of) the test maps."""
    return [GateWeight(work.config.sweep, x, work.seed, near, steps, weight)
            for near, steps, weight in weight_by_crowding(policy, work.world, work.maps[:200])]


def _part(work: _Cells, algo: str, x: int) -> tuple[Any, float | None, dict]:
    """(policy, seconds of its own training or None to time the call, details) of one cell."""
    if algo == RL:
        policy, seconds, log = _rl_at(work, x)
        return policy, seconds, {"episodes": log.episodes, "updates": log.updates, "transitions": log.transitions}
    if algo == IL:
        return _il_at(work, x), None, {"demonstrations": _demos_at(work, x).n_episodes}
    if algo == RIL:
        return _ril_at(work, x)
    return _learner_at(work, algo, x)


def _budget(entry, config: SweepConfig, x: int | None) -> dict:
    """The `rilnav.train` budgets of an added algorithm's cell at x (None: "x", for `method`): the axis's own
    where it applies (episodes or iterations), the sweep's `episodes` on the demos axis."""
    at = "x" if x is None else x
    if config.sweep == "episodes":
        return {"episodes": at} if "episodes" in entry.budgets else {}
    if config.sweep == "iterations":
        return {"iterations": at}
    return {"episodes": config.episodes} if "episodes" in entry.budgets else {}


def _learner_at(work: _Cells, name: str, x: int) -> tuple[Any, float, dict]:
    """An added algorithm's cell: trained from scratch with `rilnav.train`, its config matched to RIL's and
    unchecked, the cell's budget and demonstrations, and the cell's IL (and RIL, where RIL is in the sweep) as the
    parts it reuses; timed without building those parts."""
    entry = registry.get(name)
    settings = entry.config_type.matched(work.config.ril).unchecked()
    demos = _demos_at(work, x) if entry.demonstrations else None
    parts = {}
    if IL in entry.reuses:
        parts[IL] = _il_at(work, x)
    if RIL in entry.reuses and RIL in work.config.trained:
        parts[RIL] = _ril_at(work, x)[0]
    clock = time.perf_counter()
    policy = train(name, work.world, **_budget(entry, work.config, x), demos=demos, seed=work.seed,
                   algo_config=settings, parts=parts)
    seconds = time.perf_counter() - clock
    metrics = getattr(policy, "metrics", None) or {}
    details = {key: metrics[key] for key in ("episodes", "updates", "transitions", "demonstrations",
                                             "dagger_labels", "pretrain_updates", "final_horizon") if key in metrics}
    if RIL in parts:
        details["labels_from_ril"] = True
    return policy, seconds, details


def _demos_at(work: _Cells, x: int):
    """The demonstrations of a cell: a prefix of one collection per seed."""
    config = work.config
    total = max(config.xs) if config.sweep in ("episodes", "demos") else config.num_demos
    demos = work.once("demos", lambda: collect(work.world, total, seed=work.seed))
    count = x if config.sweep in ("episodes", "demos") else config.num_demos
    return demos if count == demos.n_episodes else demos.select_episodes(range(count))


def _il_at(work: _Cells, x: int):
    key = (IL, x if work.config.sweep in ("episodes", "demos") else None)
    return work.once(key, lambda: train(IL, work.world, demos=_demos_at(work, x), seed=work.seed,
                                        algo_config=work.config.ril.bc))


def _rl_budget(config: SweepConfig) -> tuple[dict, str, tuple[int, ...]]:
    """A sweep's one DQN run per seed: its budget, the axis of its snapshots and the budgets they are taken at."""
    if config.sweep == "demos":
        return {"episodes": config.episodes, "iterations": None}, "episodes", (config.episodes,)
    if config.sweep == "episodes":
        return {"episodes": max(config.xs), "iterations": None}, "episodes", config.xs
    return {"episodes": None, "iterations": max(config.xs)}, "updates", config.xs


def check_memory(world: World, configs: Sequence[SweepConfig], processes: int) -> None:
    """Refuse, in one line, sweeps whose largest task (its seeds' DQN runs trained together, a seed's BC on the most
    demonstrations, RIL, the test maps) would not fit in memory with `processes` tasks at a time (before the
    database is made)."""
    runs = []
    for config in configs:
        dqn = replace(config.ril.dqn, **_rl_budget(config)[0])
        demos = max(config.xs) if config.sweep in ("episodes", "demos") else config.num_demos
        group = len(seed_groups(config.seeds, processes)[0])
        runs += [needs.together(needs.training_needs(registry.get(RL), world, dqn), group),
                 needs.training_needs(registry.get(IL), world, config.ril.bc, num_demos=demos),
                 needs.training_needs(registry.get(RIL), world, replace(config.ril, dqn=dqn), num_demos=demos)]
        for name in config.added:  # at the largest x: the most episodes, updates and demonstrations
            entry = registry.get(name)
            budget = _budget(entry, config, max(config.xs))
            settings = entry.config_type.matched(config.ril).with_budgets(budget.get("episodes"),
                                                                          budget.get("iterations"))
            runs.append(needs.training_needs(entry, world, settings, num_demos=demos))
    peak = needs.heaviest(*runs)
    test_maps = max(config.test_maps for config in configs)
    require_memory([*peak, *needs.played_need(world, test_maps, 2, "--test-maps")],
                   f"the sweep(s) {', '.join(config.sweep for config in configs)}", processes=processes)


def _rl_at(work: _Cells, x: int):
    """(policy, training seconds up to x, log at x): a learning-curve snapshot, or the shared RL of the demos
    sweep."""
    config = work.config
    budget, axis, at = _rl_budget(config)
    dqn = replace(config.ril.dqn, **budget)

    def curve() -> Snapshots:
        snapshots = Snapshots(axis, tuple(at))
        train_dqn(work.world, dqn, seed=work.seed, snapshots=snapshots)
        return snapshots

    snapshots = work.once("rl_curve", curve)
    state, log = snapshots.taken[x if config.sweep != "demos" else config.episodes]
    network = QNetwork(work.world, dqn.hidden)
    network.load_state_dict(state)
    policy = DQNPolicy(network, work.world, dqn.to_dict(), work.seed, dqn_metrics(log))
    return policy, log.seconds, log


def _ril_at(work: _Cells, x: int) -> tuple[Any, float, dict]:
    """(RIL's policy, its own training seconds, details) at x; kept for the task where an added algorithm reuses
    it (DAgger takes its label counts), so it is trained once."""
    if not any(RIL in registry.get(name).reuses for name in work.config.added):
        return _train_ril(work, x)
    return work.once((RIL, x), lambda: _train_ril(work, x))


def _train_ril(work: _Cells, x: int) -> tuple[Any, float, dict]:
    rl, _, _ = _rl_at(work, x)
    il = _il_at(work, x)
    clock = time.perf_counter()
    ril = train_ril_policy(work.world, work.config.ril, _demos_at(work, x), work.seed, torch.device("cpu"),
                           rl=rl, il=il)
    details = {"gate_kept": ril.metrics["gate_training"]["kept"] == "fitted",
               "rl_fine_tune_kept": bool(ril.metrics["fine_tune"].get("kept", False)),
               "dagger_transitions": ril.metrics["dagger_transitions"],
               "validation": ril.metrics["validation_after"]}
    return ril, time.perf_counter() - clock, details


@dataclass(frozen=True)
class SweepProgress:
    """Reported once before any task and after each finished task."""

    sweep: str | None
    """The sweep of the task just finished (None before the first)."""
    seeds: tuple[int, ...] | None
    """Its seeds."""
    cells_done: int
    cells_total: int
    seconds: float


def record_references(store: ResultsStore, world: World, test_maps: int, seeds: int) -> int:
    """The expert (once) and the random policy (per seed) on the test maps, if not stored yet."""
    identity = {"world": world.to_dict(), "test_maps": test_maps}
    config_hash = _hash(identity)
    store.register_sweep(REFERENCE, {**identity, "method": "the expert planner once; a uniform random policy "
                                     "per seed"}, config_hash, _now())
    done = store.done(REFERENCE)
    wanted = [("expert", 0)] * (("expert", 0, 0) not in done)
    wanted += [("random", seed) for seed in range(seeds) if ("random", 0, seed) not in done]
    rows = []
    for algo, seed in wanted:
        started, clock = _now(), time.perf_counter()
        policy = (world.planner() or world.require_expert("the expert reference")) if algo == "expert" \
            else RandomPolicy(seed, world.n_actions)
        metrics = evaluate(policy, world, test_seeds(test_maps)).to_dict()
        rows.append({"sweep": REFERENCE, "algo": algo, "x": 0, "seed": seed, **metrics, "config_hash": config_hash,
                     "version": __version__, "duration_seconds": time.perf_counter() - clock,
                     "started_at": started, "finished_at": _now(), "details": {}})
    return store.add(rows)


def run_sweeps(world: World, configs: Sequence[SweepConfig], db: str | Path, backend: str = "process",
               workers: int = 0, address: str | None = None,
               progress: Callable[[SweepProgress], None] | None = None) -> int:
    """Run the cells of every sweep in `configs` not yet in the database `db`, all in one pool (so no core idles
    between sweeps); returns the number of rows written."""
    check_backend(backend, address)
    if len({config.test_maps for config in configs}) > 1:
        raise ValueError("sweeps written to one database must share their test maps (--test-maps)")
    with backend_session(backend, workers, address):  # a cluster that cannot be reached: nothing written
        start = time.perf_counter()
        store = ResultsStore(db)
        for config in configs:
            store.register_sweep(config.sweep, config.describe(world), config.config_hash(world), _now())
        written = record_references(store, world, configs[0].test_maps, max(config.seeds for config in configs))
        tasks, total = [], 0
        groups = workers or cores()
        for config in configs:
            total += len(config.xs) * len(config.trained) * config.seeds
            missing = missing_cells(config, store.done(config.sweep))
            for chunk in seed_groups(len(missing), groups) if missing else ():  # a worker's seeds train together
                tasks.append((world, config, tuple(missing[i][0] for i in chunk),
                              tuple(missing[i][1] for i in chunk)))
        # The first seeds first, so every sweep's first seeds are done early; then the longest sweep first, so the
        # pool's last task, which may run alone, is a short one.
        tasks.sort(key=lambda task: (task[2][0], _LONGEST_FIRST.index(task[1].sweep)))
        done = total - sum(len(cells) for task in tasks for cells in task[3])
        if progress is not None:
            progress(SweepProgress(None, None, done, total, time.perf_counter() - start))
        counts = {"written": written, "done": done}

        def store_rows(result: tuple[str, tuple[int, ...], list[dict], list[GateWeight]]) -> None:
            sweep, seeds, rows, gates = result
            store.add(rows, gates)
            counts["written"] += len(rows)
            counts["done"] += len(rows)
            if progress is not None:
                progress(SweepProgress(sweep, seeds, counts["done"], total, time.perf_counter() - start))

        run_tasks(_task, tasks, store_rows, backend, workers, address)
    return counts["written"]


def run_sweep(world: World, config: SweepConfig, db: str | Path, backend: str = "process",
              workers: int = 0, address: str | None = None,
              progress: Callable[[SweepProgress], None] | None = None) -> int:
    """Run the cells of one sweep not yet in the database `db`; returns the number of rows written."""
    return run_sweeps(world, [config], db, backend, workers, address, progress)


def _task(world: World, config: SweepConfig, seeds: tuple[int, ...], cells: tuple[tuple[tuple[str, int], ...], ...]
          ) -> tuple[str, tuple[int, ...], list[dict], list[GateWeight]]:
    rows, gates = run_cells(world, config, seeds, cells)
    return config.sweep, seeds, rows, gates
