"""Trained policies: greedy actions for a batch in one forward pass, `save(dir)`, and `load(dir)` of any
registered algorithm's run directory (each policy class rebuilds itself with `from_run`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rilnav.agents import checkpoint
from rilnav.agents.gate import Gate, IntegratedPolicy
from rilnav.agents.networks import HIDDEN, EncoderWithHead, PolicyNetwork, QNetwork
from rilnav.agents.qtable import QTablePolicy
from rilnav.env.config import GridNavConfig
from rilnav.worlds import World, as_world


class NetworkPolicy:
    """A trained network (the DQN's Q-network or the BC policy network) acting greedily on observations."""

    algo: str = ""
    network_type: type = QNetwork

    def __init__(self, network: torch.nn.Module, world: World | GridNavConfig, algo_config: dict, seed: int,
                 metrics: dict | None = None, device: str | torch.device = "cpu") -> None:
        self.network = network.to(device).eval()
        self.world, self.algo_config, self.seed = as_world(world), algo_config, seed
        self.metrics = metrics or {}
        self.device = torch.device(device)

    def _tensor(self, observations: np.ndarray) -> torch.Tensor:
        array = np.asarray(observations)
        shape = self.world.observation_shape
        if array.ndim != len(shape) + 1 or array.shape[1:] != shape:
            hint = " (one observation: pass obs[None])" if array.shape == shape else ""
            raise ValueError(f"observations must have shape (B, {', '.join(map(str, shape))}) for this policy's "
                             f"world ({self.world.describe()}), got {array.shape}{hint}")
        return torch.as_tensor(array if array.flags.writeable else array.copy(), device=self.device)

    def scores(self, observations: np.ndarray) -> torch.Tensor:
        """Q-values (rl) or logits (il), (B, n actions)."""
        with torch.no_grad():
            return self.network(self._tensor(observations))

    def features(self, observations: np.ndarray) -> torch.Tensor:
        """The encoder's feature vector h, (B, 256): what the RIL gate reads."""
        with torch.no_grad():
            return self.network.features(self._tensor(observations))

    def features_and_scores(self, observations: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """`features` and `scores` from one pass of the encoder (the gate needs both; bit for bit the same)."""
        if type(self.network).forward is not EncoderWithHead.forward:  # a network of its own: no shortcut
            return self.features(observations), self.scores(observations)
        with torch.no_grad():
            h = self.network.features(self._tensor(observations))
            return h, self.network.head(h)

    def act(self, observations: np.ndarray) -> np.ndarray:
        return self.scores(observations).argmax(dim=1).cpu().numpy()

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> NetworkPolicy:
        """The policy saved in `run_dir` (it must be of this class's algorithm)."""
        return _load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> NetworkPolicy:
        network = cls.network_type(world)
        checkpoint.load_state_dict_checked(network, tensors, "network", where)
        return cls(network, world, meta["algo_config"], meta["seed"], metrics, device=device)

    def save(self, run_dir: str | Path) -> Path:
        tensors = {f"network.{name}": t for name, t in self.network.state_dict().items()}
        return checkpoint.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors,
                                   self.metrics)


class DQNPolicy(NetworkPolicy):
    algo = "rl"
    network_type = QNetwork


class BCPolicy(NetworkPolicy):
    algo = "il"
    network_type = PolicyNetwork

    def probabilities(self, observations: np.ndarray) -> torch.Tensor:
        return torch.softmax(self.scores(observations), dim=1)


class RILPolicy(IntegratedPolicy):
    """The RIL policy (RL and IL policies mixed by the gate) with save/load: one run directory holds all three."""

    algo = "ril"

    def __init__(self, rl: DQNPolicy, il: BCPolicy, gate: Gate, world: World | GridNavConfig, algo_config: dict,
                 seed: int, metrics: dict | None = None) -> None:
        super().__init__(rl, il, gate.eval(), float(algo_config["gate"]["temperature"]))
        self.world, self.algo_config, self.seed, self.metrics = as_world(world), algo_config, seed, metrics or {}

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> RILPolicy:
        return _load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> RILPolicy:
        config = meta["algo_config"]
        temperature = (config.get("gate") or {}).get("temperature") if isinstance(config, dict) else None
        if not isinstance(temperature, (int, float)) or isinstance(temperature, bool) or not temperature > 0:
            raise checkpoint.CheckpointError(f"{where.parent / checkpoint.CONFIG_FILE}: algo_config.gate.temperature "
                                             f"missing or not a positive number")
        q_network, policy_network, gate = QNetwork(world), PolicyNetwork(world), Gate(2 * HIDDEN)
        checkpoint.load_state_dict_checked(q_network, tensors, "rl", where)
        checkpoint.load_state_dict_checked(policy_network, tensors, "il", where)
        checkpoint.load_state_dict_checked(gate, tensors, "gate", where)
        seed = meta["seed"]
        rl = DQNPolicy(q_network, world, config.get("dqn", {}), seed, device=device)
        il = BCPolicy(policy_network, world, config.get("bc", {}), seed, device=device)
        return cls(rl, il, gate.to(device), world, config, seed, metrics)

    def save(self, run_dir: str | Path) -> Path:
        tensors = {f"rl.{name}": t for name, t in self.rl.network.state_dict().items()}
        tensors |= {f"il.{name}": t for name, t in self.il.network.state_dict().items()}
        tensors |= {f"gate.{name}": t for name, t in self.gate.state_dict().items()}
        return checkpoint.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors,
                                   self.metrics)


class TablePolicy(QTablePolicy):
    """The tabular Q-learning policy with save/load."""

    algo = "qtable"

    def __init__(self, table: np.ndarray, world: World | GridNavConfig, algo_config: dict, seed: int,
                 metrics: dict | None = None) -> None:
        self.world = as_world(world)
        super().__init__(table, self.world.config)
        self.algo_config, self.seed, self.metrics = algo_config, seed, metrics or {}

    @classmethod
    def load(cls, run_dir: str | Path) -> TablePolicy:
        return _load_as(cls, run_dir, "cpu")

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> TablePolicy:
        config = getattr(world, "config", None)
        table = tensors.get("q_table")
        expected = (config.height * config.width, 4) if isinstance(config, GridNavConfig) else None
        if expected is None or table is None or tuple(table.shape) != expected or table.dtype != torch.float64:
            raise checkpoint.CheckpointError(f"{where}: q_table missing or not a float64 {expected} tensor "
                                             "of a GridNav world")
        return cls(table.numpy().copy(), world, meta["algo_config"], meta["seed"], metrics)

    def save(self, run_dir: str | Path) -> Path:
        return checkpoint.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed,
                                   {"q_table": torch.as_tensor(self.table)}, self.metrics)


def load(run_dir: str | Path, device: str | torch.device = "cpu"):
    """The policy saved in `run_dir`, of whichever registered algorithm; raises `CheckpointError` naming what
    is wrong."""
    from rilnav.agents import registry

    meta, world, tensors = checkpoint.load_run(run_dir)
    where = Path(run_dir) / checkpoint.WEIGHTS_FILE
    metrics = checkpoint.read_metrics(run_dir)
    algo = meta["algo"]
    if algo not in registry.names():
        raise checkpoint.CheckpointError(f"{Path(run_dir) / checkpoint.CONFIG_FILE}: unknown algo {algo!r} "
                                         f"(allowed {', '.join(registry.names())})")
    return registry.get(algo).policy_type.from_run(meta, world, tensors, metrics, where, device)


def _load_as(cls: type, run_dir: str | Path, device: str | torch.device):
    policy = load(run_dir, device)
    if not isinstance(policy, cls):
        raise checkpoint.CheckpointError(f"{run_dir} holds a {policy.algo!r} run, not {cls.algo!r}")
    return policy
