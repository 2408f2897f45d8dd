"""The integration module (paper Alg. 3, Eq. 6): a learned gate that mixes the RL and IL policies.

    w(s)    = sigmoid(W [h_rl(s); h_il(s)] + b)
    pi(a|s) = w(s) softmax(Q(s, .) / tau)_a + (1 - w(s)) pi_il(a|s)

The integrated policy acts greedily on pi at test time. How W and b are fitted: `gate_training`.
The gate's input is standardised by fixed feature statistics, which is Eq. 6 with W and b reparametrised
(w = sigmoid(W' h + b') with W' = W / scale, b' = b - W' mean); it keeps the fitting well scaled.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch
from torch import nn


class FeaturePolicy(Protocol):
    """What the gate needs from the RL and IL policies: action scores and the encoder's features h."""

    def scores(self, observations: np.ndarray) -> torch.Tensor: ...

    def features(self, observations: np.ndarray) -> torch.Tensor: ...


def features_and_scores(policy: FeaturePolicy, observations: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(h, scores) of a batch: from one pass of the encoder where the policy offers it (the network policies do),
    else from its two methods."""
    both = getattr(policy, "features_and_scores", None)
    if both is not None:
        return both(observations)
    return policy.features(observations), policy.scores(observations)


def distinct_rows(array: np.ndarray, least_repeats: float = 0.1) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(first row of each distinct row, each row's index among them) of a batch, or (None, None) where under
    `least_repeats` of its rows repeat another (then the networks' saving is not worth the gather)."""
    if len(array) < 2:
        return None, None
    flat = np.ascontiguousarray(array).reshape(len(array), -1)
    keys = flat.view(np.dtype((np.void, flat.shape[1] * flat.itemsize))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    if len(first) > (1 - least_repeats) * len(array):
        return None, None
    return first, inverse.reshape(-1)


VALUE_INPUTS = 2
"""The MLP gate's inputs beside [h_rl; h_il]: RL's Q-advantage of its greedy action over IL's, and IL's confidence
(its largest action probability). With them the gate can express the Q-threshold's rule (RL where its advantage
is large) and weigh it by how sure IL is."""


def value_inputs(q_values: torch.Tensor, il_logits: torch.Tensor) -> torch.Tensor:
    """(B, 2): Q(s, a_rl) - Q(s, a_il) and max_a pi_il(a|s) per row."""
    a_rl, a_il = q_values.argmax(dim=1, keepdim=True), il_logits.argmax(dim=1, keepdim=True)
    advantage = q_values.gather(1, a_rl) - q_values.gather(1, a_il)
    return torch.cat([advantage, torch.softmax(il_logits, dim=1).max(dim=1, keepdim=True).values], dim=1)


class Gate(nn.Module):
    """w = sigmoid(W [h_rl; h_il] + b), the paper's (`hidden=()`); or, with `hidden` widths, a small MLP on
    [h_rl; h_il; RL's Q-advantage; IL's confidence] (`VALUE_INPUTS`). The last layer starts at zero (w = 0.5
    everywhere)."""

    def __init__(self, features: int, hidden: tuple[int, ...] = ()) -> None:
        super().__init__()
        self.hidden = tuple(hidden)
        width = features + (VALUE_INPUTS if self.hidden else 0)
        layers: list[nn.Module] = []
        last = width
        for size in self.hidden:
            layers += [nn.Linear(last, size), nn.ReLU()]
            last = size
        self.body = nn.Sequential(*layers)  # (empty: the identity, so the linear gate's tensors are as before)
        self.linear = nn.Linear(last, 1)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)
        self.register_buffer("mean", torch.zeros(width))
        self.register_buffer("scale", torch.ones(width))
        self.reset_body(0)  # (not from the global random state: a run's untrained gate is the same every time)

    def inputs(self, h: torch.Tensor, q_values: torch.Tensor, il_logits: torch.Tensor) -> torch.Tensor:
        """What the gate reads for a batch: [h_rl; h_il], and for the MLP gate also `value_inputs`."""
        return torch.cat([h, value_inputs(q_values, il_logits)], dim=1) if self.hidden else h

    def reset_body(self, seed: int) -> None:
        """Draw the MLP's hidden layers afresh from `seed` (PyTorch's default scheme, its own generator, so the
        fit does not depend on the global random state); the last layer stays at zero."""
        generator = torch.Generator().manual_seed(seed)
        for layer in self.body:
            if isinstance(layer, nn.Linear):
                bound = 1.0 / layer.in_features ** 0.5
                with torch.no_grad():
                    layer.weight.uniform_(-bound, bound, generator=generator)
                    layer.bias.uniform_(-bound, bound, generator=generator)

    def standardise_with(self, x: torch.Tensor) -> None:
        """Fix the input statistics from a sample of inputs (before training; not a parameter). A feature
        that barely varies in the sample (a ReLU unit silent there) is scaled like an average one, not blown up."""
        std = x.std(dim=0, correction=0)
        floor = float(std.mean())
        self.mean.copy_(x.mean(dim=0))
        self.scale.copy_(std.clamp_min(floor) if floor > 0 else torch.ones_like(std))

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """(B, inputs) -> (B,) the logit of w."""
        return self.linear(self.body((x - self.mean) / self.scale)).squeeze(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, inputs) -> (B,) weights on the RL policy, in (0, 1)."""
        return torch.sigmoid(self.logits(x))


def gate_for(rl: Any, il: Any, hidden: tuple[int, ...] = ()) -> Gate:
    """An untrained gate (w = 0.5) on [h_rl; h_il] of these two network policies (their encoders' widths)."""
    return Gate(rl.network.encoder.out_features + il.network.encoder.out_features, hidden)


def mixture(w: torch.Tensor, q_values: torch.Tensor, il_logits: torch.Tensor, temperature: float) -> torch.Tensor:
    """pi = w softmax(Q / tau) + (1 - w) softmax(IL logits), (B, 4)."""
    w = w[:, None]
    return w * torch.softmax(q_values / temperature, dim=1) + (1 - w) * torch.softmax(il_logits, dim=1)


class IntegratedPolicy:
    """The RIL policy: the gate's mixture of an RL and an IL policy, greedy by `act`.

    `fixed_weight` replaces the gate by a constant w (0: pure IL, 1: pure RL, 0.5: an even mixture)."""

    def __init__(self, rl: FeaturePolicy, il: FeaturePolicy, gate: Gate, temperature: float,
                 fixed_weight: float | None = None) -> None:
        self.rl, self.il, self.gate, self.temperature = rl, il, gate, temperature
        self.fixed_weight = fixed_weight

    def parts(self, observations: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """([h_rl; h_il], Q-values, IL logits) for a batch, without gradients. Each distinct observation goes
        through the networks once: the branched episodes of the gate's fit, and its candidate gates on the same
        maps, repeat many."""
        observations = np.asarray(observations)
        first, inverse = distinct_rows(observations)
        unique = observations if first is None else observations[first]
        with torch.no_grad():
            h_rl, q_values = features_and_scores(self.rl, unique)
            h_il, il_logits = features_and_scores(self.il, unique)
            out = torch.cat([h_rl, h_il], dim=1), q_values, il_logits
        if first is None:
            return out
        index = torch.as_tensor(inverse)
        return tuple(part[index] for part in out)

    def _weights(self, h: torch.Tensor, q_values: torch.Tensor, il_logits: torch.Tensor) -> torch.Tensor:
        if self.fixed_weight is not None:
            return torch.full((len(h),), float(self.fixed_weight), device=h.device)
        return self.gate(self.gate.inputs(h, q_values, il_logits))

    def weights(self, observations: np.ndarray) -> np.ndarray:
        """The gate's w (weight on RL) for each observation."""
        parts = self.parts(observations)
        with torch.no_grad():
            return self._weights(*parts).cpu().numpy()

    def probabilities(self, observations: np.ndarray) -> torch.Tensor:
        h, q_values, il_logits = self.parts(observations)
        with torch.no_grad():
            return mixture(self._weights(h, q_values, il_logits), q_values, il_logits, self.temperature)

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Greedy: argmax_a pi(a|s), the test-time policy."""
        return self.probabilities(observations).argmax(dim=1).cpu().numpy()

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Actions drawn from pi(.|s), for exploration in training."""
        cumulative = self.probabilities(observations).cpu().numpy().cumsum(axis=1)
        draws = rng.random((len(cumulative), 1)) * cumulative[:, -1:]
        return (draws > cumulative).sum(axis=1).clip(0, cumulative.shape[1] - 1)
