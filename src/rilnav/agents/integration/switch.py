"""The IBRL-style switch between a critic ensemble's greedy action and an IL policy's (after Hu et al. 2023's
IBRL, in its discrete form): RL's action where the lower confidence bound of its advantage over IL's action is
above zero, IL's elsewhere.

    a_rl = argmax_a mean_k Q_k(s, a),   a_il = argmax_a pi_il(a|s),   A_k = Q_k(s, a_rl) - Q_k(s, a_il)
    pi(s) = a_rl if mean_k A_k - beta * std_k A_k > 0, else a_il

The heads Q_k are trained by TD on the switch's own experience, bootstrapping through the switch
(`rilnav.agents.dqn.ensemble_critic`), so they value the mixture, not RL alone; where the heads disagree (states
the data has not pinned down) the bound is low and IL acts. beta (`confidence`) 0 is the critic's greedy policy
wherever it prefers its own action; +inf is pure IL. With one head the spread is 0.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.networks import PolicyNetwork, QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy, hidden_in, load_as
from rilnav.agents.integration.arbitration import checked_parameter, saved_parameter
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.worlds import World

MIXTURE_TEMPERATURE = GateConfig().temperature
"""RIL's default softmax temperature (`GateConfig.temperature`)."""
HEAD_PREFIX = "critic"
"""A run directory's head k is saved under `critic.k.` (the IL part under `il.`)."""


def advantage_bounds(head_q: torch.Tensor, il_logits: torch.Tensor, confidence: float
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(a_rl, a_il, lower bound of RL's advantage) per row from (K, N, actions) head Q-values and (N, actions) IL
    logits: mean_k A_k - confidence * std_k A_k (the sample standard deviation; 0 with one head)."""
    a_rl, a_il = head_q.mean(dim=0).argmax(dim=1), il_logits.argmax(dim=1)
    heads, rows = head_q.shape[:2]
    def value_of(actions: torch.Tensor) -> torch.Tensor:
        return head_q.gather(2, actions.expand(heads, rows)[..., None]).squeeze(2).double()

    advantage = value_of(a_rl) - value_of(a_il)
    spread = advantage.std(dim=0) if heads > 1 else torch.zeros_like(advantage[0])
    if math.isinf(confidence):  # (inf * a zero spread would be NaN)
        return a_rl, a_il, torch.full_like(spread, -math.inf)
    return a_rl, a_il, advantage.mean(dim=0) - confidence * spread


def switch_actions(head_q: torch.Tensor, il_logits: torch.Tensor, confidence: float) -> np.ndarray:
    """a_rl where the lower bound of its advantage is above zero, else a_il (`advantage_bounds`)."""
    a_rl, a_il, bound = advantage_bounds(head_q, il_logits, confidence)
    return torch.where(bound > 0, a_rl, a_il).cpu().numpy()


class CriticEnsemble:
    """The switch's critic heads read as one RL part: `head_scores` (K, B, actions), `scores` their mean (what
    `act` and the crowding table take as RL's greedy action)."""

    def __init__(self, heads: list[DQNPolicy]) -> None:
        if not heads:
            raise ValueError("a critic ensemble needs at least one head")
        self.heads = heads

    def head_scores(self, observations: np.ndarray) -> torch.Tensor:
        return torch.stack([head.scores(observations) for head in self.heads])

    def scores(self, observations: np.ndarray) -> torch.Tensor:
        return self.head_scores(observations).mean(dim=0)

    def features_and_scores(self, observations: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Every head's features side by side, and `scores` (what a mixture of the parts reads: the comparison's
        even mixture and the oracle between the switch's parts)."""
        both = [head.features_and_scores(observations) for head in self.heads]
        return torch.cat([h for h, _ in both], dim=1), torch.stack([q for _, q in both]).mean(dim=0)

    def features(self, observations: np.ndarray) -> torch.Tensor:
        return self.features_and_scores(observations)[0]

    def act(self, observations: np.ndarray) -> np.ndarray:
        return self.scores(observations).argmax(dim=1).cpu().numpy()


class SwitchPolicy:
    """The IBRL-style switch (`switch_actions`) between a critic ensemble (`rl`) and an IL policy (`il`), with
    save/load: one run directory holds the heads, the IL network and beta."""

    algo = "ibrl-switch"
    temperature = MIXTURE_TEMPERATURE
    """The softmax temperature of the even mixture of its parts that a comparison plays beside it, and that the
    oracle between its parts follows (the switch itself never mixes)."""

    def __init__(self, rl: CriticEnsemble, il: BCPolicy, confidence: float, world: World, algo_config: dict,
                 seed: int, metrics: dict | None = None) -> None:
        self.confidence = checked_parameter("confidence", confidence, "0: the critic's greedy action wherever it "
                                            "prefers it, +inf: pure IL")
        self.rl, self.il = rl, il
        self.networks = len(rl.heads) + 1
        self.world, self.algo_config, self.seed, self.metrics = world, algo_config, seed, metrics or {}

    def act(self, observations: np.ndarray) -> np.ndarray:
        return switch_actions(self.rl.head_scores(observations), self.il.scores(observations), self.confidence)

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> SwitchPolicy:
        return load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> SwitchPolicy:
        config = meta["algo_config"]
        if not isinstance(config, dict) or not isinstance(config.get("bc"), dict):
            raise runs.CheckpointError(f"{where.parent / runs.CONFIG_FILE}: algo_config.bc missing or not an object")
        count = len({name.split(".")[1] for name in tensors if name.startswith(f"{HEAD_PREFIX}.")})
        if count == 0 or any(not any(n.startswith(f"{HEAD_PREFIX}.{k}.") for n in tensors) for k in range(count)):
            raise runs.CheckpointError(f"{where}: the critic's heads ({HEAD_PREFIX}.0. ...) missing or not numbered "
                                       "0..K-1")
        heads = []
        for head in range(count):
            prefix = f"{HEAD_PREFIX}.{head}"
            network = QNetwork(world, hidden_in(tensors, prefix))
            runs.load_state_dict_checked(network, tensors, prefix, where)
            heads.append(DQNPolicy(network, world, config.get("dqn", {}), meta["seed"], device=device))
        il_network = PolicyNetwork(world, hidden_in(tensors, "il"))
        runs.load_state_dict_checked(il_network, tensors, "il", where)
        il = BCPolicy(il_network, world, config["bc"], meta["seed"], device=device)
        confidence = saved_parameter(tensors, "confidence", where)
        return cls(CriticEnsemble(heads), il, confidence, world, config, meta["seed"], metrics)

    def save(self, run_dir: str | Path) -> Path:
        tensors = {f"{HEAD_PREFIX}.{k}.{name}": t for k, head in enumerate(self.rl.heads)
                   for name, t in head.network.state_dict().items()}
        tensors |= {f"il.{name}": t for name, t in self.il.network.state_dict().items()}
        tensors["confidence"] = torch.tensor([self.confidence], dtype=torch.float64)
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors, self.metrics)
