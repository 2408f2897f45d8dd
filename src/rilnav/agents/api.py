"""`rilnav.train(algo, world, ...)`: one entry point for every registered algorithm; the CLI is a thin layer
over it. The world is a `GridNavConfig`, a `World`, or a registered Gymnasium env id."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from rilnav.agents import registry
from rilnav.agents.limits import check_training
from rilnav.agents.registry import TrainRequest
from rilnav.agents.ril import train_ril_policy
from rilnav.agents.rl import DQNRun, TrainingLog, dqn_metrics, with_budget
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig
from rilnav.worlds import World, WorldError, as_world

__all__ = ["DEFAULT_NUM_DEMOS", "dqn_metrics", "resolve_device", "train", "train_ril_policy", "with_budget"]

DEFAULT_NUM_DEMOS = 2000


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
    if entry.check_world is not None:
        entry.check_world(world)
    torch_device = resolve_device(device)
    settings = entry.with_budgets(algo_config if algo_config is not None else entry.config_type(), episodes,
                                  iterations)
    if run is None:  # (a resumed run holds its memory already)
        check_training(entry, world, settings, demos, num_demos)
    if entry.demonstrations:
        demos = demonstrations(world, demos, DEFAULT_NUM_DEMOS if num_demos is None else num_demos, seed)
    return entry.train(TrainRequest(world, settings, seed, torch_device, iterations=iterations, demos=demos,
                                    callback=callback, on_step=on_step, run=run, on_phase=on_phase,
                                    parts=dict(parts or {})))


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
        from rilnav.expert.collect import collect_demonstrations

        if world.demonstrations is None:
            world.require_expert("collecting demonstrations")
        return collect_demonstrations(world, num_demos, seed=seed)
    if demos.world.environment() != world.environment():
        raise ValueError("the demonstrations were recorded in another world than the one given")
    return demos
