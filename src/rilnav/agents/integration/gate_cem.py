"""The gate fitted by a cross-entropy method (CEM) on the greedy return (`GateConfig.method = "cem"`).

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

import numpy as np
import torch

from rilnav.agents.integration.gate import IntegratedPolicy, mixture
from rilnav.agents.integration.gate_config import GateConfig, GateLog
from rilnav.agents.integration.gate_selection import reused
from rilnav.evaluate import run_episodes
from rilnav.rollout import EvalResult, copies, rollout
from rilnav.worlds import World


def train_cem(policy: IntegratedPolicy, world: World, train_seeds: np.ndarray, selection_seeds: np.ndarray,
              config: GateConfig, log: GateLog, seed: int = 0) -> dict[str, EvalResult]:
    """Fit `policy.gate` in place by CEM on the fitting maps, keep it only if it beats the untrained gate on the
    selection maps; fills `log` and returns the references already played there (`gate_selection.reused`)."""
    rng = np.random.default_rng(seed)
    gate = policy.gate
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
    return reused(played[log.kept], played["untrained"], untrained)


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
        return mixture(policy._weights(h, q_values, il_logits), q_values, il_logits, policy.temperature
                       ).argmax(dim=1).numpy()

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
