"""Tabular Q-learning (the paper's Alg. 1 literally: Q initialised to zero, Q(s,a) += alpha (r + gamma
max_a' Q(s',a') - Q(s,a))) on a fixed text map without moving agents, where the state is the agent's cell.
A reference for the deep RL module: on such maps it must find the shortest path."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rilnav.checks import require_ints, require_numbers
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.worlds import World, as_world


@dataclass(frozen=True)
class QTableConfig:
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

    def to_dict(self) -> dict:
        return asdict(self)


def with_budget(config: QTableConfig, episodes: int | None, iterations: int | None = None) -> QTableConfig:
    """`config` with `episodes` training episodes (None: as it is); qtable has no update budget."""
    return config if episodes is None else QTableConfig(**{**config.to_dict(), "episodes": episodes})


def check_world(world: World | GridNavConfig) -> None:
    """Tabular Q-learning needs a GridNav world with a fixed map (a `layout`) and no moving agents."""
    world = getattr(as_world(world), "config", None)
    if not isinstance(world, GridNavConfig):
        raise ValueError("qtable learns only in GridNav worlds (a fixed text map without moving agents)")
    if world.layout is None or world.n_agents:
        raise ValueError("qtable needs a fixed text map (layout) without moving agents ('o'); "
                         f"got layout={'set' if world.layout else None}, n_agents={world.n_agents}")


def train_table(request):
    """The registry's train function: a `TablePolicy`."""
    from rilnav.agents.policies import TablePolicy

    config = request.algo_config
    table = train_qtable(request.world.config, config, seed=request.seed)
    return TablePolicy(table, request.world, config.to_dict(), request.seed, {"episodes": config.episodes})


def train_qtable(world: GridNavConfig, config: QTableConfig, seed: int = 0) -> np.ndarray:
    """The learned table, shape (H * W, 4): rows are the agent's cell row * W + col."""
    check_world(world)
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
