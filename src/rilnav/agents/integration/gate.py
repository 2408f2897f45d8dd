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


class Gate(nn.Module):
    """w = sigmoid(W [h_rl; h_il] + b), W and b starting at zero (w = 0.5 everywhere)."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.linear = nn.Linear(features, 1)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)
        self.register_buffer("mean", torch.zeros(features))
        self.register_buffer("scale", torch.ones(features))

    def standardise_with(self, h: torch.Tensor) -> None:
        """Fix the input statistics from a sample of features (before training; not a parameter). A feature
        that barely varies in the sample (a ReLU unit silent there) is scaled like an average one, not blown up."""
        std = h.std(dim=0, correction=0)
        floor = float(std.mean())
        self.mean.copy_(h.mean(dim=0))
        self.scale.copy_(std.clamp_min(floor) if floor > 0 else torch.ones_like(std))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """(B, features) -> (B,) weights on the RL policy, in (0, 1)."""
        return torch.sigmoid(self.linear((h - self.mean) / self.scale)).squeeze(1)


def gate_for(rl: Any, il: Any) -> Gate:
    """An untrained gate (w = 0.5) on [h_rl; h_il] of these two network policies (their encoders' widths)."""
    return Gate(rl.network.encoder.out_features + il.network.encoder.out_features)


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

    def _weights(self, h: torch.Tensor) -> torch.Tensor:
        if self.fixed_weight is not None:
            return torch.full((len(h),), float(self.fixed_weight), device=h.device)
        return self.gate(h)

    def weights(self, observations: np.ndarray) -> np.ndarray:
        """The gate's w (weight on RL) for each observation."""
        h, _, _ = self.parts(observations)
        with torch.no_grad():
            return self._weights(h).cpu().numpy()

    def probabilities(self, observations: np.ndarray) -> torch.Tensor:
        h, q_values, il_logits = self.parts(observations)
        with torch.no_grad():
            return mixture(self._weights(h), q_values, il_logits, self.temperature)

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Greedy: argmax_a pi(a|s), the test-time policy."""
        return self.probabilities(observations).argmax(dim=1).cpu().numpy()

    def sample(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Actions drawn from pi(.|s), for exploration in training."""
        cumulative = self.probabilities(observations).cpu().numpy().cumsum(axis=1)
        draws = rng.random((len(cumulative), 1)) * cumulative[:, -1:]
        return (draws > cumulative).sum(axis=1).clip(0, cumulative.shape[1] - 1)
