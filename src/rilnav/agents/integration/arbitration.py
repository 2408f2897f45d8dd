"""Q-threshold arbitration between RIL's RL and IL parts, in the spirit of Nair et al. 2018's Q-filter and IBRL's
critic choice (Hu et al. 2023): RL's greedy action where its Q-advantage over IL's greedy action exceeds a
threshold, IL's elsewhere.

    a_rl = argmax_a Q(s, a),  a_il = argmax_a pi_il(a|s)
    pi(s) = a_rl if Q(s, a_rl) - Q(s, a_il) > threshold, else a_il      (0: pure RL; +inf: pure IL)

The one parameter is chosen on validation maps (`rilnav.agents.ril.threshold`: RIL's gate-fitting maps): RIL's
even mixture (w = 0.5) plays them greedily, RL's advantage is recorded where the two parts disagree, and 0, +inf
and quantiles of those advantages are each scored by the greedy return on the same maps, every candidate in one
batched rollout (the same maps and moving-agent randomness for all). The RL and IL networks are only read:
nothing is trained here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rilnav.agents.base import run_dir as runs
from rilnav.agents.base.networks import PolicyNetwork, QNetwork
from rilnav.agents.base.policies import BCPolicy, DQNPolicy, hidden_in, load_as
from rilnav.agents.integration.gate import mixture
from rilnav.rollout import copies, rollout
from rilnav.worlds import World


def choices(q_values: torch.Tensor, il_logits: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a_rl, a_il, Q(s, a_rl) - Q(s, a_il)) per row: RL's and IL's greedy actions and RL's advantage (float64,
    >= 0; 0 where they agree)."""
    a_rl, a_il = q_values.argmax(dim=1), il_logits.argmax(dim=1)
    advantage = q_values.gather(1, a_rl[:, None]) - q_values.gather(1, a_il[:, None])
    return a_rl.cpu().numpy(), a_il.cpu().numpy(), advantage[:, 0].cpu().numpy().astype(np.float64)


def arbitrate(q_values: torch.Tensor, il_logits: torch.Tensor, thresholds: np.ndarray | float) -> np.ndarray:
    """a_rl where RL's advantage exceeds the row's threshold, else a_il (a tie in Q between them goes to IL)."""
    a_rl, a_il, advantage = choices(q_values, il_logits)
    return np.where(advantage > thresholds, a_rl, a_il)


def checked_parameter(name: str, value: float, limits: str) -> float:
    """An arbitration's one parameter as a float, refused (`ValueError` naming it) if NaN or negative; `limits`
    says what its ends mean."""
    number = float(value)
    if math.isnan(number) or number < 0:
        raise ValueError(f"{name}={value!r} must be a number >= 0 ({limits})")
    return number


def saved_parameter(tensors: dict, name: str, where: Path) -> float:
    """The one parameter a run directory holds as a 1-element float64 tensor >= 0 (+inf allowed), or a
    `CheckpointError` naming it."""
    value = tensors.get(name)
    if value is None or tuple(value.shape) != (1,) or value.dtype != torch.float64 or not float(value[0]) >= 0:
        raise runs.CheckpointError(f"{where}: {name} missing or not a 1-element float64 tensor >= 0 (+inf allowed)")
    return float(value[0])


class ThresholdPolicy:
    """RIL's RL and IL parts arbitrated by RL's Q-advantage (`arbitrate`), with save/load: one run directory
    holds both networks and the threshold."""

    algo = "threshold"
    networks = 2

    def __init__(self, rl: DQNPolicy, il: BCPolicy, threshold: float, world: World, algo_config: dict, seed: int,
                 metrics: dict | None = None) -> None:
        self.rl, self.il, self.threshold = rl, il, checked_parameter("threshold", threshold, "+inf: pure IL")
        self.world, self.algo_config, self.seed, self.metrics = world, algo_config, seed, metrics or {}

    def advantages(self, observations: np.ndarray) -> np.ndarray:
        """Q(s, a_rl) - Q(s, a_il) for each observation: what `act` compares with the threshold."""
        return choices(self.rl.scores(observations), self.il.scores(observations))[2]

    def act(self, observations: np.ndarray) -> np.ndarray:
        return arbitrate(self.rl.scores(observations), self.il.scores(observations), self.threshold)

    @classmethod
    def load(cls, run_dir: str | Path, device: str | torch.device = "cpu") -> ThresholdPolicy:
        return load_as(cls, run_dir, device)

    @classmethod
    def from_run(cls, meta: dict, world: World, tensors: dict, metrics: dict, where: Path,
                 device: str | torch.device) -> ThresholdPolicy:
        rl, il = trained_parts(meta, world, tensors, where, device)
        threshold = saved_parameter(tensors, "threshold", where)
        return cls(rl, il, threshold, world, meta["algo_config"], meta["seed"], metrics)

    def save(self, run_dir: str | Path) -> Path:
        tensors = saved_parts(self.rl, self.il) | {"threshold": torch.tensor([self.threshold], dtype=torch.float64)}
        return runs.save_run(run_dir, self.algo, self.world, self.algo_config, self.seed, tensors,
                                   self.metrics)


def saved_parts(rl: DQNPolicy, il: BCPolicy) -> dict[str, torch.Tensor]:
    """A run directory's tensors of an arbitration's two parts (`rl.*`, `il.*`)."""
    tensors = {f"rl.{name}": t for name, t in rl.network.state_dict().items()}
    return tensors | {f"il.{name}": t for name, t in il.network.state_dict().items()}


def trained_parts(meta: dict, world: World, tensors: dict, where: Path, device: str | torch.device
                  ) -> tuple[DQNPolicy, BCPolicy]:
    """The RL and IL parts of a saved arbitration (`saved_parts`), their configs from its `algo_config.ril`;
    `CheckpointError` naming what is missing."""
    config = meta["algo_config"]
    if not isinstance(config, dict) or not isinstance(config.get("ril"), dict):
        raise runs.CheckpointError(f"{where.parent / runs.CONFIG_FILE}: algo_config.ril missing or not an object")
    seed, ril = meta["seed"], config["ril"]
    q_network = QNetwork(world, hidden_in(tensors, "rl"))
    policy_network = PolicyNetwork(world, hidden_in(tensors, "il"))
    runs.load_state_dict_checked(q_network, tensors, "rl", where)
    runs.load_state_dict_checked(policy_network, tensors, "il", where)
    return (DQNPolicy(q_network, world, ril.get("dqn", {}), seed, device=device),
            BCPolicy(policy_network, world, ril.get("bc", {}), seed, device=device))


@dataclass
class ThresholdFit:
    """What fitting the threshold saw: the candidates (ascending, +inf last), each one's mean greedy return on the
    training maps, the chosen one, the even mixture's visited and disagreeing states, and the episodes played."""

    candidates: list[float] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    threshold: float = math.inf
    states: int = 0
    disagreements: int = 0
    episodes_played: int = 0
    seconds: float = 0.0


def fit_threshold(rl, il, temperature: float, world: World, seeds: np.ndarray, candidates: int) -> ThresholdFit:
    """The threshold with the best mean greedy return on `seeds` among 0, +inf and `candidates` quantiles of RL's
    advantage where the even mixture's parts disagree; ties go to the smallest threshold (the first candidate)."""
    start = time.perf_counter()
    seeds = np.asarray(seeds, dtype=np.uint64)
    advantages, states = disagreement_advantages(rl, il, temperature, world, seeds)
    grid = candidate_thresholds(advantages, candidates)
    returns = candidate_returns(rl, il, world, seeds, grid)
    best = int(np.argmax(returns))  # (the first of equal maxima)
    return ThresholdFit(candidates=[float(t) for t in grid], returns=[float(r) for r in returns],
                        threshold=float(grid[best]), states=states, disagreements=len(advantages),
                        episodes_played=len(seeds) * (1 + len(grid)), seconds=time.perf_counter() - start)


def disagreement_advantages(rl, il, temperature: float, world: World, seeds: np.ndarray) -> tuple[np.ndarray, int]:
    """RL's advantage at every state where a_rl != a_il among those RIL's even mixture (`IntegratedPolicy` with
    `fixed_weight=0.5`) visits greedily in one episode per map; and how many states it visited."""
    def measure(q_values: torch.Tensor, il_logits: torch.Tensor) -> np.ndarray:
        a_rl, a_il, advantage = choices(q_values, il_logits)
        return advantage[a_rl != a_il]

    return disagreement_values(rl, il, temperature, world, seeds, measure)


def disagreement_values(rl, il, temperature: float, world: World, seeds: np.ndarray,
                        measure: Callable[[torch.Tensor, torch.Tensor], np.ndarray]) -> tuple[np.ndarray, int]:
    """`measure(Q-values, IL logits)` (one value per state where the parts disagree) over the states RIL's even
    mixture visits greedily in one episode per map, concatenated; and how many states it visited."""
    seen, visited = [], []

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()[rows]
        q_values, il_logits = rl.scores(obs), il.scores(obs)
        seen.append(measure(q_values, il_logits))
        visited.append(len(rows))
        even = torch.full((len(rows),), 0.5, device=q_values.device)
        return mixture(even, q_values, il_logits, temperature).argmax(dim=1).cpu().numpy()

    rollout(world, seeds, choose)
    return np.concatenate(seen), int(sum(visited))


def candidate_thresholds(advantages: np.ndarray, count: int) -> np.ndarray:
    """0, +inf and the `count` quantiles of `advantages` at levels k / (count + 1), deduplicated, ascending."""
    quantiles = np.quantile(advantages, np.arange(1, count + 1) / (count + 1)) if len(advantages) and count else []
    return np.unique(np.concatenate([[0.0], quantiles, [math.inf]]).astype(np.float64))


Rule = Callable[[torch.Tensor, torch.Tensor, np.ndarray], np.ndarray]
"""rule(Q-values, IL logits, one parameter per row) -> actions: an arbitration of the two parts."""


def candidate_returns(rl, il, world: World, seeds: np.ndarray, thresholds: np.ndarray, rule: Rule = arbitrate
                      ) -> np.ndarray:
    """Mean greedy return of each candidate parameter of `rule` (the Q-threshold's by default) over the maps:
    every candidate on every map, one batch."""
    count, maps = len(thresholds), len(seeds)
    owner = np.repeat(np.arange(count), maps)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()[rows]
        return rule(rl.scores(obs), il.scores(obs), thresholds[owner[rows]])

    returns = copies(world, seeds, count, choose).returns
    return returns.reshape(count, maps).mean(axis=1)
