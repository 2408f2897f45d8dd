"""What the gate's fit plays on the selection maps: the references every fit reports (RL, IL, w = 0.5 and the
kept gate), reusing the results the selection itself already played."""

from __future__ import annotations

import numpy as np
import torch

from rilnav.agents.integration.gate import IntegratedPolicy
from rilnav.evaluate import run_episodes
from rilnav.rollout import EvalResult
from rilnav.worlds import World

REFERENCES = ("rl", "il", "fixed_0.5", "gate")
"""The references' names: the RL part, the IL part, the even mixture and the kept gate."""
WEIGHTS = (1.0, 0.0, 0.5, None)
"""Each reference's fixed weight on RL (None: the gate's own)."""


def reused(kept: EvalResult, untrained: EvalResult, untrained_state: dict[str, torch.Tensor]) -> dict[str, EvalResult]:
    """The references already played on the selection maps: the kept gate's results are "gate", and the untrained
    gate's are "fixed_0.5" when it is the zero gate (w = sigmoid(0) = 0.5 exactly: the same actions)."""
    out = {"gate": kept}
    if not untrained_state["linear.weight"].any() and not untrained_state["linear.bias"].any():
        out["fixed_0.5"] = untrained
    return out


def references(policy: IntegratedPolicy, world: World, seeds: np.ndarray,
               played: dict[str, EvalResult] | None = None) -> dict[str, dict]:
    """Greedy metrics of the pure policies, the fixed even mixture and the kept gate; those in `played` (from
    the same maps) are not played again."""
    out = {}
    for name, weight in zip(REFERENCES, WEIGHTS, strict=True):
        if played and name in played:
            out[name] = played[name].to_dict()
            continue
        variant = IntegratedPolicy(policy.rl, policy.il, policy.gate, policy.temperature, fixed_weight=weight)
        out[name] = run_episodes(variant, world, seeds).summary().to_dict()
    return out
