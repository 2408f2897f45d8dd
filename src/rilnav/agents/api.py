"""`rilnav.train(algo, world, ...)` and `rilnav.load(run_dir)`: one entry point for every registered algorithm;
the CLI is a thin layer over it. The world is a `GridNavConfig`, a `World`, or a registered Gymnasium env id,
turned into a `World` here, once: everything below takes a `World`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from rilnav.agents import registry
from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.entry import DEFAULT_NUM_DEMOS, TrainRequest
from rilnav.agents.base.needs import check_group_training, check_training
from rilnav.agents.dqn.dqn import DQNRun, Snapshots, TrainingLog
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import collect
from rilnav.worlds import World, WorldError, as_world

__all__ = ["DEFAULT_NUM_DEMOS", "load", "resolve_device", "train", "train_group"]


def resolve_device(device: str) -> torch.device:
    """"auto" takes a GPU when there is one; "cuda" without one is an error, not a silent fallback."""
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"device={device!r} is unknown: allowed auto, cpu, cuda")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device=cuda was asked for but no CUDA GPU is available")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def train(algo: str, world: World | GridNavConfig | str, *, episodes: int | None = None,
          iterations: int | None = None, demos: Demonstrations | None = None, num_demos: int | None = None,
          seed: int = 0, device: str = "cpu", algo_config: Any = None,
          callback: Callable[[TrainingLog], bool | None] | None = None,
          on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
          on_phase: Callable[[str], None] | None = None, parts: dict[str, Any] | None = None) -> Any:
    """Train a registered algorithm (`rilnav.agents.registry`: rl, il, ril, qtable, ...) in a world; returns a
    policy with `act`, `save`, `load`.

    Budgets: `episodes` and/or `iterations` (gradient updates), as the algorithm takes them. Algorithms that
    learn from demonstrations take `demos`, or `num_demos` episodes (default 2,000) collected from the world's
    expert on training maps of dataset `seed`. `algo_config` is the algorithm's own config (DQNConfig,
    BCConfig, RILConfig, QTableConfig). An argument that does not apply to `algo`, or a bad value, raises
    `ValueError` naming it. Online learners (rl, ril): `callback(log)` after every collected batch (False
    stops), `on_step(run)` sees the DQN run's state (`training_checkpoint.Checkpointer` writes checkpoints
    from it), `run` resumes a run restored by `training_checkpoint.load_checkpoint`; ril: `on_phase(name)` as
    each of its phases starts. `parts`: policies of the algorithms the entry `reuses` (RIL: "rl", "il"),
    already trained with the same budgets, to start from.
    """
    entry = registry.get(algo) if isinstance(algo, str) else registry.get(repr(algo))
    world = _world(world)
    _check_values(entry, episodes, iterations, demos, num_demos, seed, algo_config)
    registry.check_applicable(algo, {"episodes": episodes is not None, "iterations": iterations is not None,
                                     "demos": demos is not None, "num_demos": num_demos is not None,
                                     "on_step": on_step is not None, "run": run is not None})
    if demos is not None and num_demos is not None:
        raise ValueError("give demos or num_demos, not both")
    unknown = sorted(set(parts or {}) - set(entry.reuses))
    if unknown:
        raise ValueError(f"parts {', '.join(unknown)} do not apply to {algo} (it reuses "
                         f"{', '.join(entry.reuses) or 'none'})")
    settings = (algo_config if algo_config is not None else entry.config_type()).with_budgets(episodes, iterations)
    settings.check_world(world)
    torch_device = resolve_device(device)
    if run is None:  # (a resumed run holds its memory already)
        check_training(entry, world, settings, demos, num_demos)
    if entry.demonstrations:
        demos = demonstrations(world, demos, DEFAULT_NUM_DEMOS if num_demos is None else num_demos, seed)
    return entry.train(TrainRequest(world, settings, seed, torch_device, iterations=iterations, demos=demos,
                                    callback=callback, on_step=on_step, run=run, on_phase=on_phase,
                                    parts=dict(parts or {})))


def train_group(algo: str, world: World | GridNavConfig | str, seeds: list[int], *, episodes: int | None = None,
                iterations: int | None = None, demos: list[Demonstrations] | None = None,
                num_demos: int | None = None, device: str = "cpu", algo_config: Any = None,
                parts: list[dict[str, Any]] | None = None,
                callbacks: list[Callable[[TrainingLog], bool | None]] | None = None,
                snapshots: list[Snapshots] | None = None) -> list[Any]:
    """`train` for several seeds of one algorithm, with the same arguments (`demos` and `parts`: one per seed):
    trained together where the algorithm can (its entry's `train_group`: the DQN family, each seed as it would be
    alone), else one after the other. `callbacks`: one per seed, as `train`'s `callback` (online learners).
    `snapshots`: one per seed, each filled with that seed's network on the way (a learning curve from one run;
    the DQN family only).
    Returns their policies in the order of `seeds`."""
    entry = registry.get(algo) if isinstance(algo, str) else registry.get(repr(algo))
    seeds = list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds={seeds!r} must be distinct seeds, at least one")
    for name, given in (("demos", demos), ("parts", parts), ("callbacks", callbacks), ("snapshots", snapshots)):
        if given is not None and len(given) != len(seeds):
            raise ValueError(f"{name} has {len(given)} entries for {len(seeds)} seeds")
    if snapshots is not None and not registry.is_dqn_family(entry):
        raise ValueError(f"snapshots apply to the DQN family ({', '.join(registry.dqn_family())}), not {entry.name}")
    demos = demos or [None] * len(seeds)
    parts = parts or [None] * len(seeds)
    callbacks = callbacks or [None] * len(seeds)
    snapshots = snapshots or [None] * len(seeds)
    if entry.train_group is None:
        return [train(algo, world, episodes=episodes, iterations=iterations, demos=d, num_demos=num_demos, seed=s,
                      device=device, algo_config=algo_config, parts=p, callback=c)
                for s, d, p, c in zip(seeds, demos, parts, callbacks, strict=True)]
    world = _world(world)
    settings = (algo_config if algo_config is not None else entry.config_type()).with_budgets(episodes, iterations)
    settings.check_world(world)
    for seed, given in zip(seeds, demos, strict=True):
        _check_values(entry, episodes, iterations, given, num_demos, seed, algo_config)
        registry.check_applicable(algo, {"episodes": episodes is not None, "iterations": iterations is not None,
                                         "demos": given is not None, "num_demos": num_demos is not None})
    check_group_training(entry, world, settings, demos, num_demos)
    torch_device = resolve_device(device)
    requests = []
    for seed, given, reused, callback, taken in zip(seeds, demos, parts, callbacks, snapshots, strict=True):
        if entry.demonstrations:
            given = demonstrations(world, given, DEFAULT_NUM_DEMOS if num_demos is None else num_demos, seed)
        requests.append(TrainRequest(world, settings, seed, torch_device, iterations=iterations, demos=given,
                                     parts=dict(reused or {}), callback=callback, snapshots=taken))
    return entry.train_group(requests)


def _world(world: object) -> World:
    try:
        return as_world(world)
    except WorldError as error:
        raise ValueError(f"world {error}") from None


def _check_values(entry: registry.Algorithm, episodes: int | None, iterations: int | None,
                  demos: Demonstrations | None, num_demos: int | None, seed: int, algo_config: object) -> None:
    """`train`'s arguments: the right types and in range (which apply to the algorithm: the registry)."""
    if algo_config is not None and not isinstance(algo_config, entry.config_type):
        raise ValueError(f"algo_config for {entry.name} must be a {entry.config_type.__name__}, got "
                         f"{type(algo_config).__name__}")
    for name, value in (("episodes", episodes), ("iterations", iterations), ("num_demos", num_demos)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name}={value!r} must be an integer >= 1 or None")
    top = World.seeds.max_dataset_seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= top:
        raise ValueError(f"seed={seed!r} is out of range: allowed integers 0..{top}")
    if demos is not None and not isinstance(demos, Demonstrations):
        raise ValueError(f"demos must be Demonstrations (rilnav.demos.load reads a file), got {type(demos).__name__}")


def demonstrations(world: World, demos: Demonstrations | None, num_demos: int, seed: int) -> Demonstrations:
    """The given demonstrations (checked to be of `world`'s environment), or `num_demos` collected from its expert
    (or taken from its demonstrations file)."""
    if demos is None:
        if world.demonstrations is None:
            world.require_expert("collecting demonstrations")
        return collect(world, num_demos, seed=seed)
    if demos.world.environment() != world.environment():
        raise ValueError("the demonstrations were recorded in another world than the one given")
    return demos


def load(run_dir: str | Path, device: str | torch.device = "cpu") -> Any:
    """The policy saved in `run_dir`, of whichever registered algorithm; raises `CheckpointError` naming what
    is wrong."""
    meta, world, tensors = runs.load_run(run_dir)
    where = Path(run_dir) / runs.WEIGHTS_FILE
    metrics = runs.read_metrics(run_dir)
    algo = meta["algo"]
    if algo not in registry.names():
        raise runs.CheckpointError(f"{Path(run_dir) / runs.CONFIG_FILE}: unknown algo {algo!r} "
                                   f"(allowed {', '.join(registry.names())})")
    return registry.get(algo).policy_type.from_run(meta, world, tensors, metrics, where, device)
