"""Where does the gate lean on RL, and whom does the mixture follow? On the states an `IntegratedPolicy` visits
(one greedy episode per map): how often RL and IL disagree, which side the action takes then, and how the gate's
weight w on RL moves with crowding (moving agents near the agent) and with IL's confidence.

A slope is w's ordinary least squares slope on the regressor; its 95% interval comes from a cluster bootstrap
over episodes (the states of one episode are not independent draws), 1000 resamples with a fixed seed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.colors import ListedColormap

from rilnav.agents.integration.gate import IntegratedPolicy
from rilnav.atomic import check_writable
from rilnav.env import core
from rilnav.env.render import BACKGROUND, GOAL, MOVER, OBSTACLE
from rilnav.experiments.compare_report import save_figure
from rilnav.experiments.crowding import near_agents
from rilnav.experiments.stats import CONFIDENCE
from rilnav.rollout import EpisodeOutcomes, rollout
from rilnav.seeds import as_seeds
from rilnav.worlds import World
from rilnav.worlds.base import EpisodeBatch, StepOutcome
from rilnav.worlds.gridnav import GridNavWorld

RESAMPLES = 1000
"""Cluster bootstrap resamples of each slope's interval."""
SEED = 0
"""The bootstrap's random seed: the same samples always give the same interval."""
Interval = tuple[float, float]


@dataclass(frozen=True)
class GateAnalysis:
    """The gate on the visited states. Shares are NaN where nothing was there to count; a slope is None where
    its regressor does not vary; the crowding fields are None outside GridNav (no moving agents to count)."""

    states: int
    """Decisions recorded (the sum of the episodes' steps)."""
    episodes: int
    mean_weight: float
    """Mean w over all decisions."""
    disagreement_share: float
    """Share of states where RL's and IL's greedy actions differ."""
    follows_rl_share: float
    """At disagreement states: share where the action taken is RL's greedy one."""
    follows_il_share: float
    """At disagreement states: share where it is IL's (with the RL share, below 1 when the mixture picks a third)."""
    crowding_slope: float | None
    """Change in w per extra moving agent within `crowding.NEAR` of the agent."""
    crowding_interval: Interval | None
    confidence_slope: float | None
    """Change in w per unit of IL's confidence (its largest action probability)."""
    confidence_interval: Interval | None
    weight_by_near: tuple[tuple[int, int, float], ...] | None
    """(near moving agents, states, mean w) for each crowding level seen."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: intervals as [low, high], crowding levels as objects, NaN and inf as None."""
        record = {key: _json(value) for key, value in asdict(self).items()}
        if self.weight_by_near is not None:
            record["weight_by_near"] = [{"near_agents": near, "states": states, "mean_w": _json(weight)}
                                        for near, states, weight in self.weight_by_near]
        return record


def _json(value: Any) -> Any:
    """A number, or a tuple of them, for JSON: non-finite floats become None, tuples lists."""
    if isinstance(value, (tuple, list)):
        return [_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# ---------------------------------------------------------------------------------------------------- statistics


def _share(mask: np.ndarray) -> float:
    """The share of True in `mask`; NaN when it is empty."""
    return float(mask.mean()) if mask.size else math.nan


def _slopes(x: np.ndarray, y: np.ndarray, episodes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """OLS slopes of y on x for each row of `counts` (R, E), a resample that takes episode e counts[r, e] times;
    NaN where the resample's x does not vary. Sums per episode of centred data keep it exact enough and fast."""
    x, y = x - x.mean(), y - y.mean()  # a slope does not change under shifts; centring avoids cancellation
    per_episode = np.stack([np.bincount(episodes, weights=v, minlength=counts.shape[1])
                            for v in (np.ones_like(x), x, y, x * x, x * y)], axis=1)
    n, sx, sy, sxx, sxy = (counts @ per_episode).T
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = n * sxx - sx * sx
        slopes = (n * sxy - sx * sy) / spread
    return np.where(spread > 1e-12 * np.maximum(n * sxx, 1e-300), slopes, np.nan)


def cluster_slope(x: np.ndarray, y: np.ndarray, episodes: np.ndarray, resamples: int = RESAMPLES,
                  seed: int = SEED, confidence: float = CONFIDENCE) -> tuple[float | None, Interval | None]:
    """(slope, interval) of the OLS slope of y on x, the interval a percentile bootstrap that resamples whole
    episodes. Constant y: slope 0 with interval (0, 0); constant x: (None, None). Resamples in which x does not
    vary are left out; one episode gives a zero-width interval (no spread between episodes to estimate)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.size == 0 or np.ptp(x) == 0.0:
        return None, None
    if np.ptp(y) == 0.0:
        return 0.0, (0.0, 0.0)
    _, cluster = np.unique(episodes, return_inverse=True)
    clusters = int(cluster.max()) + 1
    slope = float(_slopes(x, y, cluster, np.ones((1, clusters)))[0])
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, clusters, size=(resamples, clusters))
    counts = np.zeros((resamples, clusters))
    np.add.at(counts, (np.arange(resamples)[:, None], picks), 1.0)
    draws = _slopes(x, y, cluster, counts)
    draws = draws[~np.isnan(draws)]
    if draws.size == 0:
        return slope, None
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(draws, [tail, 1.0 - tail])
    return slope, (float(low), float(high))


def _by_level(near: np.ndarray, weights: np.ndarray) -> tuple[tuple[int, int, float], ...]:
    """(level, states, mean w) for each near-agent count seen, in increasing order."""
    return tuple((int(level), int((near == level).sum()), float(weights[near == level].mean()))
                 for level in np.unique(near))


def analyse_from_samples(weights: np.ndarray, confidence: np.ndarray, rl_actions: np.ndarray,
                         il_actions: np.ndarray, actions: np.ndarray, episodes: np.ndarray,
                         near: np.ndarray | None = None, resamples: int = RESAMPLES, seed: int = SEED
                         ) -> GateAnalysis:
    """The analysis of recorded decisions, one entry per state in every array: w, IL's confidence, RL's, IL's and
    the taken action, the episode's index, and the near moving agents (None: not a GridNav world)."""
    arrays = {"weights": weights, "confidence": confidence, "rl_actions": rl_actions, "il_actions": il_actions,
              "actions": actions, "episodes": episodes, **({} if near is None else {"near": near})}
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    lengths = {name: value.shape for name, value in arrays.items()}
    if any(len(shape) != 1 for shape in lengths.values()) or len({shape[0] for shape in lengths.values()}) != 1:
        raise ValueError(f"the samples must be 1-D arrays of one length, got shapes {lengths}")
    w = arrays["weights"].astype(np.float64)
    episode = arrays["episodes"].astype(np.int64)
    rl, il, taken = arrays["rl_actions"], arrays["il_actions"], arrays["actions"]
    disagree = rl != il
    crowding_slope, crowding_interval = (None, None) if near is None else \
        cluster_slope(arrays["near"], w, episode, resamples, seed)
    confidence_slope, confidence_interval = cluster_slope(arrays["confidence"], w, episode, resamples, seed)
    return GateAnalysis(
        states=int(w.size),
        episodes=int(np.unique(episode).size),
        mean_weight=float(w.mean()) if w.size else math.nan,
        disagreement_share=_share(disagree),
        follows_rl_share=_share(taken[disagree] == rl[disagree]),
        follows_il_share=_share(taken[disagree] == il[disagree]),
        crowding_slope=crowding_slope,
        crowding_interval=crowding_interval,
        confidence_slope=confidence_slope,
        confidence_interval=confidence_interval,
        weight_by_near=None if near is None else _by_level(arrays["near"].astype(np.int64), w),
    )


# ---------------------------------------------------------------------------------------------------- recording


class _Recorder:
    """`choose` for `rollout` that plays `policy` greedily and records each decision of the envs still playing;
    on GridNav also the agent's cells, the first state (the map) and where each episode ended."""

    def __init__(self, policy: IntegratedPolicy) -> None:
        self.policy = policy
        self.columns: dict[str, list[np.ndarray]] = {name: [] for name in (
            "weights", "confidence", "rl_actions", "il_actions", "actions", "episodes", "near", "cells")}
        self.first: core.EnvState | None = None
        self.last_cells: dict[int, tuple[int, int]] = {}

    def choose(self, batch: EpisodeBatch, rows: np.ndarray) -> np.ndarray:
        """Whole-batch forward passes (as `policy_choice`), so a decision does not depend on who still plays."""
        obs = batch.observations()
        policy = self.policy
        with torch.no_grad():
            rl_scores, il_scores = policy.rl.scores(obs), policy.il.scores(obs)
            confidence = torch.softmax(il_scores, dim=1).max(dim=1).values.cpu().numpy()
        actions = np.asarray(policy.act(obs))
        record = {"weights": policy.weights(obs), "confidence": confidence,
                  "rl_actions": rl_scores.argmax(dim=1).cpu().numpy(),
                  "il_actions": il_scores.argmax(dim=1).cpu().numpy(), "actions": actions,
                  "episodes": np.arange(len(obs))}
        if isinstance(batch.state, core.EnvState):
            if self.first is None:
                self.first = batch.state.copy()
            record["near"] = near_agents(batch.state)
            record["cells"] = batch.state.agent.copy()
        for name, values in record.items():
            self.columns[name].append(np.asarray(values)[rows])
        return actions[rows]

    def before_step(self, batch: EpisodeBatch, rows: np.ndarray, actions: np.ndarray) -> None:
        pass

    def after_step(self, batch: EpisodeBatch, rows: np.ndarray, outcome: StepOutcome, ended: np.ndarray) -> None:
        if isinstance(batch.state, core.EnvState):
            for i in ended:
                self.last_cells[int(i)] = (int(batch.state.agent[i, 0]), int(batch.state.agent[i, 1]))

    def array(self, name: str) -> np.ndarray | None:
        """The column `name` over all decisions, in the order made; None if it was never recorded."""
        parts = self.columns[name]
        return np.concatenate(parts) if parts else None


def _play(policy: IntegratedPolicy, world: World, seeds: np.ndarray) -> tuple[_Recorder, EpisodeOutcomes]:
    recorder = _Recorder(policy)
    outcomes = rollout(world, seeds, recorder.choose, recorder)
    return recorder, outcomes


def analyse_gate(policy: IntegratedPolicy, world: World, seeds: np.ndarray) -> GateAnalysis:
    """The gate's analysis on the states `policy` visits playing one greedy episode per map (`seeds`) of `world`;
    the crowding fields only for a GridNav world."""
    recorder, _ = _play(policy, world, np.asarray(seeds))
    columns = {name: recorder.array(name) for name in (
        "weights", "confidence", "rl_actions", "il_actions", "actions", "episodes", "near")}
    return analyse_from_samples(**columns)


# ---------------------------------------------------------------------------------------------------- the map


def outcome_name(outcomes: EpisodeOutcomes, index: int = 0) -> str:
    """How episode `index` ended, in words: reached the goal, collided or timed out."""
    if outcomes.success[index]:
        return "reached the goal after a collision" if outcomes.collided[index] else "reached the goal"
    if outcomes.collided[index]:
        return "collided"
    return "timed out" if outcomes.truncated[index] else "ended"


def cell_weights(cells: np.ndarray, weights: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) mean w of the decisions taken on each cell, NaN on cells the agent never decided on."""
    total, count = np.zeros(shape), np.zeros(shape)
    np.add.at(total, (cells[:, 0], cells[:, 1]), weights)
    np.add.at(count, (cells[:, 0], cells[:, 1]), 1.0)
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def _rgb(colour: tuple[int, int, int]) -> tuple[float, float, float]:
    return colour[0] / 255, colour[1] / 255, colour[2] / 255


def gate_map_figure(path: str | Path, policy: IntegratedPolicy, world: World, seed: int) -> Path:
    """Write a PNG of one test episode's map: obstacles dark, the goal, the moving agents' starting cells light,
    each cell the agent decided on coloured by the gate's mean w there (0 = IL, 1 = RL); the title says how the
    episode ended and its mean w. A world other than GridNav is refused (`ValueError`): it has no map to draw."""
    if not isinstance(world, GridNavWorld):
        raise ValueError(f"the gate's map needs a GridNav world: {world.describe()} has no grid of obstacles, goal "
                         "and moving agents to draw")
    path = check_writable(path)
    recorder, outcomes = _play(policy, world, as_seeds([seed]))
    first, weights, cells = recorder.first, recorder.array("weights"), recorder.array("cells")
    assert first is not None and weights is not None and cells is not None  # GridNav records its state
    height, width = first.obstacles.shape[1:]
    matplotlib.use("Agg")
    figure, axes = plt.subplots(figsize=(0.45 * width + 2.6, 0.45 * height + 1.2), dpi=100)
    try:
        axes.imshow(first.obstacles[0], cmap=ListedColormap([_rgb(BACKGROUND), _rgb(OBSTACLE)]), vmin=0, vmax=1)
        image = axes.imshow(np.ma.masked_invalid(cell_weights(cells, weights, (height, width))), cmap="coolwarm",
                            vmin=0.0, vmax=1.0)
        path_rows = [*cells[:, 0], recorder.last_cells.get(0, tuple(cells[-1]))[0]]
        path_cols = [*cells[:, 1], recorder.last_cells.get(0, tuple(cells[-1]))[1]]
        axes.plot(path_cols, path_rows, color="black", linewidth=0.8, alpha=0.5)
        axes.scatter(first.others[0, :, 1], first.others[0, :, 0], s=90, facecolors="none",
                     edgecolors=[_rgb(MOVER)], alpha=0.5, linewidths=1.5, label="moving agents' starts")
        axes.scatter([first.agent[0, 1]], [first.agent[0, 0]], s=90, marker="s", facecolors="none",
                     edgecolors="black", linewidths=1.5, label="agent's start")
        axes.scatter([first.goal[0, 1]], [first.goal[0, 0]], s=180, marker="*", color=[_rgb(GOAL)],
                     edgecolors="black", linewidths=0.6, label="goal")
        axes.set_xticks(np.arange(-0.5, width), minor=True)
        axes.set_yticks(np.arange(-0.5, height), minor=True)
        axes.grid(which="minor", color="white", linewidth=0.5)
        axes.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)
        axes.set_xlim(-0.5, width - 0.5)
        axes.set_ylim(height - 0.5, -0.5)
        bar = figure.colorbar(image, ax=axes, fraction=0.05, ticks=[0.0, 0.5, 1.0])
        bar.ax.set_yticklabels(["0 (IL)", "0.5", "1 (RL)"])
        bar.set_label("gate weight w on RL")
        axes.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, frameon=False)
        axes.set_title(f"seed {seed}: {outcome_name(outcomes)} in {int(outcomes.steps[0])} steps, "
                       f"mean w = {float(weights.mean()):.2f}", fontsize="medium")
    except BaseException:
        plt.close(figure)
        raise
    return save_figure(figure, path)

