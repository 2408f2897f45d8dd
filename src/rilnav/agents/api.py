"""`rilnav.train(algo, config, ...)`: one entry point for every algorithm; the CLI is a thin layer over it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import torch

from rilnav.agents.il import BCConfig, accuracy, train_bc
from rilnav.agents.policies import ALGOS, BCPolicy, DQNPolicy, RILPolicy, TablePolicy
from rilnav.agents.qtable import QTableConfig, train_qtable
from rilnav.agents.ril import RILConfig, train_ril
from rilnav.agents.rl import DQNConfig, DQNRun, TrainingLog, train_dqn
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig
from rilnav.seeds import MAX_DATASET_SEED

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


def train(algo: str, config: GridNavConfig, *, episodes: int | None = None, iterations: int | None = None,
          demos: Demonstrations | None = None, num_demos: int | None = None, seed: int = 0,
          device: str = "cpu", algo_config: DQNConfig | BCConfig | RILConfig | QTableConfig | None = None,
          callback: Callable[[TrainingLog], bool | None] | None = None,
          on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
          on_phase: Callable[[str], None] | None = None,
          ) -> DQNPolicy | BCPolicy | RILPolicy | TablePolicy:
    """Train `algo` ("rl", "il", "ril" or "qtable") in world `config`; returns a policy with `act`, `save`, `load`.

    rl: budgets `episodes` and/or `iterations` (gradient updates). il: `demos`, or `num_demos` expert episodes
    (default 2,000) collected on training maps of dataset `seed`; `iterations` caps the gradient updates. ril:
    both (its RL part takes `episodes`/`iterations`, its IL part the demonstrations). qtable: `episodes`.
    `algo_config` is the algorithm's own config (DQNConfig, BCConfig, RILConfig, QTableConfig). An argument
    that does not apply to `algo`, or a bad value, raises `ValueError` naming it.
    rl and ril (its RL part): `on_step(run)` sees the DQN run's state after every collected batch
    (`training_checkpoint.Checkpointer` writes checkpoints from it), and `run` resumes a run restored by
    `training_checkpoint.load_checkpoint`; ril: `on_phase(name)` as each of its phases starts.
    """
    _check_arguments(algo, config, episodes, iterations, demos, num_demos, seed, algo_config)
    num_demos = DEFAULT_NUM_DEMOS if num_demos is None else num_demos
    torch_device = resolve_device(device)
    if algo not in ("rl", "ril") and (on_step is not None or run is not None):
        raise ValueError("checkpointing and resuming (on_step, run) apply to rl and ril only")
    if algo == "rl":
        dqn = with_budget(algo_config if isinstance(algo_config, DQNConfig) else DQNConfig(), episodes, iterations)
        network, log = train_dqn(config, dqn, seed=seed, device=torch_device, callback=callback, run=run,
                                 on_step=on_step)
        return DQNPolicy(network, config, dqn.to_dict(), seed, dqn_metrics(log), device=torch_device)
    if algo in ("il", "ril"):
        demos = _demonstrations(config, demos, num_demos, seed)
    if algo == "ril":
        ril = algo_config if isinstance(algo_config, RILConfig) else RILConfig()
        ril = replace(ril, dqn=with_budget(ril.dqn, episodes, iterations))
        return train_ril_policy(config, ril, demos, seed, torch_device, callback=callback, on_step=on_step, run=run,
                                on_phase=on_phase)
    if algo == "il":
        bc = algo_config if isinstance(algo_config, BCConfig) else BCConfig()
        network, log = train_bc(demos, bc, seed=seed, device=torch_device, max_updates=iterations)
        metrics = {"demonstrations": demos.n_episodes, "transitions": demos.n_transitions,
                   "epochs": len(log.train_loss), "best_epoch": log.best_epoch,
                   "validation_accuracy": max(log.validation_accuracy, default=float("nan")),
                   "train_accuracy": accuracy(network, demos.observations, demos.actions, torch_device),
                   "samples_per_second": log.samples_seen / max(log.seconds, 1e-9), "seconds": log.seconds}
        return BCPolicy(network, config, bc.to_dict(), seed, metrics, device=torch_device)
    table_config = algo_config if isinstance(algo_config, QTableConfig) else QTableConfig()
    if episodes is not None:
        table_config = QTableConfig(**{**table_config.to_dict(), "episodes": episodes})
    table = train_qtable(config, table_config, seed=seed)
    return TablePolicy(table, config, table_config.to_dict(), seed, {"episodes": table_config.episodes})


ALGO_CONFIGS = {"rl": DQNConfig, "il": BCConfig, "ril": RILConfig, "qtable": QTableConfig}
"""The config type each algorithm takes as `algo_config`."""


def _check_arguments(algo: str, config: GridNavConfig, episodes: int | None, iterations: int | None,
                     demos: Demonstrations | None, num_demos: int | None, seed: int, algo_config: object) -> None:
    """`train`'s arguments: the right types, in range, and only those that apply to `algo`."""
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is unknown: allowed {', '.join(ALGOS)}")
    if not isinstance(config, GridNavConfig):
        raise ValueError(f"config must be a GridNavConfig, got {type(config).__name__}")
    expected = ALGO_CONFIGS[algo]
    if algo_config is not None and not isinstance(algo_config, expected):
        raise ValueError(f"algo_config for {algo} must be a {expected.__name__}, got {type(algo_config).__name__}")
    for name, value in (("episodes", episodes), ("iterations", iterations), ("num_demos", num_demos)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name}={value!r} must be an integer >= 1 or None")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_DATASET_SEED:
        raise ValueError(f"seed={seed!r} is out of range: allowed integers 0..{MAX_DATASET_SEED}")
    if demos is not None and not isinstance(demos, Demonstrations):
        raise ValueError(f"demos must be Demonstrations (rilnav.demos.load reads a file), got {type(demos).__name__}")
    not_applying = {"il": ("episodes",), "qtable": ("iterations", "demos", "num_demos"), "rl": ("demos", "num_demos"),
                    "ril": ()}[algo]
    given = {"episodes": episodes, "iterations": iterations, "demos": demos, "num_demos": num_demos}
    for name in not_applying:
        if given[name] is not None:
            raise ValueError(f"{name} does not apply to {algo}")
    if demos is not None and num_demos is not None:
        raise ValueError("give demos or num_demos, not both")


def with_budget(dqn: DQNConfig, episodes: int | None, iterations: int | None) -> DQNConfig:
    """`dqn` with these budgets (both None: `dqn` as it is)."""
    if episodes is None and iterations is None:
        return dqn
    return DQNConfig(**{**dqn.to_dict(), "episodes": episodes, "iterations": iterations})


def _demonstrations(config: GridNavConfig, demos: Demonstrations | None, num_demos: int, seed: int) -> Demonstrations:
    if demos is None:
        from rilnav.expert.collect import collect_demonstrations

        return collect_demonstrations(config, num_demos, seed=seed)
    if demos.config != config:
        raise ValueError("the demonstrations were recorded in another world than the one given")
    return demos


def dqn_metrics(log: TrainingLog) -> dict:
    """The training figures a DQN run directory's metrics.json holds."""
    return {"episodes": log.episodes, "transitions": log.transitions, "updates": log.updates,
            "training_success_rate": log.successes / max(log.episodes, 1), "final_loss": log.last_loss,
            "seconds": log.seconds}


def train_ril_policy(config: GridNavConfig, ril: RILConfig, demos: Demonstrations, seed: int,
                     device: torch.device, callback: Callable[[TrainingLog], bool | None] | None = None,
                     rl: DQNPolicy | None = None, il: BCPolicy | None = None, *,
                     on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
                     on_phase: Callable[[str], None] | None = None) -> RILPolicy:
    """RIL (Alg. 4) as a saveable policy; `rl`/`il` reuse already trained baselines as its starting parts.
    `on_step`, `run`, `on_phase`: checkpoint hooks (see `train_ril`)."""
    def make_rl(network: torch.nn.Module) -> DQNPolicy:
        return DQNPolicy(network, config, ril.dqn.to_dict(), seed, device=device)

    def make_il(network: torch.nn.Module) -> BCPolicy:
        return BCPolicy(network, config, ril.bc.to_dict(), seed, device=device)

    parts, log = train_ril(config, ril, demos, seed, make_rl, make_il, device=device, rl=rl, il=il,
                           callback=callback, on_step=on_step, run=run, on_phase=on_phase)
    metrics = {"variant": ril.variant, "demonstrations": demos.n_episodes, "seconds": log.seconds,
               "rl": log.rl,
               "fine_tune": log.fine_tune, "dagger_transitions": log.dagger_transitions,
               "validation_before": log.validation_before,
               "validation_after": log.gate["references"],
               "gate_training": {key: log.gate[key] for key in ("mean_return", "best_return", "selection_return",
                                                                 "kept", "seconds")}}
    return RILPolicy(parts.rl, parts.il, parts.gate, config, ril.to_dict(), seed, metrics)
