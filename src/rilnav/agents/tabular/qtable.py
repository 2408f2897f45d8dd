"""Tabular Q-learning (the paper's Alg. 1 literally: Q initialised to zero, Q(s,a) += alpha (r + gamma
max_a' Q(s',a') - Q(s,a))) on a fixed text map without moving agents, where the state is the agent's cell.
A reference for the deep RL module: on such maps it must find the shortest path."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.entry import Algorithm, LearnerConfig, TrainRequest
from rilnav.agents.base.policies import load_as
from rilnav.checks import require_ints, require_numbers
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.memory import Need
from rilnav.worlds import World


@dataclass(frozen=True)
class QTableConfig(LearnerConfig):
    """Tabular Q-learning hyper-parameters."""

    episodes: int = 500
    """Training episodes."""
    alpha: float = 0.5
    """Learning rate."""
    gamma: float = 0.99
    """Discount."""
    epsilon: float = 0.2
    """Exploration probability (constant)."""

    def __post_init__(self) -> None:
        require_ints(self, ("episodes",))
        require_numbers(self, ("alpha", "gamma", "epsilon"), 0, 1)

    def with_budgets(self, episodes: int | None, iterations: int | None = None) -> QTableConfig:
        """This config with `episodes` training episodes (None: as it is); qtable has no update budget."""
        return self if episodes is None else QTableConfig(**{**self.to_dict(), "episodes": episodes})

    def check_world(self, world: World) -> None:
        """Tabular Q-learning needs a GridNav world with a fixed map (a `layout`) and no moving agents."""
        grid = getattr(world, "config", None)
        if not isinstance(grid, GridNavConfig):
            raise ValueError("qtable learns only in GridNav worlds (a fixed text map without moving agents)")
        check_grid(grid)

    def needs(self, world: World, transitions: int) -> list[Need]:
        """The table, one row of 4 float64 per cell."""
        grid = world.config
        return [Need("Q-table", grid.height * grid.width * 4 * 8, "height, width")]


def check_grid(grid: GridNavConfig) -> None:
    if grid.layout is None or grid.n_agents:
        raise ValueError("qtable needs a fixed text map (layout) without moving agents ('o'); "
                         f"got layout={'set' if grid.layout else None}, n_agents={grid.n_agents}")


def train(request: TrainRequest) -> TablePolicy:
    """The registry's train function: a `TablePolicy`."""
    config = request.algo_config
    table = train_qtable(request.world.config, config, seed=request.seed)
    return TablePolicy(table, request.world, config.to_dict(), request.seed, {"episodes": config.episodes})


def train_qtable(world: GridNavConfig, config: QTableConfig, seed: int = 0) -> np.ndarray:
    """The learned table, shape (H * W, 4): rows are the agent's cell row * W + col."""
    check_grid(world)
    rng = np.random.default_rng(seed)
    q = np.zeros((world.height * world.width, 4))
    width = world.width
    for episode in range(config.episodes):
        state = core.reset(world, [seed], [episode])
        while True:
            cell = state.agent[0, 0] * width + state.agent[0, 1]
            action = int(rng.integers(4)) if rng.random() < config.epsilon else int(q[cell].argmax())
            result = core.step_inplace(state, np.array([action]))
            next_cell = state.agent[0, 0] * width + state.agent[0, 1]
            bootstrap = 0.0 if result.terminated[0] else config.gamma * q[next_cell].max()
            q[cell, action] += config.alpha * (result.reward[0] + bootstrap - q[cell, action])
            if result.terminated[0] or result.truncated[0]:
                break
    return q


class QTablePolicy:
    """Greedy on a Q table; reads the agent's cell from the core state or from `grid` observations."""

    def __init__(self, table: np.ndarray, config: GridNavConfig) -> None:
        self.table, self.config = table, config

    def act_state(self, state: core.EnvState) -> np.ndarray:
        return self.table[state.agent[:, 0] * self.config.width + state.agent[:, 1]].argmax(axis=1)

    def act(self, observations: np.ndarray) -> np.ndarray:
        if self.config.obs_mode != "grid":
            raise ValueError("a Q table acts from 'grid' observations or core states")
        flat = np.asarray(observations)[:, 3].reshape(len(observations), -1)
        return self.table[flat.argmax(axis=1)].argmax(axis=1)


class TablePolicy(QTablePolicy):
    """The tabular Q-learning policy with save/load."""

    algo = "qtable"
    networks = 0

    def __init__(self, table: np.ndarray, world: World, algo_config: dict, seed: int,
                 metrics: dict | None = None) -> None:
        self.world = world
        super().__init__(table, self.world.config)
        self.algo_config, self.seed, self.metrics = algo_config, seed, metrics or {}

    @classmethod
    def load(cls, run_dir: str | Path) -> TablePolicy:
        return load_as(cls, run_dir, "cpu")

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> TablePolicy:
        config = getattr(world, "config", None)
        table = tensors.get("q_table")
        expected = (config.height * config.width, 4) if isinstance(config, GridNavConfig) else None
        if expected is None or table is None or tuple(table.shape) != expected or table.dtype != torch.float64:
            raise runs.CheckpointError(f"{where}: q_table missing or not a float64 {expected} tensor of a GridNav "
                                       "world")
        return cls(table.numpy().copy(), world, meta["algo_config"], meta["seed"], metrics)

    def save(self, run_dir: str | Path) -> Path:
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed,
                             {"q_table": torch.as_tensor(self.table)}, self.metrics)


ENTRY = Algorithm(name="qtable", label="Q-table", summary="tabular Q-learning on a fixed map without movers (a "
                  "reference)", config_type=QTableConfig, train=train, policy_type=TablePolicy, budgets=("episodes",),
                  any_world=False)
