"""Counterfactual gate training: fit Eq. 6's W and b on what each of the gate's decisions is worth.

Each round, the integrated policy plays the gate-fitting maps greedily. At a sample of the states where RL's and
IL's greedy actions differ, both actions are played out from the saved state, each followed by the current
integrated policy, under the same re-seeded movers (`counterfactual.action_returns`). The label is "RL's action
is worth more", the weight by how much (the mean paired difference of returns); states where the two are worth
the same carry no weight. W and b come from weighted logistic regression on the standardised [h_rl; h_il], with
each state's switch point as offset: the mixture's greedy action turns from IL's to RL's where w crosses
w* = (p_il(a_il) - p_il(a_rl)) / (p_rl(a_rl) - p_rl(a_il) + p_il(a_il) - p_il(a_rl)), which is far from 0.5 when one
side's distribution is flatter (softmax(Q / tau) often is), so "RL is better" must mean W h + b > logit(w*).
Labels of all rounds are pooled (DAgger's aggregation, for decisions). Each round fits a small family (a few L2
strengths, each with the log-loss intercept and with the intercept moved to where the labels' weighted decisions
are best) and keeps the member with the best greedy return on the fitting maps: labels are myopic (`fit_by_return`).
The untrained gate and each round's gate then compete on the selection maps.

Cost per round: the fitting maps played once to find the disagreements and once more to save the sampled ones,
then `states x 2 x rollouts` episodes from those states to their ends, then the family's gates on the fitting maps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from rilnav.agents.integration.branching import action_returns, return_difference
from rilnav.agents.integration.gate import Gate, IntegratedPolicy, mixture
from rilnav.agents.integration.gate_config import GateConfig, GateLog
from rilnav.agents.integration.gate_selection import reused
from rilnav.evaluate import run_episodes
from rilnav.rollout import EvalResult, copies, rollout
from rilnav.worlds import World


@dataclass(frozen=True)
class Labels:
    """Counterfactual labels at states where RL and IL disagree."""

    features: torch.Tensor
    """(N, inputs) the gate's inputs at the labelled states ([h_rl; h_il], and the MLP gate's value inputs)."""
    rl_better: np.ndarray
    """(N,) bool: RL's greedy action is worth more than IL's there."""
    weight: np.ndarray
    """(N,) |mean return of RL's action - mean return of IL's|."""
    error: np.ndarray
    """(N,) the standard error of that mean difference."""
    episode: np.ndarray
    """(N,) the index of the fitting map each state was seen on."""
    offset: np.ndarray
    """(N,) logit(w*): the gate's logit above which the mixture takes RL's action there."""


def disagreements(policy: IntegratedPolicy, world: World, seeds: np.ndarray
                  ) -> tuple[torch.Tensor, list[tuple[int, int]]]:
    """The gate's inputs at every state `policy` visits greedily (one episode per map), and the (episode, step) of
    each state where RL's and IL's greedy actions differ."""
    seen, found = [], []
    steps = np.zeros(len(seeds), dtype=np.int64)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        h, q_values, il_logits = policy.parts(batch.observations()[rows])
        seen.append(policy.gate.inputs(h, q_values, il_logits))
        differ = q_values.argmax(dim=1).numpy() != il_logits.argmax(dim=1).numpy()
        found.extend(zip(rows[differ].tolist(), steps[rows[differ]].tolist(), strict=True))
        steps[rows] += 1
        return mixture(policy._weights(h, q_values, il_logits), q_values, il_logits, policy.temperature
                       ).argmax(dim=1).numpy()

    rollout(world, seeds, choose)
    return torch.cat(seen), found


def label_states(policy: IntegratedPolicy, world: World, seeds: np.ndarray, wanted: set[tuple[int, int]],
                 rollouts: int) -> Labels:
    """Replay `policy` on the maps (it is greedy and the worlds deterministic per seed, so it visits the same
    states), save the `wanted` (episode, step) states, and label each by both actions' counterfactual returns."""
    saved, steps_taken, features, pairs, episodes, offsets = [], [], [], [], [], []
    steps = np.zeros(len(seeds), dtype=np.int64)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        h, q_values, il_logits = policy.parts(batch.observations()[rows])
        here = np.array([(int(row), int(steps[row])) in wanted for row in rows], dtype=np.bool_)
        if here.any():
            picked = rows[here]
            saved.extend(world.save_envs(batch, picked))
            steps_taken.append(steps[picked].copy())
            features.append(policy.gate.inputs(h, q_values, il_logits)[torch.as_tensor(here)])
            pair = np.stack([q_values.argmax(dim=1).numpy()[here], il_logits.argmax(dim=1).numpy()[here]], 1)
            pairs.append(pair)
            offsets.append(switch_logit(q_values[torch.as_tensor(here)], il_logits[torch.as_tensor(here)], pair,
                                        policy.temperature))
            episodes.append(picked)
        steps[rows] += 1
        return mixture(policy._weights(h, q_values, il_logits), q_values, il_logits, policy.temperature
                       ).argmax(dim=1).numpy()

    rollout(world, seeds, choose)
    if not saved:
        return Labels(torch.zeros((0, 0)), np.zeros(0, bool), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
                      np.zeros(0))
    returns = action_returns(world, saved, np.concatenate(steps_taken), np.concatenate(pairs), policy.act, rollouts)
    difference, error = return_difference(returns)
    return Labels(torch.cat(features), difference > 0, np.abs(difference), error, np.concatenate(episodes),
                  np.concatenate(offsets))


def switch_logit(q_values: torch.Tensor, il_logits: torch.Tensor, pairs: np.ndarray, temperature: float
                 ) -> np.ndarray:
    """logit(w*) per state: where the mixture's mass on RL's action `pairs[:, 0]` overtakes that on IL's
    `pairs[:, 1]` (module docstring), clipped to w* in [0.001, 0.999]."""
    rows = np.arange(len(pairs))
    p_rl = torch.softmax(q_values / temperature, dim=1).double().numpy()
    p_il = torch.softmax(il_logits, dim=1).double().numpy()
    il_lead = p_il[rows, pairs[:, 1]] - p_il[rows, pairs[:, 0]]
    rl_lead = p_rl[rows, pairs[:, 0]] - p_rl[rows, pairs[:, 1]]
    w = np.clip(il_lead / np.maximum(rl_lead + il_lead, 1e-12), 0.001, 0.999)
    return np.log(w / (1 - w))


def fit_logistic(x: torch.Tensor, rl_better: np.ndarray, weight: np.ndarray, offset: np.ndarray, l2: float
                 ) -> tuple[torch.Tensor, float]:
    """Weighted logistic regression with offsets (L-BFGS, float64): P(RL better) = sigmoid(x c + b - offset); the
    coefficients c and intercept b minimise the weighted mean log-loss plus l2 * |c|^2 (b is not penalised)."""
    x64 = x.double()
    shift = torch.as_tensor(offset, dtype=torch.float64)
    y = torch.as_tensor(rl_better, dtype=torch.float64)
    share = torch.as_tensor(weight / weight.sum(), dtype=torch.float64)
    coef = torch.zeros(x64.shape[1], dtype=torch.float64, requires_grad=True)
    bias = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([coef, bias], max_iter=200, line_search_fn="strong_wolfe")

    def loss() -> torch.Tensor:
        optimiser.zero_grad()
        logits = x64 @ coef + bias - shift
        value = (share * torch.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none")).sum()
        value = value + l2 * (coef * coef).sum()
        value.backward()
        return value

    optimiser.step(loss)
    return coef.detach().float(), float(bias.detach())


def decided_right(logits: np.ndarray, rl_better: np.ndarray, weight: np.ndarray, offset: np.ndarray) -> float:
    """The share of the labels' weight that the gate decides the right way (RL's action where its logit passes
    the state's switch point)."""
    picks_rl = logits > offset
    return float((weight * (picks_rl == rl_better)).sum() / weight.sum())


def best_intercept(scores: np.ndarray, rl_better: np.ndarray, weight: np.ndarray, offset: np.ndarray) -> float:
    """The intercept b that decides the most weight right, given each state's fitted score x c: RL's action where
    x c + b > offset. The log-loss fit calibrates probabilities, not decisions; this moves its threshold to where
    the decisions are best (threshold moving), which may be "RL everywhere" or "IL everywhere"."""
    need = offset - scores  # RL's action wherever b exceeds this
    order = np.argsort(need, kind="stable")
    need, right_if_rl, right_if_il = need[order], (weight * rl_better)[order], (weight * ~rl_better)[order]
    # b between need[k - 1] and need[k]: RL for the first k states, IL for the rest
    value = np.concatenate([[0.0], np.cumsum(right_if_rl)]) + \
        np.concatenate([np.cumsum(right_if_il[::-1])[::-1], [0.0]])
    k = int(np.argmax(value))
    if k == 0:
        return float(need[0] - 1.0)
    if k == len(need):
        return float(need[-1] + 1.0)
    return float((need[k - 1] + need[k]) / 2)


def fit_by_return(policy: IntegratedPolicy, world: World, seeds: np.ndarray, x: torch.Tensor, labels: Labels,
                  strengths: tuple[float, ...]) -> tuple[str, dict[str, float]]:
    """Fit gates for each L2 strength, each with the log-loss intercept and with the intercept moved to where
    the labels' decisions are best, and keep in `policy.gate` the one whose integrated policy has the best greedy
    return on the fitting maps (ties: the earlier, stronger L2 first); returns its name and every gate's return.
    Chosen by return, not by the labels alone: a rule scored state by state is myopic (one step of RL is often
    worth more than one of IL, and RL at every step far less), and the maps' return is what the gate is for."""
    gate, fits = policy.gate, {}
    for l2 in sorted(strengths, reverse=True):
        coef, fitted = fit_logistic(x, labels.rl_better, labels.weight, labels.offset, l2)
        moved = best_intercept((x.double() @ coef.double()).numpy(), labels.rl_better, labels.weight, labels.offset)
        for name, bias in ((f"l2={l2:g}", fitted), (f"l2={l2:g}, moved", moved)):
            fits[name] = (coef, bias)
    names = list(fits)
    scores = candidate_returns(policy, world, seeds, torch.stack([fits[n][0] for n in names]),
                               torch.tensor([fits[n][1] for n in names], dtype=torch.float32))
    returns = dict(zip(names, scores.tolist(), strict=True))
    chosen = max(returns, key=lambda name: returns[name])  # first of the best, in the order tried
    with torch.no_grad():
        gate.linear.weight.copy_(fits[chosen][0][None, :])
        gate.linear.bias.fill_(fits[chosen][1])
    return chosen, returns


def candidate_returns(policy: IntegratedPolicy, world: World, seeds: np.ndarray, coefs: torch.Tensor,
                      biases: torch.Tensor) -> np.ndarray:
    """Mean greedy return over the maps of the policy with each candidate gate (row c of `coefs`, `biases[c]`
    as the gate's W and b, on its standardised input): every candidate on every map in one batch, so that the
    states they share go through the networks once (`IntegratedPolicy.parts`)."""
    gate, maps = policy.gate, len(seeds)
    owner = np.repeat(np.arange(len(coefs)), maps)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        h, q_values, il_logits = policy.parts(batch.observations()[rows])
        logits = (((h - gate.mean) / gate.scale) @ coefs.T)[np.arange(len(rows)), owner[rows]] + biases[owner[rows]]
        return mixture(torch.sigmoid(logits), q_values, il_logits, policy.temperature).argmax(dim=1).numpy()

    with torch.no_grad():
        returns = copies(world, seeds, len(coefs), choose).returns
    return returns.reshape(len(coefs), maps).mean(axis=1)


MLP_STEPS = 300
"""Full-batch Adam steps of each MLP gate fit (the labels are a few thousand rows)."""
MLP_LEARNING_RATE = 1e-2


def fit_mlp(gate: Gate, labels: Labels, l2: float, seed: int) -> dict[str, torch.Tensor]:
    """The MLP gate's weights after weighted logistic regression with offsets on the labels (as `fit_logistic`,
    by full-batch Adam from hidden layers drawn from `seed` and a zero last layer): P(RL better) = sigmoid(the
    gate's logit - offset), the weighted mean log-loss plus l2 * the sum of squared weights (biases free)."""
    gate.reset_body(seed)
    with torch.no_grad():
        gate.linear.weight.zero_()
        gate.linear.bias.zero_()
    y = torch.as_tensor(labels.rl_better, dtype=torch.float32)
    share = torch.as_tensor(labels.weight / labels.weight.sum(), dtype=torch.float32)
    shift = torch.as_tensor(labels.offset, dtype=torch.float32)
    weights = [p for name, p in gate.named_parameters() if name.endswith("weight")]
    optimiser = torch.optim.Adam(gate.parameters(), lr=MLP_LEARNING_RATE)
    with torch.enable_grad():
        for _ in range(MLP_STEPS):
            optimiser.zero_grad()
            logits = gate.logits(labels.features) - shift
            loss = (share * torch.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none")).sum()
            loss = loss + l2 * sum((w * w).sum() for w in weights)
            loss.backward()
            optimiser.step()
    return {name: t.detach().clone() for name, t in gate.state_dict().items()}


def fit_mlp_by_return(policy: IntegratedPolicy, world: World, seeds: np.ndarray, labels: Labels,
                      strengths: tuple[float, ...], seed: int) -> tuple[str, dict[str, float]]:
    """`fit_by_return` for the MLP gate: a fit per L2 strength, each with its own last bias and with the bias moved
    to where the labels' decisions are best, the one with the best greedy return on the fitting maps kept in
    `policy.gate`."""
    gate, fits = policy.gate, {}
    for l2 in sorted(strengths, reverse=True):
        state = fit_mlp(gate, labels, l2, seed)
        with torch.no_grad():
            scores = (gate.logits(labels.features) - gate.linear.bias).double().numpy()
        moved = {**state, "linear.bias": torch.full_like(state["linear.bias"],
                                                        best_intercept(scores, labels.rl_better, labels.weight,
                                                                       labels.offset))}
        fits[f"l2={l2:g}"], fits[f"l2={l2:g}, moved"] = state, moved
    returns = {}
    for name, state in fits.items():
        gate.load_state_dict(state)
        returns[name] = run_episodes(policy, world, seeds).summary().average_reward
    chosen = max(returns, key=lambda name: returns[name])  # first of the best, in the order tried
    gate.load_state_dict(fits[chosen])
    return chosen, returns


def _subset(labels: Labels, mask: np.ndarray) -> Labels:
    return Labels(labels.features[torch.as_tensor(mask)], labels.rl_better[mask], labels.weight[mask],
                  labels.error[mask], labels.episode[mask], labels.offset[mask])


def pooled(parts: list[Labels]) -> Labels:
    kept = [part for part in parts if len(part.weight)]
    return Labels(torch.cat([p.features for p in kept]), np.concatenate([p.rl_better for p in kept]),
                  np.concatenate([p.weight for p in kept]), np.concatenate([p.error for p in kept]),
                  np.concatenate([p.episode for p in kept]), np.concatenate([p.offset for p in kept]))


def train_counterfactual(policy: IntegratedPolicy, world: World, train_seeds: np.ndarray,
                         selection_seeds: np.ndarray, config: GateConfig, log: GateLog, seed: int = 0
                         ) -> dict[str, EvalResult]:
    """Fit `policy.gate` in place by counterfactual rounds (module docstring); fills `log` (a `GateLog`). Returns
    the references already played on the selection maps (`gate_selection.reused`)."""
    rng = np.random.default_rng(seed)
    gate = policy.gate
    candidates: list[tuple[str, dict]] = []
    parts: list[Labels] = []
    with torch.no_grad():
        visit = disagreements(policy, world, train_seeds)  # the untrained gate's, which round 1 labels
        gate.standardise_with(visit[0])
    untrained = {name: t.clone() for name, t in gate.state_dict().items()}
    for round_ in range(config.rounds):
        clock = time.perf_counter()
        with torch.no_grad():
            visited, found = visit if round_ == 0 else disagreements(policy, world, train_seeds)
            order = rng.permutation(len(found))[:config.states]
            wanted = {found[i] for i in order}
            labels = label_states(policy, world, train_seeds, wanted, config.rollouts)
        parts.append(labels)
        everything = pooled(parts) if any(len(p.weight) for p in parts) else labels
        record = {"round": round_ + 1, "visited": len(visited), "disagreements": len(found),
                  "labelled": len(labels.weight), "decisive": int((labels.weight > 0).sum()),
                  # labels whose return difference is more than 2 standard errors from 0: the signal in them
                  "significant": int((labels.weight > 2 * labels.error).sum()),
                  "rl_better": _share(labels.rl_better, labels.weight > 0), "pooled": len(everything.weight)}
        decisive = everything.weight > 0
        if decisive.sum() >= 2 and len(np.unique(everything.rl_better[decisive])) == 2:
            used = _subset(everything, decisive)
            if gate.hidden:
                chosen, returns = fit_mlp_by_return(policy, world, train_seeds, used, config.l2, seed + round_)
            else:
                x = (used.features - gate.mean) / gate.scale
                chosen, returns = fit_by_return(policy, world, train_seeds, x, used, config.l2)
            with torch.no_grad():
                logits = gate.logits(used.features).double().numpy()
            record |= {"gate": chosen, "fitting_returns": returns,
                       "decided_right": decided_right(logits, used.rl_better, used.weight, used.offset)}
            candidates.append((f"round{round_ + 1}", {name: t.clone() for name, t in gate.state_dict().items()}))
        record["seconds"] = time.perf_counter() - clock
        log.rounds.append(record)
    played = _select(policy, world, selection_seeds, untrained, candidates, log)
    return reused(played[log.kept_round or "untrained"], played["untrained"], untrained)


def _select(policy: IntegratedPolicy, world: World, seeds: np.ndarray, untrained: dict,
            candidates: list[tuple[str, dict]], log: GateLog) -> dict[str, EvalResult]:
    """Keep the round's gate with the best greedy return on the selection maps if it beats the untrained one;
    returns each gate's results there."""
    gate = policy.gate
    played = {}
    for name, state in [("untrained", untrained), *candidates]:
        gate.load_state_dict(state)
        played[name] = run_episodes(policy, world, seeds).summary()
    scores = {name: summary.average_reward for name, summary in played.items()}
    log.selection_return = dict(scores)
    best = max(scores, key=lambda name: (scores[name], name == "untrained"))
    if best != "untrained" and candidates:
        log.selection_return["fitted"] = scores[best]
        log.kept = "fitted"
        log.kept_round = best
    gate.load_state_dict(dict(candidates)[best] if best != "untrained" else untrained)
    return played


def _share(flags: np.ndarray, mask: np.ndarray) -> float | None:
    return float(flags[mask].mean()) if mask.any() else None
