"""`rilnav suite`: every learner of the registry on every named world (`rilnav.worlds.catalog`), several seeds,
the same test maps per world, the expert (the world's true planner), its demonstrator where that is another
policy, and a random policy as references; every row in the results database (`store`), resumable.

Rows: sweep `suite:WORLD`, x = 0, one per (algorithm, seed), each with its per-map outcomes (the leaderboard's
paired comparisons need them). The world's identity (its train and test worlds) and the budgets are the sweep's
recorded configuration: resuming with another one is refused. The algorithms and seeds may grow on a resume.

A task is one training environment and a group of seeds (those that miss the same cells): it trains every learner
still missing there, a learner's seeds together (and what they reuse, which is trained again: training is
deterministic per seed), and tests each one in every named world that trains in that environment. So `default`
and `transfer` share their training, and the learners without demonstrations (RL) are trained once for all the
worlds that differ only in their demonstrator (`default`, `blind-demos`, `noisy-demos`).
The references are one task per world.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from rilnav._version import __version__
from rilnav.agents import registry
from rilnav.agents.registry import RIL
from rilnav.checks import require_bools, require_ints
from rilnav.evaluate import run_episodes
from rilnav.experiments.backends import run_tasks
from rilnav.experiments import switching
from rilnav.experiments.compare import CompareConfig, algorithms, ril_config, train_learners, warm_up
from rilnav.experiments.gate_study import ANALYSIS_MAPS
from rilnav.experiments.store import ResultsStore, StoreError
from rilnav.expert.collect import file_demonstrations
from rilnav.policy import RandomPolicy
from rilnav.seeds import DATASET_STRIDE, MAX_DATASET_SEED, RANGE_SIZE
from rilnav.worlds import catalog
from rilnav.worlds.catalog import NamedWorld, WorldBudget
from rilnav.worlds.gym_adapter import GymWorld

PREFIX = "suite:"
REFERENCES = ("expert", "demonstrator", "random")
RAY_RETRIES = 3
SUITE_UPDATES = 8_000
"""The suite's cap on each DQN's gradient updates (docs/BENCHMARKS.md: what makes the suite fit its time)."""
QUICK_WORLDS = ("default", "crowded", "rooms-blind", "transfer")
"""`--quick`'s worlds (all GridNav, so it fits its 5 minutes): one of each kind of difficulty and the transfer."""


@dataclass(frozen=True)
class SuiteConfig:
    """What the suite runs; invalid values raise `ValueError` naming the field."""

    worlds: tuple[str, ...] = ()
    """Named worlds or world files; empty: every shipped world (`--quick`: `QUICK_WORLDS`)."""
    algos: tuple[str, ...] = ()
    """Learners; empty: every learner of the registry."""
    seeds: int = 5
    test_maps: int = 500
    episodes: int = 1000
    """DQN training episodes (RL and the DQN of every hybrid)."""
    updates: int | None = SUITE_UPDATES
    """A cap on every DQN's gradient updates (training stops at whichever of it and `episodes` comes first): equal
    compute for every DQN learner, and what keeps the suite's cost bounded in worlds where an agent that does not
    find the goal plays every episode to its step limit. None: episodes only, as `rilnav compare`."""
    num_demos: int = 2000
    """Demonstrations from each world's demonstrator."""
    quick: bool = False
    """`rilnav compare --quick`'s budgets in every world (a smoke run of the whole suite)."""
    world_budgets: bool = True
    """Each world's own `[budget]` where its file has one; False: `episodes`, `updates` and `num_demos` in every
    world (`--ignore-world-budgets`)."""

    def __post_init__(self) -> None:
        require_ints(self, ("seeds",), high=MAX_DATASET_SEED + 1)
        require_ints(self, ("test_maps",), high=RANGE_SIZE)
        require_ints(self, ("episodes",))
        require_ints(self, ("updates",), optional=True)
        require_ints(self, ("num_demos",), low=2, high=DATASET_STRIDE)
        require_bools(self, ("quick", "world_budgets"))
        for field in ("worlds", "algos"):
            value = getattr(self, field)
            if isinstance(value, str) or not all(isinstance(name, str) for name in value):
                raise ValueError(f"{field}={value!r} must be a list of names")
            object.__setattr__(self, field, tuple(dict.fromkeys(value)))
        algorithms(self.algos)  # an unknown learner is refused here

    @classmethod
    def for_quick(cls, **overrides: object) -> SuiteConfig:
        """`--quick`: 1 seed, 200 test maps, compare's quick budgets (150 episodes, 300 demonstrations)."""
        return cls(**{"seeds": 1, "test_maps": 200, "episodes": 150, "updates": None, "num_demos": 300, "quick": True,
                      **overrides})

    @property
    def trained(self) -> tuple[str, ...]:
        return algorithms(self.algos)

    def world_names(self) -> tuple[str, ...]:
        return self.worlds or (QUICK_WORLDS if self.quick else catalog.names())

    def compare_config(self, named: NamedWorld, algos: Sequence[str]) -> CompareConfig:
        """The comparison each (world, seed) runs: these budgets, the learning checks off (a learner that stays at
        chance in a hard world is a row of the leaderboard, flagged there, not an abort), and RIL's small
        validation budgets (`CompareConfig.small_validation`) under the update cap, so that RIL's work beyond the
        DQN it shares with the others (fine-tuning, DAgger rounds, the gate fit) stays small too; without the cap,
        only where the world is a Python Gymnasium env (slow to play)."""
        small = self.updates is not None or isinstance(named.world, GymWorld)
        return CompareConfig(seeds=self.seeds, **self.budgets(named), test_maps=self.test_maps, quick=self.quick,
                             check_learning=False, algos=tuple(algos), small_validation=small,
                             hyper_parameters=named.algorithm)

    def budgets(self, named: NamedWorld) -> dict[str, int | None]:
        """The comparison's budgets in `named`: its file's `[budget]` where it has one (its env steps in place of
        the episodes and the update cap), else these; `--quick` and `world_budgets=False` keep these everywhere."""
        budget = named.budget if self.world_budgets and not self.quick else WorldBudget()
        steps = {"episodes": None, "updates": None, "env_steps": budget.env_steps} if budget.env_steps else \
            {"episodes": self.episodes, "updates": self.updates}
        return {**steps, "num_demos": budget.demonstrations or self.num_demos}

    def identity(self, named: NamedWorld) -> dict:
        """What a world's rows depend on (not the algorithms or seeds, which a resume may add to)."""
        return {"world": named.identity(), "test_maps": self.test_maps, "episodes": self.episodes,
                "num_demos": self.num_demos, "quick": self.quick,
                RIL: ril_config(self.compare_config(named, ())).to_dict()} | \
            ({} if self.updates is None else {"updates": self.updates}) | \
            ({} if self.world_budgets else {"world_budgets": False})

    def config_hash(self, named: NamedWorld) -> str:
        return hashlib.sha256(json.dumps(self.identity(named), sort_keys=True).encode()).hexdigest()[:16]


def load_worlds(config: SuiteConfig) -> list[NamedWorld]:
    """The named worlds of `config`, each checked (it can make an episode); a bad name or file is a ValueError."""
    worlds = [catalog.get(name) for name in config.world_names()]
    for named in worlds:
        named.world.check()
        named.test_world.check()
    trained = _closure(config.trained)
    for named in worlds:
        from_file = named.world.demonstrations is not None
        if from_file:
            file_demonstrations(named.world)  # a missing, changed or foreign file is refused before any row
        needing = [name for name in trained
                   if (registry.get(name).labels if from_file else registry.get(name).demonstrations)]
        if needing:
            named.world.require_expert(f"{', '.join(needing)} in world {named.name}")
    return worlds


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _closure(names: Sequence[str]) -> tuple[str, ...]:
    """`names` and what they reuse, in registry order."""
    wanted, stack = set(), list(names)
    while stack:
        name = stack.pop()
        if name not in wanted:
            wanted.add(name)
            stack.extend(part for part in registry.get(name).reuses if part in registry.learners())
    return tuple(name for name in registry.learners() if name in wanted)


def training_key(named: NamedWorld, config: SuiteConfig | None = None) -> str:
    """What a learner without demonstrations trains on in `named` under `config`: its environment without its
    demonstrator, its hyper-parameters and its env-step budget. Worlds with one key are one training group: a
    learner that takes no demonstrations gives them the same training (RL's rows are identical in `rooms` and
    `rooms-blind`), so it is trained once."""
    steps = {key: value for key, value in (config or SuiteConfig()).budgets(named).items() if key != "num_demos"}
    return json.dumps({"environment": named.world.environment(), "algorithm": named.algorithm, "budget": steps},
                      sort_keys=True)


def _demonstration_free(names: Sequence[str]) -> tuple[str, ...]:
    return tuple(name for name in names if not registry.get(name).demonstrations)


def run_training_task(group: list[NamedWorld], config: SuiteConfig, seeds: tuple[int, ...],
                      missing: dict[str, tuple[str, ...]]) -> list[dict]:
    """Train the learners missing in any world of `group` (which all train in the same environment) for each of
    `seeds` (a learner's seeds together where it can: `compare.train_learners`), and test each in every world of
    the group that misses it. The learners without demonstrations are trained once for the group; the others once
    per demonstrator. An integration's row also holds its choice by crowding (`switching`, GridNav). Rows without
    `config_hash` (the coordinator adds it)."""
    started = _now()
    wanted = _closure(sorted({name for names in missing.values() for name in names}))
    shared = _demonstration_free(wanted)
    # (an empty `algos` would mean every learner to compare: only what is wanted is trained)
    policies, seconds = train_learners(group[0].world, config.compare_config(group[0], shared), seeds) if shared \
        else ({seed: {} for seed in seeds}, {seed: {} for seed in seeds})
    trained = {}
    for named in group:
        key = json.dumps(named.world.to_dict(), sort_keys=True)
        algos = _closure([name for other in group if json.dumps(other.world.to_dict(), sort_keys=True) == key
                          for name in missing.get(other.name, ())])
        if algos and key not in trained:
            trained[key] = train_learners(named.world, config.compare_config(named, algos), seeds,
                                          given={seed: {name: policies[seed][name] for name in shared if name in algos}
                                                 for seed in seeds})
    sharing = len(trained) > 1  # several demonstrators: the shared learners' rows say so
    integrations = registry.integrations()
    rows = []
    for named in group:
        own, own_seconds = trained[json.dumps(named.world.to_dict(), sort_keys=True)]
        maps = named.test_world.seeds.test(config.test_maps)
        for seed in seeds:
            for name in missing.get(named.name, ()):
                clock = time.perf_counter()
                outcomes = run_episodes(own[seed][name], named.test_world, maps)
                metrics = outcomes.summary().to_dict()
                train_seconds = seconds[seed][name] if name in shared else own_seconds[seed][name]
                details = {"train_seconds": round(train_seconds, 3)}
                if sharing and name in shared:
                    details["shared"] = True
                if name in integrations:  # its choice where its parts disagree, by movers near (GridNav only)
                    found = switching.switching(own[seed][name], named.test_world, maps[:ANALYSIS_MAPS])
                    if found is not None:
                        details["switching"] = found.to_dict()
                if named.reference is not None:  # the same policy on the reference env (MiniGrid's own)
                    details["reference"] = run_episodes(own[seed][name], named.reference,
                                                        named.reference.seeds.test(config.test_maps)).summary().to_dict()
                rows.append({"sweep": PREFIX + named.name, "algo": name, "x": 0, "seed": seed, **metrics,
                             "outcomes": outcomes.to_dict(), "version": __version__,
                             "duration_seconds": train_seconds + time.perf_counter() - clock, "started_at": started,
                             "finished_at": _now(), "details": details})
    return rows


def run_reference_task(named: NamedWorld, config: SuiteConfig, missing: tuple[tuple[str, int], ...]) -> list[dict]:
    """The reference rows of one world: the expert once, its demonstrator once (where it is another policy), a
    random policy per seed, on the world's test maps."""
    world = named.test_world
    maps = world.seeds.test(config.test_maps)
    rows = []
    for algo, seed in missing:
        clock, started = time.perf_counter(), _now()
        policy = {"expert": world.planner, "demonstrator": named.world.expert,
                  "random": lambda: RandomPolicy(seed, world.n_actions)}[algo]()
        outcomes = run_episodes(policy, world, maps)
        rows.append({"sweep": PREFIX + named.name, "algo": algo, "x": 0, "seed": seed,
                     **outcomes.summary().to_dict(), "outcomes": outcomes.to_dict(), "version": __version__,
                     "duration_seconds": time.perf_counter() - clock, "started_at": started, "finished_at": _now(),
                     "details": {}})
    return rows


def _references(named: NamedWorld, seeds: int) -> list[tuple[str, int]]:
    wanted = [("expert", 0)] if named.test_world.planner() is not None else []
    if not named.is_transfer and getattr(named.world, "demonstrator", "expert") != "expert":
        wanted.append(("demonstrator", 0))
    return wanted + [("random", seed) for seed in range(seeds)]


def plan(config: SuiteConfig, worlds: list[NamedWorld], store: ResultsStore) -> list[tuple[Callable, tuple]]:
    """The tasks still to run: (function, arguments), references first, then one task per training world and
    group of seeds that miss the same cells (trained together), the dearest first (so that two workers do not end
    with one long task on one of them)."""
    done = {named.name: store.done(PREFIX + named.name) for named in worlds}
    tasks: list[tuple[Callable, tuple]] = []
    for named in worlds:
        missing = tuple((algo, seed) for algo, seed in _references(named, config.seeds)
                        if (algo, 0, seed) not in done[named.name])
        if missing:
            tasks.append((run_reference_task, (named, config, missing)))
    groups: dict[str, list[NamedWorld]] = {}
    for named in worlds:
        groups.setdefault(training_key(named, config), []).append(named)
    for group in sorted(groups.values(), key=lambda group: _expected_cost(group, config), reverse=True):
        by_missing: dict[str, tuple[dict, list[int]]] = {}  # seeds that miss the same cells train together
        for seed in range(config.seeds):
            missing = {named.name: tuple(name for name in config.trained if (name, 0, seed) not in done[named.name])
                       for named in group}
            missing = {name: algos for name, algos in missing.items() if algos}
            if missing:
                by_missing.setdefault(json.dumps(missing, sort_keys=True), (missing, []))[1].append(seed)
        for missing, seeds in by_missing.values():
            tasks.append((run_training_task, (group, config, tuple(seeds), missing)))
    return tasks


def _expected_cost(group: list[NamedWorld], config: SuiteConfig) -> tuple[bool, int, int]:
    """A group's rank by cost: worlds stepped in Python (a Gymnasium env's, about 100 times GridNav's cost a step)
    first, then the env steps `config` gives its worlds' DQNs (a world trained by episodes counts none), then
    groups training more learners (more worlds)."""
    steps = sum(config.budgets(named).get("env_steps") or 0 for named in group)
    return isinstance(group[0].world, GymWorld), steps, len(group)


def _call(function: Callable, arguments: tuple) -> list[dict]:
    return function(*arguments)


def run_suite(config: SuiteConfig, db: str | Path, backend: str = "process", workers: int = 0,
              address: str | None = None, progress: Callable[[int, int, list[dict]], None] | None = None) -> int:
    """Run what the database still lacks; returns the number of rows written. Refuses (before any task) a
    database holding one of these worlds with another configuration."""
    worlds = load_worlds(config)
    store = ResultsStore(db)
    hashes = {named.name: config.config_hash(named) for named in worlds}
    known = store.sweep_hashes()
    for named in worlds:  # every world checked before any is recorded
        if known.get(PREFIX + named.name, hashes[named.name]) != hashes[named.name]:
            raise StoreError(f"results database {db} holds sweep {PREFIX + named.name!r} run with another "
                             f"configuration (hash {known[PREFIX + named.name]}, now {hashes[named.name]}); use "
                             "another --db")
    for named in worlds:
        store.register_sweep(PREFIX + named.name, {**config.identity(named), "description": named.description,
                                                   "seeds": config.seeds, "algos": list(config.trained)},
                             hashes[named.name], _now())
    tasks = plan(config, worlds, store)
    for named in worlds:
        warm_up(named.test_world)
    written, finished = 0, 0

    def on_result(rows: list[dict]) -> None:
        nonlocal written, finished
        for row in rows:
            row["config_hash"] = hashes[row["sweep"].removeprefix(PREFIX)]
        written += store.add(rows)
        finished += 1
        if progress is not None:
            progress(finished, len(tasks), rows)

    # A task only returns rows (the coordinator writes them, each once), so running it again after its worker died
    # is safe: Ray does, up to RAY_RETRIES times (a killed node or worker costs that task's time, not the suite).
    run_tasks(_call, tasks, on_result, backend, workers, address, retries=RAY_RETRIES)
    return written


def suite_worlds(store: ResultsStore) -> dict[str, dict]:
    """World name -> its recorded configuration, for the suite's sweeps of a database (empty if it has none)."""
    return {sweep.removeprefix(PREFIX): config for sweep, config in store.sweep_configs().items()
            if sweep.startswith(PREFIX)}

