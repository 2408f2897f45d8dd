"""`rilnav.train(algo, config, ...)`: one entry point for every algorithm; the CLI is a thin layer over it."""

from __future__ import annotations

from collections.abc import Callable

import torch

from rilnav.agents.il import BCConfig, accuracy, train_bc
from rilnav.agents.policies import ALGOS, BCPolicy, DQNPolicy, TablePolicy
from rilnav.agents.qtable import QTableConfig, train_qtable
from rilnav.agents.rl import DQNConfig, TrainingLog, train_dqn
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig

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
          demos: Demonstrations | None = None, num_demos: int = DEFAULT_NUM_DEMOS, seed: int = 0,
          device: str = "cpu", algo_config: DQNConfig | BCConfig | QTableConfig | None = None,
          callback: Callable[[TrainingLog], bool | None] | None = None) -> DQNPolicy | BCPolicy | TablePolicy:
    """Train `algo` ("rl", "il" or "qtable") in world `config`; returns a policy with `act`, `save`, `load`.

    rl: budgets `episodes` and/or `iterations` (gradient updates). il: `demos`, or `num_demos` expert episodes
    collected on training maps of dataset `seed`; `iterations` caps the gradient updates. qtable: `episodes`.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is unknown: allowed {', '.join(ALGOS)}")
    torch_device = resolve_device(device)
    if algo == "rl":
        dqn = algo_config if isinstance(algo_config, DQNConfig) else DQNConfig()
        if episodes is not None or iterations is not None:
            dqn = DQNConfig(**{**dqn.to_dict(), "episodes": episodes, "iterations": iterations})
        network, log = train_dqn(config, dqn, seed=seed, device=torch_device, callback=callback)
        metrics = {"episodes": log.episodes, "transitions": log.transitions, "updates": log.updates,
                   "training_success_rate": log.successes / max(log.episodes, 1), "final_loss": log.last_loss,
                   "seconds": log.seconds}
        return DQNPolicy(network, config, dqn.to_dict(), seed, metrics, device=torch_device)
    if algo == "il":
        bc = algo_config if isinstance(algo_config, BCConfig) else BCConfig()
        if demos is None:
            from rilnav.expert.collect import collect_demonstrations

            demos = collect_demonstrations(config, num_demos, seed=seed)
        elif demos.config != config:
            raise ValueError("the demonstrations were recorded in another world than the one given")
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
