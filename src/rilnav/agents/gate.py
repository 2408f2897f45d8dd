"""The integration module (paper Alg. 3, Eq. 6): a learned gate that mixes the RL and IL policies.

    w(s)    = sigmoid(W [h_rl(s); h_il(s)] + b)
    pi(a|s) = w(s) softmax(Q(s, .) / tau)_a + (1 - w(s)) pi_il(a|s)

The integrated policy acts greedily on pi at test time. How W and b are fitted: `gate_training`.
The gate's input is standardised by fixed feature statistics, which is Eq. 6 with W and b reparametrised
(w = sigmoid(W' h + b') with W' = W / scale, b' = b - W' mean); it keeps the fitting well scaled.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from torch import nn


class FeaturePolicy(Protocol):
    """What the gate needs from the RL and IL policies: action scores and the encoder's features h."""

    def scores(self, observations: np.ndarray) -> torch.Tensor: ...

    def features(self, observations: np.ndarray) -> torch.Tensor: ...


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
        """([h_rl; h_il], Q-values, IL logits) for a batch, without gradients."""
        with torch.no_grad():
            h = torch.cat([self.rl.features(observations), self.il.features(observations)], dim=1)
            return h, self.rl.scores(observations), self.il.scores(observations)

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
