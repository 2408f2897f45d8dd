"""The Q-networks of a group of seeds trained together, and their optimiser (docs/algorithms.md, "Seeds trained
together"). One seed is a group of one: the same code trains one seed alone and five side by side, and a seed's
weights do not depend on which others share its group (tests/test_seed_groups.py).

Every seed keeps its own weights, target network, gradient clipping and Adam state (moments and step count), and
takes a step only where `active` says so (a seed whose replay buffer is still filling, or whose budget is spent,
stands still). Two layouts:
- `StackedLearner`, for the MLP encoders (flat observations): each layer's weights of every seed stacked on a
  leading seed axis, so a forward pass of all seeds is one batched matrix product per layer (`torch.baddbmm`) and
  a step is one set of element-wise operations. On a small network the per-operation overhead, not the
  arithmetic, is what a seed's update costs, and this shares it among the seeds.
- `LoopedLearner`, for the convolutional encoders: one regular network and one `torch.optim.Adam` per seed, run
  one after the other (their cost is the arithmetic; there is no overhead to share).
`make_learner` picks one; both export a seed's networks as a regular `QNetwork` and load one back.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch
from torch import nn

from rilnav.agents.base.networks import MLPEncoder, QNetwork
from rilnav.worlds import World

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


def _active_mask(active: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.asarray(active, dtype=np.bool_), device=device)


class StackedLearner:
    """S seeds' MLP Q-networks as stacked tensors: layer k's weights (S, in, out) and biases (S, 1, out), for the
    online and the target network. Every tensor is a view into one (S, P) buffer, a seed's P parameters to a row
    (the gradients, and Adam's moments, in buffers laid out alike), so that clipping and Adam are a handful of
    operations on whole buffers whatever the number of layers, and a per-seed factor (clipping, step size, the
    active mask) is a broadcast over rows; each seed has its own Adam step count."""

    def __init__(self, networks: list[QNetwork], learning_rate: float, device: torch.device) -> None:
        self.world_hidden = networks[0].hidden
        self.seeds, self.learning_rate, self.device = len(networks), learning_rate, device
        encoder = networks[0].encoder
        self.input_scale = encoder.input_scale.to(device) if encoder.scaled else None
        layers = [_linears(network) for network in networks]
        shapes = [(layer.in_features, layer.out_features) for layer in layers[0]]
        tensor_shapes = [shape for inputs, outputs in shapes for shape in ((inputs, outputs), (1, outputs))]
        per_seed = sum(a * b for a, b in tensor_shapes)
        buffer = (self.seeds, per_seed)
        self.storage = torch.zeros(buffer, device=device)
        self.target_storage = torch.zeros(buffer, device=device)
        self.grad = torch.zeros(buffer, device=device)
        self.exp_avg = torch.zeros(buffer, device=device)
        self.exp_avg_sq = torch.zeros(buffer, device=device)
        self.steps = torch.zeros(self.seeds, dtype=torch.float64, device=device)
        self.weights, self.biases, self.target_weights, self.target_biases = [], [], [], []
        self._columns: list[tuple[int, int]] = []  # (offset, size) of each tensor in a row, weight then bias per layer
        offset = 0
        for index, shape in enumerate(tensor_shapes):
            size = shape[0] * shape[1]
            online, target = ((self.weights, self.target_weights) if index % 2 == 0
                              else (self.biases, self.target_biases))
            view = self.storage[:, offset:offset + size].view(self.seeds, *shape)
            view.requires_grad_(True)
            view.grad = self.grad[:, offset:offset + size].view(self.seeds, *shape)
            online.append(view)
            target.append(self.target_storage[:, offset:offset + size].view(self.seeds, *shape))
            self._columns.append((offset, size))
            offset += size
        with torch.no_grad():
            for index, seed_layers in enumerate(layers):
                for weight, bias, layer in zip(self.weights, self.biases, seed_layers, strict=True):
                    weight[index].copy_(layer.weight.T)
                    bias[index, 0].copy_(layer.bias)
            self.target_storage.copy_(self.storage)

    @staticmethod
    def _forward(weights: list[torch.Tensor], biases: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        for index, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if index < len(weights) - 1:
                x = x.relu_()  # in place: baddbmm keeps its inputs for the backward pass, not its output
        return x

    def _inputs(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        return obs * self.input_scale if self.input_scale is not None else obs

    def online(self, obs: torch.Tensor) -> torch.Tensor:
        """(S, N, D) observations -> (S, N, actions) Q-values of the online networks."""
        return self._forward(self.weights, self.biases, self._inputs(obs))

    def target(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self._forward(self.target_weights, self.target_biases, self._inputs(obs))

    def weight_tensors(self) -> list[torch.Tensor]:
        """The online weights (not the biases), for an L2 penalty per seed (`l2_penalty`)."""
        return self.weights

    def step(self, losses: torch.Tensor, active: np.ndarray, max_grad_norm: float) -> None:
        """One Adam step of each active seed on its loss (an (S,) tensor; inactive seeds' entries are ignored),
        after clipping that seed's gradient to `max_grad_norm` (the norm over all its tensors, as
        `clip_grad_norm_` computes it for one network)."""
        every = bool(np.all(active))
        mask = _active_mask(active, self.device)
        self.grad.zero_()
        with warnings.catch_warnings():  # the gradients land in row views of `self.grad`, laid out as the weights
            warnings.filterwarnings("ignore", message="grad and param do not obey the gradient layout contract")
            (losses if every else torch.where(mask, losses, torch.zeros_like(losses))).sum().backward()
        with torch.no_grad():
            beta1, beta2 = ADAM_BETAS
            norms = torch.linalg.vector_norm(torch.stack([
                torch.linalg.vector_norm(self.grad[:, offset:offset + size], dim=1)
                for offset, size in self._columns]), dim=0)
            clip = (max_grad_norm / (norms + 1e-6)).clamp(max=1.0)
            self.steps += mask
            steps = self.steps.clamp(min=1.0)
            step_size = (self.learning_rate / (1 - beta1 ** steps)).float()[:, None]
            correction2 = torch.sqrt(1 - beta2 ** steps).float()[:, None]
            # Per-seed factors broadcast over their seed's row. Each element sees the same arithmetic, the
            # seed alone or in any group: a seed's step must not depend on its group. The operations work in
            # place where the value is the same (the gradient buffer is zeroed before the next backward).
            grad = self.grad.mul_(clip[:, None])
            if every:
                self.exp_avg.lerp_(grad, 1 - beta1)
                self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                denom = self.exp_avg_sq.sqrt().div_(correction2).add_(ADAM_EPS)
                self.storage.sub_(self.exp_avg.mul(step_size).div_(denom))
                return
            where = mask[:, None]
            exp_avg = torch.where(where, self.exp_avg.lerp(grad, 1 - beta1), self.exp_avg)
            exp_avg_sq = torch.where(where, self.exp_avg_sq.mul(beta2).addcmul_(grad, grad, value=1 - beta2),
                                     self.exp_avg_sq)
            denom = exp_avg_sq.sqrt().div_(correction2).add_(ADAM_EPS)
            self.storage.copy_(torch.where(where, self.storage - exp_avg.mul(step_size).div_(denom), self.storage))
            self.exp_avg.copy_(exp_avg)
            self.exp_avg_sq.copy_(exp_avg_sq)

    def copy_to_target(self, which: np.ndarray) -> None:
        """Hard target updates of the seeds in `which`."""
        with torch.no_grad():
            if np.all(which):
                self.target_storage.copy_(self.storage)
                return
            where = _active_mask(which, self.device)[:, None]
            self.target_storage.copy_(torch.where(where, self.storage, self.target_storage))

    def soften_target(self, which: np.ndarray, tau: float) -> None:
        """Polyak target updates (by `tau`) of the seeds in `which`."""
        with torch.no_grad():
            moved = self.target_storage.lerp(self.storage, tau)
            where = _active_mask(which, self.device)[:, None]
            self.target_storage.copy_(torch.where(where, moved, self.target_storage))

    def network(self, seed: int, world: World, target: bool = False) -> QNetwork:
        """A regular `QNetwork` with seed `seed`'s online (or target) weights."""
        network = _blank(world, self.world_hidden)
        weights, biases = (self.target_weights, self.target_biases) if target else (self.weights, self.biases)
        with torch.no_grad():
            for layer, weight, bias in zip(_linears(network), weights, biases, strict=True):
                layer.weight.copy_(weight[seed].T)
                layer.bias.copy_(bias[seed, 0])
        return network.to(self.device)

    def _moments(self, store: torch.Tensor) -> list[torch.Tensor]:
        return [store[:, offset:offset + size].view(self.seeds, *tensor.shape[1:])
                for (offset, size), tensor in zip(self._columns, self._tensors(), strict=True)]

    def _tensors(self) -> list[torch.Tensor]:
        """The online tensors in `QNetwork.parameters()` order: each layer's weight then bias."""
        return [tensor for pair in zip(self.weights, self.biases, strict=True) for tensor in pair]

    def optimizer_state(self, seed: int) -> dict[int, dict[str, torch.Tensor]]:
        """Seed `seed`'s Adam state in `torch.optim.Adam`'s layout (parameter index -> exp_avg, exp_avg_sq, step),
        the parameters in `QNetwork.parameters()` order."""
        state = {}
        for index, (avg, avg_sq) in enumerate(zip(self._moments(self.exp_avg), self._moments(self.exp_avg_sq),
                                                  strict=True)):
            weight = index % 2 == 0
            regular = [m[seed].T if weight else m[seed, 0] for m in (avg, avg_sq)]
            state[index] = {"exp_avg": regular[0].contiguous().clone(), "exp_avg_sq": regular[1].contiguous().clone(),
                            "step": torch.tensor(float(self.steps[seed]))}
        return state

    def load(self, seed: int, online: QNetwork, target: QNetwork, optimizer: dict[int, dict] | None = None) -> None:
        """Put a regular network pair (and, in `torch.optim.Adam`'s layout, its optimiser state) into slot `seed`."""
        with torch.no_grad():
            for layers, weights, biases in ((_linears(online), self.weights, self.biases),
                                            (_linears(target), self.target_weights, self.target_biases)):
                for layer, weight, bias in zip(layers, weights, biases, strict=True):
                    weight[seed].copy_(layer.weight.T)
                    bias[seed, 0].copy_(layer.bias)
            if not optimizer:  # none, or no step taken yet
                return
            for index, (avg, avg_sq) in enumerate(zip(self._moments(self.exp_avg), self._moments(self.exp_avg_sq),
                                                      strict=True)):
                entry = optimizer[index]
                for store, key in ((avg, "exp_avg"), (avg_sq, "exp_avg_sq")):
                    store[seed].copy_(entry[key].T if index % 2 == 0 else entry[key][None, :])
                self.steps[seed] = float(entry["step"])


class LoopedLearner:
    """S seeds' networks of any architecture, each with its own target network and `torch.optim.Adam`, stepped one
    after the other."""

    def __init__(self, networks: list[QNetwork], learning_rate: float, device: torch.device) -> None:
        self.seeds, self.device = len(networks), device
        self.nets = [network.to(device) for network in networks]
        self.targets = []
        for network in self.nets:
            target = _blank_like(network)
            target.load_state_dict(network.state_dict())
            self.targets.append(target.to(device))
        self.optimizers = [torch.optim.Adam(network.parameters(), lr=learning_rate) for network in self.nets]

    def online(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.stack([network(obs[seed]) for seed, network in enumerate(self.nets)])

    def target(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.stack([network(obs[seed]) for seed, network in enumerate(self.targets)])

    def weight_tensors(self) -> list[torch.Tensor]:
        return [torch.stack(list(tensors)) for tensors in zip(*[
            [p for name, p in network.named_parameters() if "weight" in name] for network in self.nets], strict=True)]

    def step(self, losses: torch.Tensor, active: np.ndarray, max_grad_norm: float) -> None:
        for optimizer in self.optimizers:
            optimizer.zero_grad(set_to_none=True)
        chosen = [seed for seed in range(self.seeds) if active[seed]]
        if not chosen:
            return
        losses[chosen].sum().backward()
        for seed in chosen:
            nn.utils.clip_grad_norm_(self.nets[seed].parameters(), max_grad_norm)
            self.optimizers[seed].step()

    def copy_to_target(self, which: np.ndarray) -> None:
        for seed in np.flatnonzero(which):
            self.targets[seed].load_state_dict(self.nets[seed].state_dict())

    def soften_target(self, which: np.ndarray, tau: float) -> None:
        with torch.no_grad():
            for seed in np.flatnonzero(which):
                for target, online in zip(self.targets[seed].parameters(), self.nets[seed].parameters(), strict=True):
                    target.lerp_(online, tau)

    def network(self, seed: int, world: World, target: bool = False) -> QNetwork:
        source = (self.targets if target else self.nets)[seed]
        copy = _blank_like(source)
        copy.load_state_dict(source.state_dict())
        return copy.to(self.device)

    def optimizer_state(self, seed: int) -> dict[int, dict[str, torch.Tensor]]:
        return {index: {key: value.clone() for key, value in entry.items()}
                for index, entry in self.optimizers[seed].state_dict()["state"].items()}

    def load(self, seed: int, online: QNetwork, target: QNetwork, optimizer: dict[int, dict] | None = None) -> None:
        self.nets[seed].load_state_dict(online.state_dict())
        self.targets[seed].load_state_dict(target.state_dict())
        if optimizer is not None:
            groups = self.optimizers[seed].state_dict()["param_groups"]
            self.optimizers[seed].load_state_dict({"state": optimizer, "param_groups": groups})


Learner = StackedLearner | LoopedLearner


def initial_network(world: World, hidden: tuple[int, ...], seed: int, start: QNetwork | None = None) -> QNetwork:
    """Seed `seed`'s initial Q-network: torch's generator seeded with `seed`, then a fresh network (or `start`'s
    weights in it), exactly as a run of that seed alone makes it."""
    torch.manual_seed(seed)
    network = QNetwork(world, hidden)
    if start is not None:
        network.load_state_dict(start.state_dict())
    return network


def make_learner(networks: list[QNetwork], learning_rate: float, device: torch.device) -> Learner:
    """The stacked layout where every network's encoder is an MLP, the looped one otherwise."""
    if all(isinstance(network.encoder, MLPEncoder) for network in networks):
        return StackedLearner(networks, learning_rate, device)
    return LoopedLearner(networks, learning_rate, device)


def _linears(network: QNetwork) -> list[nn.Linear]:
    """An MLP Q-network's linear layers, input to head."""
    return [module for module in network.encoder.net if isinstance(module, nn.Linear)] + [network.head]


def _blank(world: World, hidden: tuple[int, ...]) -> QNetwork:
    """A network of this shape whose initial weights do not matter (they are overwritten): made without drawing
    from torch's global generator."""
    with torch.random.fork_rng(devices=[]):
        return QNetwork(world, hidden)


def _blank_like(network: QNetwork) -> QNetwork:
    """A copy of `network` (a deep copy: it draws nothing from torch's generator)."""
    return copy.deepcopy(network)


def l2_penalty(weights: list[torch.Tensor], seeds: int) -> torch.Tensor:
    """(S,) sum of squared weights of each seed (DQfD's lambda3 term)."""
    return torch.stack([(weight.reshape(seeds, -1) ** 2).sum(dim=1) for weight in weights]).sum(dim=0)
