"""Trained network policies (greedy actions for a batch in one forward pass, `save(dir)`, `load(dir)`), and
`load_as`, which loads a run directory as a given policy class or one of its subclasses (each policy class
rebuilds itself with `from_run`; `rilnav.agents.api.load` loads a run of any registered algorithm)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.networks import LEGACY_HIDDEN, EncoderWithHead, PolicyNetwork, QNetwork
from rilnav.worlds import World


class NetworkPolicy:
    """A trained network (the DQN's Q-network or the BC policy network) acting greedily on observations."""

    algo: str = ""
    network_type: type = QNetwork
    networks = 1
    """Networks a forward pass runs (what evaluating it holds in memory: `needs.evaluation_needs`)."""

    def __init__(self, network: torch.nn.Module, world: World, algo_config: dict, seed: int,
                 metrics: dict | None = None, device: str | torch.device = "cpu") -> None:
        self.network = network.to(device).eval()
        self.world, self.algo_config, self.seed = world, algo_config, seed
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
        """The encoder's feature vector h, (B, features): what the RIL gate reads."""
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
        return load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> NetworkPolicy:
        network = cls.network_type(world, hidden_in(tensors, "network"))
        runs.load_state_dict_checked(network, tensors, "network", where)
        return cls(network, world, meta["algo_config"], meta["seed"], metrics, device=device)

    def save(self, run_dir: str | Path) -> Path:
        tensors = {f"network.{name}": t for name, t in self.network.state_dict().items()}
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors, self.metrics)


class DQNPolicy(NetworkPolicy):
    algo = "rl"
    network_type = QNetwork


class BCPolicy(NetworkPolicy):
    algo = "il"
    network_type = PolicyNetwork

    def probabilities(self, observations: np.ndarray) -> torch.Tensor:
        return torch.softmax(self.scores(observations), dim=1)


def hidden_in(tensors: dict, prefix: str) -> tuple[int, ...]:
    """The layer widths of the network saved under `prefix` (`prefix.encoder...`), read off its weights: an MLP's
    layers, or a CNN's linear layer; where neither is found, the widths of runs made before the width was a
    field (the loader then names the tensors that do not fit)."""
    layers = sorted((int(name.split(".")[-2]), tensor.shape[0]) for name, tensor in tensors.items()
                    if name.startswith(f"{prefix}.encoder.net.") and name.endswith(".weight"))
    if layers:
        return tuple(width for _, width in layers)
    fc = tensors.get(f"{prefix}.encoder.fc.1.weight", tensors.get(f"{prefix}.encoder.fc.0.weight"))
    return (int(fc.shape[0]),) if fc is not None and fc.dim() == 2 else LEGACY_HIDDEN


def load_as(cls: type, run_dir: str | Path, device: str | torch.device = "cpu"):
    """The policy saved in `run_dir`, which must be a run of `cls`'s algorithm or of a subclass's (a DQfD run is a
    `DQNPolicy`); raises `CheckpointError` naming what is wrong."""
    meta, world, tensors = runs.load_run(run_dir)
    kinds = {kind.algo: kind for kind in (cls, *_subclasses(cls)) if kind.algo}
    if meta["algo"] not in kinds:
        raise runs.CheckpointError(f"{run_dir} holds a {meta['algo']!r} run, not {cls.algo!r}")
    where = Path(run_dir) / runs.WEIGHTS_FILE
    return kinds[meta["algo"]].from_run(meta, world, tensors, runs.read_metrics(run_dir), where, device)


def _subclasses(cls: type) -> list[type]:
    return [sub for direct in cls.__subclasses__() for sub in (direct, *_subclasses(direct))]
