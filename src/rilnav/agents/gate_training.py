"""Fitting the gate's W and b on validation maps. Two methods: counterfactual training (the default,
`gate_counterfactual`: logistic regression on what each decision is worth), and a cross-entropy method (CEM) on
the greedy return, described here.

Why CEM and not a policy gradient: the tested policy is greedy, argmax_a pi(a|s), a piecewise-constant function
of W and b with no useful gradient, and a policy gradient on the sampled mixture optimises another policy
(measured: it raised the sampled return while the greedy return fell, and on the default world it never
beat the untrained w = 0.5 on any of 5 seeds; docs/algorithms.md). CEM scores candidates by the greedy return
itself, every candidate on the same maps with the same moving-agent randomness (common random numbers), all
candidates in one batched rollout.
W has 512 entries, too many for CEM's few dozen candidates, so the search runs over W = V z + b: z in the span
of the 4 top principal directions V of the standardised features [h_rl; h_il] on validation states (each
direction scaled to unit variance), a standard low-dimensional parametrisation of a linear map. The RL and IL
networks are only read: no gradient is computed anywhere. The untrained gate (w = 0.5) is a candidate
throughout, and the fitted gate replaces it only if it scores better on other validation maps.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from rilnav.agents.gate import IntegratedPolicy, mixture
from rilnav.checks import require_ints, require_numbers
from rilnav.evaluate import run_episodes
from rilnav.rollout import EvalResult, copies, rollout
from rilnav.worlds import World


GATE_METHODS = ("counterfactual", "cem")


@dataclass(frozen=True)
class GateConfig:
    """Gate-fitting hyper-parameters; invalid values raise `ValueError` naming the field."""

    temperature: float = 0.05
    """tau of softmax(Q / tau): Q-values of neighbouring actions differ by a few hundredths here."""
    method: str = "counterfactual"
    """"counterfactual" (labels from both actions' returns, `gate_counterfactual`) or "cem" (search on the
    greedy return)."""
    rounds: int = 3
    """Counterfactual: rounds of labelling the states the current gate visits, then refitting."""
    states: int = 2000
    """Counterfactual: disagreement states labelled per round (a random sample of those visited)."""
    rollouts: int = 8
    """Counterfactual: re-seeded rollouts per action and state (paired across the two actions)."""
    l2: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
    """Counterfactual: the L2 strengths tried each round; the one whose gate has the best greedy return on the
    fitting maps is kept."""
    generations: int = 6
    """CEM rounds."""
    population: int = 16
    """Candidates (z, b) scored per round; the best so far and the current mean are always two of them."""
    elites: int = 4
    """Best candidates that set the next round's mean and spread."""
    directions: int = 4
    """Principal directions of the gate's input that W is searched in (16 overfitted the fitting maps)."""
    initial_std: float = 0.25
    """Starting spread of each z coordinate (1 moves w's logit by one standard deviation of a direction)."""
    initial_bias_std: float = 2.0
    """Starting spread of b (w = 0.12 .. 0.88 within one spread of 0)."""
    train_maps: int = 1500
    """Validation maps every candidate is scored on (greedy return; with 300 the gains were map-specific)."""
    selection_maps: int = 1000
    """Other validation maps on which the fitted gate must beat the untrained one (w = 0.5) to be kept."""

    def __post_init__(self) -> None:
        if self.method not in GATE_METHODS:
            raise ValueError(f"method={self.method!r} is unknown: allowed {' or '.join(map(repr, GATE_METHODS))}")
        require_ints(self, ("generations", "population", "elites", "directions", "train_maps", "selection_maps",
                            "rounds", "states", "rollouts"))
        strengths = self.l2 if isinstance(self.l2, (list, tuple)) else None
        if not strengths or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in strengths):
            raise ValueError(f"l2={self.l2!r} must be a non-empty list of positive numbers")
        object.__setattr__(self, "l2", tuple(float(v) for v in strengths))
        if self.elites > self.population:
            raise ValueError(f"elites={self.elites} cannot exceed population={self.population}")
        require_numbers(self, ("temperature", "initial_std", "initial_bias_std"), 0, 100, low_open=True)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class GateLog:
    """What gate fitting saw: per round, the mean candidate's and the best candidate's return on the training
    maps; on the selection maps, the untrained and fitted gates, and which was kept; the references."""

    mean_return: list[float] = field(default_factory=list)
    best_return: list[float] = field(default_factory=list)
    selection_return: dict[str, float] = field(default_factory=dict)
    kept: str = "untrained"
    references: dict[str, dict] = field(default_factory=dict)
    """Greedy metrics on the selection maps of "rl", "il", "fixed_0.5" and "gate" (the kept one)."""
    seconds: float = 0.0
    method: str = "cem"
    rounds: list[dict] = field(default_factory=list)
    """Counterfactual: per round, the states visited, disagreeing and labelled, the share where RL's action was
    worth more, the L2 strength chosen and the share of the labels' weight the fit decides right."""
    kept_round: str | None = None
    """Counterfactual: which round's gate was kept ("round2"...), if a fitted one was."""


def train_gate(policy: IntegratedPolicy, world: World, train_seeds: np.ndarray, selection_seeds: np.ndarray,
               config: GateConfig, seed: int = 0) -> GateLog:
    """Fit `policy.gate` in place to raise the integrated policy's greedy return on validation maps, by
    `config.method`."""
    start = time.perf_counter()
    train_seeds = np.asarray(train_seeds, dtype=np.uint64)
    if config.method == "counterfactual":
        from rilnav.agents.gate_counterfactual import train_counterfactual

        log = GateLog(method="counterfactual")
        played = train_counterfactual(policy, world, train_seeds, selection_seeds, config, log, seed=seed)
        log.references = _references(policy, world, selection_seeds, played)
        log.seconds = time.perf_counter() - start
        return log
    rng = np.random.default_rng(seed)
    gate, log = policy.gate, GateLog()
    untrained = {name: t.clone() for name, t in gate.state_dict().items()}

    with torch.no_grad():
        features = _visited_features(policy, world, train_seeds)
        gate.standardise_with(features)
        directions = _principal_directions((features - gate.mean) / gate.scale, config.directions)
        k = directions.shape[1]
        mean, std = np.zeros(k + 1), np.append(np.full(k, config.initial_std), config.initial_bias_std)
        floor = 0.05 * std
        best, best_score = mean.copy(), -math.inf
        for _ in range(config.generations):
            candidates = mean + std * rng.standard_normal((config.population, k + 1))
            candidates[0] = best  # elitism: the best so far (at first the untrained gate) competes every round
            if config.population > 1:
                candidates[1] = mean
            scores = _greedy_returns(policy, world, train_seeds, directions, candidates)
            order = np.argsort(scores, kind="stable")[::-1]
            if scores[order[0]] > best_score:
                best, best_score = candidates[order[0]].copy(), float(scores[order[0]])
            log.mean_return.append(float(scores[min(1, config.population - 1)]))
            log.best_return.append(float(scores[order[0]]))
            elite = candidates[order[:config.elites]]
            mean, std = elite.mean(axis=0), elite.std(axis=0) + floor
        gate.linear.weight.copy_((directions @ torch.as_tensor(best[:k], dtype=torch.float32))[None, :])
        gate.linear.bias.fill_(float(best[k]))

    fitted = {name: t.clone() for name, t in gate.state_dict().items()}
    played = {"fitted": run_episodes(policy, world, selection_seeds).summary()}
    gate.load_state_dict(untrained)
    played["untrained"] = run_episodes(policy, world, selection_seeds).summary()
    log.selection_return = {name: summary.average_reward for name, summary in played.items()}
    if log.selection_return["fitted"] > log.selection_return["untrained"]:
        gate.load_state_dict(fitted)
        log.kept = "fitted"
    log.references = _references(policy, world, selection_seeds,
                                 reused(played[log.kept], played["untrained"], untrained))
    log.seconds = time.perf_counter() - start
    return log


def _principal_directions(x: torch.Tensor, count: int) -> torch.Tensor:
    """(features, k) top principal directions of the rows of x, each scaled so x's projection has unit variance."""
    centred = x - x.mean(dim=0)
    _, singular, vt = torch.linalg.svd(centred, full_matrices=False)
    k = min(count, int((singular > 1e-6 * singular[0]).sum()))
    spread = singular[:k] / math.sqrt(max(len(x) - 1, 1))
    return vt[:k].T / spread


def _visited_features(policy: IntegratedPolicy, world: World, seeds: np.ndarray) -> torch.Tensor:
    """[h_rl; h_il] of every state the policy visits, greedily, in one episode per map."""
    seen = []

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        h, q_values, il_logits = policy.parts(batch.observations()[rows])
        seen.append(h)
        return mixture(policy.gate(h), q_values, il_logits, policy.temperature).argmax(dim=1).numpy()

    rollout(world, seeds, choose)
    return torch.cat(seen)


def _greedy_returns(policy: IntegratedPolicy, world: World, seeds: np.ndarray, directions: torch.Tensor,
                    candidates: np.ndarray) -> np.ndarray:
    """Mean greedy return of each candidate (z, b) over the maps: every candidate on every map, one batch."""
    population, maps = len(candidates), len(seeds)
    k = directions.shape[1]
    z = torch.as_tensor(candidates[:, :k], dtype=torch.float32)
    b = torch.as_tensor(candidates[:, k], dtype=torch.float32)
    owner = np.repeat(np.arange(population), maps)
    gate = policy.gate

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        h, q_values, il_logits = policy.parts(batch.observations()[rows])
        projected = ((h - gate.mean) / gate.scale) @ directions
        logits = (projected * z[owner[rows]]).sum(dim=1) + b[owner[rows]]
        return mixture(torch.sigmoid(logits), q_values, il_logits, policy.temperature).argmax(dim=1).numpy()

    returns = copies(world, seeds, population, choose).returns
    return returns.reshape(population, maps).mean(axis=1)


def reused(kept: EvalResult, untrained: EvalResult, untrained_state: dict[str, torch.Tensor]) -> dict[str, EvalResult]:
    """The references already played on the selection maps: the kept gate's results are "gate", and the untrained
    gate's are "fixed_0.5" when it is the zero gate (w = sigmoid(0) = 0.5 exactly: the same actions)."""
    out = {"gate": kept}
    if not untrained_state["linear.weight"].any() and not untrained_state["linear.bias"].any():
        out["fixed_0.5"] = untrained
    return out


def _references(policy: IntegratedPolicy, world: World, seeds: np.ndarray,
                played: dict[str, EvalResult] | None = None) -> dict[str, dict]:
    """Greedy metrics of the pure policies, the fixed even mixture and the kept gate; those in `played` (from
    the same maps) are not played again."""
    out = {}
    for name, weight in (("rl", 1.0), ("il", 0.0), ("fixed_0.5", 0.5), ("gate", None)):
        if played and name in played:
            out[name] = played[name].to_dict()
            continue
        variant = IntegratedPolicy(policy.rl, policy.il, policy.gate, policy.temperature, fixed_weight=weight)
        out[name] = run_episodes(variant, world, seeds).summary().to_dict()
    return out
