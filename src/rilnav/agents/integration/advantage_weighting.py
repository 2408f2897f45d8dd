"""The advantage-weighted mixture of RIL's RL and IL parts (value-based switching): IL's policy reweighted by RL's
advantages, as in advantage-weighted regression and AWAC's policy (Peng et al. 2019, Nair et al. 2020),

    pi(a|s) ∝ pi_il(a|s) exp(A_rl(s, a) / lambda),   A_rl(s, a) = Q(s, a) - max_b Q(s, b),

played greedily: argmax_a [log pi_il(a|s) + A_rl(s, a) / lambda]. lambda -> 0 is RL's greedy action, lambda ->
+inf IL's. Unlike the Q-threshold it weighs how sure IL is against how much RL's values differ, on every action.
The one parameter is chosen on validation maps (`rilnav.agents.ril.advantage_weighted`): RIL's even mixture plays
them greedily, and where RL's and IL's greedy actions differ the lambda at which the two swap is recorded,
lambda* = (Q(s, a_rl) - Q(s, a_il)) / (log pi_il(a_il|s) - log pi_il(a_rl|s)); 0, +inf and quantiles of those
are each scored by the greedy return on the same maps, in one batched rollout. Nothing is trained here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.policies import BCPolicy, DQNPolicy, load_as
from rilnav.agents.integration.arbitration import (candidate_returns, candidate_thresholds, checked_parameter,
                                                   choices, disagreement_values, saved_parameter, saved_parts,
                                                   trained_parts)
from rilnav.worlds import World


def weighted_scores(q_values: torch.Tensor, il_logits: torch.Tensor, lambdas: np.ndarray | float) -> torch.Tensor:
    """log pi_il(a|s) + A_rl(s, a) / lambda per row and action (lambda per row or one); lambda 0 is RL's greedy
    choice (IL's log-probabilities break its ties), +inf IL's."""
    lambdas = torch.as_tensor(np.broadcast_to(np.asarray(lambdas, dtype=np.float64), (len(q_values),)).copy(),
                              device=q_values.device)
    advantage = (q_values - q_values.max(dim=1, keepdim=True).values).double()
    log_il = torch.log_softmax(il_logits, dim=1).double()
    zero, infinite = lambdas[:, None] == 0, torch.isinf(lambdas)[:, None]
    scaled = torch.where(infinite, 0.0, advantage / torch.where(zero | infinite, 1.0, lambdas[:, None]))
    rl_greedy = torch.where(advantage == 0, log_il, -torch.inf)
    return torch.where(zero, rl_greedy, log_il + scaled)


def weighted_actions(q_values: torch.Tensor, il_logits: torch.Tensor, lambdas: np.ndarray | float) -> np.ndarray:
    """The greedy actions of the advantage-weighted mixture."""
    return weighted_scores(q_values, il_logits, lambdas).argmax(dim=1).cpu().numpy()


def swap_points(q_values: torch.Tensor, il_logits: torch.Tensor) -> np.ndarray:
    """For each row where a_rl != a_il: the lambda at which the two actions' weighted scores are equal (0 where
    their Q-values tie, +inf where IL's probabilities do)."""
    a_rl, a_il, advantage = choices(q_values, il_logits)
    log_il = torch.log_softmax(il_logits, dim=1).double().cpu().numpy()
    rows = np.flatnonzero(a_rl != a_il)
    confidence = log_il[rows, a_il[rows]] - log_il[rows, a_rl[rows]]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(confidence > 0, advantage[rows] / confidence, math.inf)


class AdvantageWeightedPolicy:
    """RIL's RL and IL parts in the advantage-weighted mixture (`weighted_actions`), with save/load: one run
    directory holds both networks and lambda."""

    algo = "advantage-weighted"
    networks = 2

    def __init__(self, rl: DQNPolicy, il: BCPolicy, temperature: float, world: World, algo_config: dict, seed: int,
                 metrics: dict | None = None) -> None:
        self.rl, self.il = rl, il
        self.temperature = checked_parameter("temperature", temperature, "0: pure RL, +inf: pure IL")
        self.world, self.algo_config, self.seed, self.metrics = world, algo_config, seed, metrics or {}

    def act(self, observations: np.ndarray) -> np.ndarray:
        return weighted_actions(self.rl.scores(observations), self.il.scores(observations), self.temperature)

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> AdvantageWeightedPolicy:
        return load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> AdvantageWeightedPolicy:
        rl, il = trained_parts(meta, world, tensors, where, device)
        temperature = saved_parameter(tensors, "temperature", where)
        return cls(rl, il, temperature, world, meta["algo_config"], meta["seed"], metrics)

    def save(self, run_dir: str | Path) -> Path:
        tensors = saved_parts(self.rl, self.il) | {"temperature": torch.tensor([self.temperature],
                                                                              dtype=torch.float64)}
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors, self.metrics)


@dataclass
class TemperatureFit:
    """What fitting lambda saw: the candidates (ascending, +inf last), each one's mean greedy return on the maps,
    the chosen one, the even mixture's visited and disagreeing states, and the episodes played."""

    candidates: list[float] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    temperature: float = math.inf
    states: int = 0
    disagreements: int = 0
    episodes_played: int = 0
    seconds: float = 0.0


def fit_temperature(rl, il, mixture_temperature: float, world: World, seeds: np.ndarray, candidates: int
                    ) -> TemperatureFit:
    """The lambda with the best mean greedy return on `seeds` among 0, +inf and `candidates` quantiles of the swap
    points where the even mixture's parts disagree; ties go to the smallest lambda (the most RL)."""
    start = time.perf_counter()
    seeds = np.asarray(seeds, dtype=np.uint64)
    points, states = disagreement_values(rl, il, mixture_temperature, world, seeds, swap_points)
    grid = candidate_thresholds(points[np.isfinite(points)], candidates)  # (0, quantiles, +inf)
    returns = candidate_returns(rl, il, world, seeds, grid, rule=weighted_actions)
    best = int(np.argmax(returns))  # (the first of equal maxima)
    return TemperatureFit(candidates=[float(t) for t in grid], returns=[float(r) for r in returns],
                          temperature=float(grid[best]), states=states, disagreements=len(points),
                          episodes_played=len(seeds) * (1 + len(grid)), seconds=time.perf_counter() - start)
