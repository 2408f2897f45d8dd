"""`rilnav compare`, the main job: RIL and every other learner of the registry (RL, IL, DQfD, JSRL, SQIL, DAgger,
Q-threshold) trained on the same world with the same budgets, over several seeds, evaluated with the expert and a
random policy on the same fixed test maps; mean and 95% t-interval over seeds per metric, paired comparisons of
RIL with each baseline on the shared maps (`paired`), the gate table (`gate_study`); a JSON file, a markdown
report, a bar chart, a GIF of RIL and its gate's map.

Seeds run in a process pool (one torch thread each), so on a machine with more cores they spread out.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from rilnav._version import __version__
from rilnav.agents import registry
from rilnav.agents.api import load, train_group
from rilnav.agents.base import needs
from rilnav.agents.base.overrides import Overrides
from rilnav.agents.bc.bc import BCConfig
from rilnav.agents.dqn.dqn import DQNConfig
from rilnav.agents.integration.gate import IntegratedPolicy
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_selection import REFERENCES
from rilnav.agents.registry import IL, RIL, RL
from rilnav.agents.ril.ril import DEFAULT_VARIANT, VARIANTS, RILConfig
from rilnav.atomic import atomic_write
from rilnav.checks import require_bools, require_ints
from rilnav.env.render import save_gif
from rilnav.evaluate import evaluate, run_episodes
from rilnav.experiments import compare_report, gate_study, switching
from rilnav.experiments.backends import cores, run_tasks, seed_groups
from rilnav.experiments.gate_analysis import gate_map_figure
from rilnav.experiments.paired import compare_pair
from rilnav.experiments.progress import Board, Reporter
from rilnav.experiments.stats import metric_bounds, summarise
from rilnav.expert.collect import collect
from rilnav.memory import require_memory
from rilnav.policy import RandomPolicy
from rilnav.rollout import policy_choice, rollout
from rilnav.seeds import DATASET_STRIDE, MAX_DATASET_SEED, RANGE_SIZE
from rilnav.worlds import World
from rilnav.worlds.gridnav import GridNavWorld


def algorithms(chosen: tuple[str, ...] = ()) -> tuple[str, ...]:
    """What compare trains: `chosen` (any registered learner that learns in any world, `registry.learners()`;
    default: `registry.default_learners()`), in registry order, so an algorithm comes after those it reuses."""
    learners = registry.learners()
    unknown = [name for name in chosen if name not in learners]
    if unknown:
        raise ValueError(f"algos: {', '.join(map(repr, unknown))} cannot be compared: allowed {', '.join(learners)}")
    return tuple(name for name in learners if name in chosen) if chosen else registry.default_learners()


ABLATIONS = ("ril_rl_part", "ril_il_part", "ril_fixed_0.5")
"""RIL's fine-tuned RL and IL parts alone, and its mixture with w fixed at 0.5: where its gain comes from."""


ABLATION_PAIRS = (("ril_il_part", IL), ("ril_fixed_0.5", "ril_il_part"), ("ril_rl_part", RL))
"""Each step of RIL's gain, paired: DAgger (its IL part against BC), the even mixture (against the IL part),
RL fine-tuning (its RL part against DQN)."""


def compared_pairs(algos: tuple[str, ...] | None = None) -> list[tuple[str, str]]:
    """The paired comparisons of the report: RIL against every other learner, its gate against w = 0.5, then
    the steps of `ABLATION_PAIRS` (those whose two sides were trained; none without RIL)."""
    algos = algorithms() if algos is None else algos
    if RIL not in algos:
        return []
    return [(RIL, name) for name in algos if name != RIL] + [(RIL, "ril_fixed_0.5")] + \
        [(a, b) for a, b in ABLATION_PAIRS if b in algos or b in ABLATIONS]


@dataclass(frozen=True)
class CompareConfig:
    """Budgets and sizes of a comparison; invalid values raise `ValueError` naming the field."""

    seeds: int = 5
    """Training seeds (each trains RL, IL and RIL on its own training maps and demonstrations)."""
    episodes: int | None = 1000
    """RL training episodes (RL alone and RIL's RL part); None: no episode limit (`updates` or `env_steps` is)."""
    updates: int | None = None
    """A cap on the gradient updates of every DQN (RL and the DQN of each hybrid): training stops at whichever of
    `episodes`, `updates` and `env_steps` comes first. None: no cap."""
    env_steps: int | None = None
    """A cap on the env transitions every DQN collects, whichever of the three comes first: the same experience for
    every online learner, whatever its replay ratio. None: no cap."""
    num_demos: int = 2000
    """Expert demonstrations (IL alone and RIL's IL part)."""
    test_maps: int = 500
    """Fixed test maps shared by every policy."""
    variant: str | None = None
    """RIL variant ("paper" or "guided"); None: the default (the better one measured)."""
    workers: int = 0
    """Processes for the seeds; 0: as many as there are cores (at most one per seed)."""
    quick: bool = False
    """Small budgets everywhere (a smoke run of the whole pipeline, about 30 s)."""
    small_validation: bool = False
    """RIL's validation-map work at small sizes (RL fine-tuning 30 episodes, 1 DAgger round of 200 maps, the gate
    fitted on 300 maps in 3 counterfactual rounds of 1,000 states x 4 rollouts, or 3 CEM rounds of 8 gates, and
    selected on 200), the training budgets unchanged: for worlds whose episodes are slow to play (a Gymnasium env
    stepped in Python), where the full gate fit takes hours."""
    check_learning: bool = True
    """A DQN or BC that learned nothing is an error (`rilnav.agents.quality`), not a row at chance."""
    gate_study: bool = False
    """Also play, on the test maps, the oracle gate between RIL's parts (analysis only: `experiments.oracle`) and
    the parts with a gate fitted by the other method (`experiments.gate_study`)."""
    algos: tuple[str, ...] = ()
    """The learners to train (`--algos`); empty: every learner of the registry."""
    hyper_parameters: dict[str, dict] = field(default_factory=dict)
    """The learners' hyper-parameters by section (a world file's `[algorithm]`, `--set`:
    `rilnav.agents.base.overrides`), applied to every learner's config."""

    def __post_init__(self) -> None:
        require_ints(self, ("episodes", "updates", "env_steps"), optional=True)
        if self.episodes is None and self.updates is None and self.env_steps is None:
            raise ValueError("give a budget: episodes, updates or env_steps")
        require_ints(self, ("seeds",), high=MAX_DATASET_SEED + 1)  # dataset seeds 0 .. seeds - 1
        require_ints(self, ("test_maps",), high=RANGE_SIZE)
        require_ints(self, ("num_demos",), low=2, high=DATASET_STRIDE)  # one dataset's training maps
        require_ints(self, ("workers",), low=0)
        require_bools(self, ("quick", "small_validation", "check_learning", "gate_study"))
        if self.variant is not None and self.variant not in VARIANTS:
            raise ValueError(f"variant={self.variant!r} is unknown: allowed {' or '.join(VARIANTS)}")
        if isinstance(self.algos, str) or not all(isinstance(name, str) for name in self.algos):
            raise ValueError(f"algos={self.algos!r} must be a list of algorithm names")
        object.__setattr__(self, "algos", tuple(dict.fromkeys(self.algos)))
        algorithms(self.algos)
        Overrides(dict(self.hyper_parameters)).check({name: registry.get(name).config_type
                                                      for name in registry.names()})

    @property
    def trained(self) -> tuple[str, ...]:
        """The algorithms this comparison trains, in registry order."""
        return algorithms(self.algos)

    @classmethod
    def for_quick(cls, **overrides: object) -> CompareConfig:
        """`--quick`: one seed, 150 episodes, 300 demonstrations, small RIL fine-tuning and gate budgets."""
        return cls(**{"seeds": 1, "episodes": 150, "num_demos": 300, "quick": True, **overrides})


def ril_config(config: CompareConfig):
    """RIL's config in a comparison: these budgets, and the small validation budgets with `quick` or
    `small_validation`."""
    ril = RILConfig(variant=config.variant or DEFAULT_VARIANT,
                    dqn=DQNConfig(episodes=config.episodes, iterations=config.updates, env_steps=config.env_steps,
                                   check_learning=config.check_learning),
                    bc=BCConfig(check_learning=config.check_learning))
    if config.quick:
        ril = replace(ril, fine_tune_episodes=30, dagger_rounds=1, dagger_maps=200,
                      gate=GateConfig(generations=3, population=8, elites=2, train_maps=100, selection_maps=200,
                                      rounds=2, states=300, rollouts=4))
    elif config.small_validation:
        ril = replace(ril, fine_tune_episodes=30, dagger_rounds=1, dagger_maps=200,
                      gate=GateConfig(generations=3, population=8, elites=2, train_maps=300, selection_maps=200,
                                      rounds=3, states=1000, rollouts=4))
    return Overrides(dict(config.hyper_parameters)).apply(RIL, ril)


def check_memory(world: World, config: CompareConfig, group: int | None = None, processes: int | None = None
                 ) -> None:
    """Refuse, in one line, a comparison whose largest learner (its seeds trained together: `group`, by default
    the largest of `seed_groups`) and the test maps would not fit in memory with `processes` such groups at a time
    (default: its workers); checked before anything is written."""
    ril = ril_config(config)
    workers = processes or min(config.seeds, config.workers or cores())
    group = group or len(seed_groups(config.seeds, workers)[0])
    runs = []
    for name in config.trained:
        settings = matched_config(name, ril, config.hyper_parameters)
        one = needs.training_needs(registry.get(name), world, settings, num_demos=config.num_demos)
        runs.append(needs.together(one, group) if registry.get(name).train_group is not None else one)
    peak = needs.heaviest(*runs)
    require_memory([*peak, *needs.played_need(world, config.test_maps, 2, "--test-maps")],
                   f"compare over {config.seeds} seed(s)", processes=workers)


def matched_config(name: str, ril, hyper_parameters: dict[str, dict] | None = None) -> object:
    """The config of `name` in a comparison whose RIL config is `ril`: the same DQN and BC, so equal budgets; then
    the comparison's hyper-parameters for it (its own section's, and its parts')."""
    return Overrides(dict(hyper_parameters or {})).apply(name, registry.get(name).config_type.matched(ril))


def train_learners(world: World, config: CompareConfig, seeds: tuple[int, ...],
                   given: dict[int, dict[str, object]] | None = None, reporter: Reporter | None = None
                   ) -> tuple[dict[int, dict[str, object]], dict[int, dict[str, float]]]:
    """Every learner of `config.trained` not in `given`, trained for each of `seeds` on that seed's demonstrations,
    the seeds of a learner together where it can be (each as it would be alone); per seed, the policies and each
    one's training seconds (its share of a group's). The suite calls this too. `given`: per seed, policies already
    trained in the same environment (the suite's demonstration-free learners, shared by worlds that differ in
    their demonstrator), which the others reuse as if trained here; they are returned with the rest, without
    seconds. `reporter`: told each learner as it starts, and its episodes as they go (`experiments.progress`)."""
    torch.set_num_threads(1)
    ril = ril_config(config)
    policies = {seed: dict((given or {}).get(seed, {})) for seed in seeds}
    seconds: dict[int, dict[str, float]] = {seed: {} for seed in seeds}
    to_train = [name for name in config.trained if any(name not in policies[seed] for seed in seeds)]
    needs_demos = any(registry.get(name).demonstrations for name in to_train)
    demos = {seed: collect(world, config.num_demos, seed=seed) if needs_demos else None for seed in seeds}
    # An algorithm that reuses others (RIL: the seed's IL and, in the paper variant, RL; JSRL: IL as its guide;
    # DAgger: IL, and RIL's label counts) starts from them: its extra cost is its own work, which the report lists.
    for name in to_train:
        entry = registry.get(name)
        missing = tuple(seed for seed in seeds if name not in policies[seed])
        clock = time.perf_counter()
        settings = matched_config(name, ril, config.hyper_parameters)
        budget = settings.run_dqn.episodes if entry.online else None
        if reporter is not None:
            reporter.learner(entry.label, budget)
        trained = train_group(name, world, list(missing), algo_config=settings,
                              demos=[demos[seed] for seed in missing] if entry.demonstrations else None,
                              parts=[{part: policies[seed][part] for part in entry.reuses if part in policies[seed]}
                                     for seed in missing],
                              callbacks=_reporting(reporter, missing) if entry.online else None)
        share = (time.perf_counter() - clock) / len(missing)
        for seed, policy in zip(missing, trained, strict=True):
            policies[seed][name] = policy
            seconds[seed][name] = share
    return policies, seconds


def _reporting(reporter: Reporter | None, seeds: tuple[int, ...]) -> list | None:
    """Training callbacks that tell `reporter` the episodes of the group's slowest seed."""
    if reporter is None:
        return None
    done = dict.fromkeys(seeds, 0)

    def make(seed: int):
        def callback(log) -> None:
            done[seed] = log.episodes
            reporter.episodes(min(done.values()))
        return callback

    return [make(seed) for seed in seeds]


def run_seeds(world: World, config: CompareConfig, seeds: tuple[int, ...], runs_dir: str | None,
              reporter: Reporter | None = None) -> list[dict]:
    """Train every learner of the registry for a group of seeds and evaluate them on the test maps (runs in a
    worker process); one row per seed."""
    start = time.perf_counter()
    trained, seconds = train_learners(world, config, seeds, reporter=reporter)
    if reporter is not None:
        reporter.learner("evaluating on the test maps", None)
    return [_seed_row(world, config, seed, trained[seed], seconds[seed], runs_dir,
                      (time.perf_counter() - start) / len(seeds)) for seed in seeds]


def _seed_row(world: World, config: CompareConfig, seed: int, policies: dict[str, object], seconds: dict[str, float],
              runs_dir: str | None, training: float) -> dict:
    """One seed's evaluation on the test maps, its ablations and gate study, and its run directories."""
    start = time.perf_counter()
    maps = world.seeds.test(config.test_maps)
    extra, ril = {}, policies.get(RIL)
    if ril is not None:  # where RIL's gain comes from: its fine-tuned parts alone, and its mixture at w = 0.5
        even = IntegratedPolicy(ril.rl, ril.il, ril.gate, ril.temperature, fixed_weight=0.5)
        extra = {"ril_rl_part": ril.rl, "ril_il_part": ril.il, "ril_fixed_0.5": even}
    # Every policy's per-map outcomes are kept: the report's paired comparisons use them (the maps are shared).
    episodes = {name: run_episodes(policy, world, maps) for name, policy in {**policies, **extra}.items()}
    gate_details: dict = {}
    for name in registry.integrations_with_parts():  # parts of its own: those alone, w = 0.5, their oracle
        if name in policies:
            clock = time.perf_counter()
            studied, details = gate_study.parts_extras(policies[name], name, world, maps, config.gate_study, seed)
            episodes |= studied
            gate_details |= details
            seconds[f"{name}_parts"] = time.perf_counter() - clock
    if ril is not None:
        clock = time.perf_counter()
        studied, details = gate_study.seed_extras(ril, world, maps, config.gate_study, seed)
        gate_details |= details
        episodes |= studied
        seconds["gate_study"] = time.perf_counter() - clock
    studied_maps = maps[:gate_study.ANALYSIS_MAPS]  # every integration's choice by crowding (GridNav only)
    switches = {name: switching.switching(policies[name], world, studied_maps)
                for name in registry.integrations() if name in policies}
    metrics = {name: episodes[name].summary().to_dict() for name in policies}
    ablations = {name: episodes[name].summary().to_dict() for name in episodes if name not in policies}
    if runs_dir is not None:
        (Path(runs_dir) / f"seed{seed}").mkdir(parents=True, exist_ok=True)
        for name, policy in policies.items():
            policy.save(Path(runs_dir) / f"seed{seed}" / name)
    seconds["total"] = training + time.perf_counter() - start
    row = {"seed": seed, "metrics": metrics, "ablations": ablations, "seconds": seconds,
           "outcomes": {name: outcomes.to_dict() for name, outcomes in episodes.items()}}
    if ril is not None:
        row |= {"validation": ril.metrics["validation_after"], "validation_before": ril.metrics["validation_before"],
                "rl_fine_tune_kept": bool(ril.metrics["fine_tune"].get("kept", False)),
                "dagger_transitions": ril.metrics["dagger_transitions"],
                "gate_kept": ril.metrics["gate_training"]["kept"]}
    row |= gate_details
    row["switching"] = {name: found.to_dict() for name, found in switches.items() if found is not None}
    for policy in policies.values():  # DAgger's labels per round, matched to RIL's
        if "dagger_labels" in getattr(policy, "metrics", {}):
            row["dagger_labels"] = policy.metrics["dagger_labels"]
    return row


def warm_up(world: World) -> None:
    """The expert and a random policy on two test maps, the results dropped: compiles the world's Numba kernels
    (or loads them from Numba's cache) in this process before any seed starts, so the workers spawned next load
    them from the cache instead of each compiling them (docs/BENCHMARKS.md, "Startup")."""
    maps = world.seeds.test(2)
    expert = world.expert()
    if expert is not None:
        evaluate(expert, world, maps)
    evaluate(RandomPolicy(0, world.n_actions), world, maps)


def run_compare(world: World, config: CompareConfig, out_dir: str | Path,
                progress: Callable[[dict], None] | None = None, board: Board | None = None) -> dict:
    """Run the comparison; writes the run directories under `out_dir/runs` and returns the JSON document.
    `board`: where the workers' live progress lines go (`experiments.progress`)."""
    start = time.perf_counter()
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    workers = min(config.seeds, config.workers or cores())
    per_seed: list[dict] = []
    tasks = [(world, config, group, str(runs_dir), None if board is None else board.reporter(_seeds_label(group)))
             for group in seed_groups(config.seeds, workers)]

    def gather(rows: list[dict]) -> None:
        for row in rows:
            per_seed.append(row)
            if progress is not None:
                progress(row)

    warm_up(world)
    run_tasks(run_seeds, tasks, gather, "process", workers)
    per_seed.sort(key=lambda row: row["seed"])

    maps = world.seeds.test(config.test_maps)
    references = {}
    expert = world.planner()
    if expert is not None:
        references["expert"] = [evaluate(expert, world, maps).to_dict()]
    references["random"] = [evaluate(RandomPolicy(seed, world.n_actions), world, maps).to_dict()
                            for seed in range(config.seeds)]
    ril = ril_config(config)
    return {
        **statistics(per_seed, references),
        "config": {"world": world.to_dict(), "compare": asdict(config), RIL: ril.to_dict(),
                   "workers": workers, "rilnav": __version__},
        "per_seed": per_seed,
        "seconds": time.perf_counter() - start,
    }


def _seeds_label(seeds: tuple[int, ...]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"


def statistics(per_seed: list[dict], references: dict[str, list[dict]]) -> dict:
    """`results` (every learner and reference: mean and t-interval over seeds per metric), `ablations` (the
    same for RIL's parts) and `paired` (the comparisons of `compared_pairs` on the per-map outcomes)."""
    trained = tuple(name for name in registry.learners() if name in per_seed[0]["metrics"])
    by_algo = {**{name: [row["metrics"][name] for row in per_seed] for name in trained}, **references}
    played = per_seed[0].get("ablations", {})
    ablations = [name for name in (*ABLATIONS, gate_study.OTHER_METHOD, gate_study.ORACLE) if name in played]
    ablations += [name for name in played if name not in ablations]  # those of RIL over other parts
    document = {
        "results": {name: {key: summarise([m[key] for m in rows], metric_bounds(key)) for key in compare_report.METRICS}
                    for name, rows in by_algo.items()},
        "ablations": {name: {key: summarise([row["ablations"][name][key] for row in per_seed],
                                           metric_bounds(key))
                             for key in compare_report.METRICS} for name in ablations},
        "paired": [compare_pair(subject, other, [row["outcomes"][subject] for row in per_seed],
                                [row["outcomes"][other] for row in per_seed]).to_dict()
                   for subject, other in compared_pairs(trained)],
    }
    if RIL in trained:
        document["gate"] = gate_study.summary(per_seed, document["results"], document["ablations"])
    switched = [name for name in registry.integrations() if name in per_seed[0].get("switching", {})]
    if switched:
        document["switching"] = {name: switching.summary([row["switching"][name] for row in per_seed])
                                 for name in switched}
        oracles = {name: switching.oracle_shares([row[key] for row in per_seed if key in row])
                   for name, key in _oracle_logs(switched).items()}
        document["switching_oracle"] = {name: shares for name, shares in oracles.items() if shares}
    with_parts = [name for name in registry.integrations_with_parts() if name in trained]
    if with_parts:
        document["gates_of_parts"] = {name: gate_study.parts_summary(per_seed, document["results"],
                                                                     document["ablations"], name)
                                      for name in with_parts}
    return document


def _oracle_logs(integrations: list[str]) -> dict[str, str]:
    """Each integration's key of the oracle log between its parts in a seed's row: RIL's own parts for RIL and the
    learners over a RIL run (`gate_study`'s "oracle"), its own for a RIL over other parts."""
    own = registry.integrations_with_parts()
    return {name: gate_study.part_key(name, "oracle") if name in own else "oracle" for name in integrations}


def write_outputs(document: dict, out_dir: str | Path, json_path: str | Path | None = None) -> dict[str, Path]:
    """compare.json (and `json_path`), compare.md, compare.png, and for RIL seed 0 on test map 0 ril.gif and
    gate_map.png (the gate's w where the agent went; GridNav only)."""
    out_dir = Path(out_dir)
    paths = {"json": out_dir / "compare.json", "markdown": out_dir / "compare.md",
             "chart": out_dir / "compare.png", "gif": out_dir / "ril.gif"}
    text = json.dumps(document, indent=2, allow_nan=False) + "\n"
    for path in {paths["json"], Path(json_path) if json_path else paths["json"]}:
        with atomic_write(path) as file:
            file.write(text.encode())
    compare_report.bar_chart(paths["chart"], document["results"])
    ril_run = out_dir / "runs" / "seed0" / RIL
    if not ril_run.is_dir() or not _ril_gif(ril_run, paths["gif"]):  # (no RIL in `--algos`, or a world not drawn)
        del paths["gif"]
    if ril_run.is_dir() and _gate_map(ril_run, out_dir / "gate_map.png"):
        paths["gate_map"] = out_dir / "gate_map.png"
    compare_report.write_markdown(paths["markdown"], document["results"],
                                  title="rilnav compare: RIL and the other learners",
                                  config=document["config"], notes=report_notes(document),
                                  chart=paths["chart"].name, gif=paths["gif"].name if "gif" in paths else None,
                                  gate_map=paths["gate_map"].name if "gate_map" in paths else None,
                                  ablations=document.get("ablations"), paired=document.get("paired"))
    return paths


def _gate_map(run_dir: Path, path: Path) -> bool:
    """The gate's w over the map of test map 0 for RIL seed 0 (False, and none written, outside GridNav)."""
    policy = load(run_dir)
    if not isinstance(policy.world, GridNavWorld):
        return False
    gate_map_figure(path, policy, policy.world, int(policy.world.seeds.test(1)[0]))
    return True


def report_notes(document: dict) -> list[str]:
    """What the table alone does not say: budgets, RIL's extra validation work, the gate's validation scores."""
    config, per_seed = document["config"], document["per_seed"]
    ril = config[RIL]
    compare = config["compare"]
    trained = [name for name in registry.learners() if name in per_seed[0]["metrics"]]
    notes = [f"Budgets per seed: RL {compare['episodes']} training episodes; IL {compare['num_demos']} expert "
             "demonstrations."]
    if RIL in trained:
        notes[0] += (
            f" RIL ({ril['variant']} variant) the same two, plus validation-map work: RL fine-tuning for "
            f"{ril['fine_tune_episodes']} episodes (kept only if it raised the validation return: kept on "
            f"{sum(row['rl_fine_tune_kept'] for row in per_seed)} of {len(per_seed)} seeds), {ril['dagger_rounds']} "
            f"DAgger round(s) of {ril['dagger_maps']} maps labelled by the expert, and the gate's training.")
    shared = [registry.get(name).label for name in trained if name != RIL and registry.get(name).online
              and registry.get(name).demonstrations]
    if shared:
        notes.append(f"{', '.join(shared)}: the same DQN settings and "
                     f"{compare['episodes']} training episodes as RL, and the same {compare['num_demos']} "
                     "demonstrations as IL (JSRL's guide is the seed's IL policy; DQfD adds pre-training updates on "
                     "the demonstrations).")
    if any("dagger_labels" in row for row in per_seed):
        labels = [sum(row.get("dagger_labels", [])) for row in per_seed]
        notes.append(f"DAgger: the seed's IL policy, then as many expert labels as RIL's IL part got in its DAgger "
                     f"rounds (per seed: {', '.join(map(str, labels))}).")
    notes.append(f"Test maps: the same {compare['test_maps']} fixed maps for every policy; wall time "
                 f"{document['seconds']:.0f} s with {config['workers']} worker process(es).")
    if "gate" in document:
        notes += gate_study.lines(document["gate"])
    for name, gate in document.get("gates_of_parts", {}).items():
        notes += gate_study.parts_lines(name, registry.get(name).label, gate)
    notes += switching.lines(document, {name: registry.get(name).label for name in registry.names()})
    for row in per_seed if RIL in trained else ():
        val = row["validation"]
        shown = ", ".join(f"{name} {val[name]['success_rate']:.3f}/{val[name]['average_reward']:.3f}"
                          for name in REFERENCES)
        notes.append(f"Seed {row['seed']} validation (success/return, after fine-tuning): {shown}; kept gate: "
                     f"{row['gate_kept']} (untrained means w = 0.5 everywhere).")
    return notes


class _Frames:
    """Recorder of the rollout loop: a picture of env 0 before its first step and after each."""

    def __init__(self, world: World) -> None:
        self.world, self.frames = world, []

    def before_step(self, batch, rows: np.ndarray, actions: np.ndarray) -> None:
        if not self.frames:
            self.frames.append(self.world.frame(batch, 0))

    def after_step(self, batch, rows: np.ndarray, outcome, ended: np.ndarray) -> None:
        self.frames.append(self.world.frame(batch, 0))


def _ril_gif(run_dir: Path, path: Path) -> bool:
    """A GIF of the run's policy on test map 0 (False, and none written, for a world that cannot draw)."""
    policy = load(run_dir)
    world = policy.world
    frames = _Frames(world)
    rollout(world, world.seeds.test(1), policy_choice(policy), frames)
    if any(frame is None for frame in frames.frames):
        return False
    save_gif(frames.frames, path, fps=6)
    return True
