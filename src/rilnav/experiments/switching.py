"""The crowding mechanism of every integration: where its RL and IL parts disagree, how often it takes RL's action,
by the number of moving agents within `crowding.NEAR` of the agent (the paper's claim: more often near movers),
beside the oracle's choice at the same crowding levels.

On the states an integration visits in one greedy episode per map (GridNav only: elsewhere there are no movers to
count). Each level's share has a 95% interval from a cluster bootstrap over episodes, and the slope of the
took-RL indicator on the near-mover count is `gate_analysis.cluster_slope`'s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from rilnav.env import core
from rilnav.experiments.crowding import near_agents
from rilnav.experiments.gate_analysis import RESAMPLES, SEED, Interval, cluster_slope
from rilnav.experiments.stats import CONFIDENCE, summarise
from rilnav.rollout import rollout
from rilnav.worlds import World

LEVELS = ("0", "1", "2+")
"""Crowding levels: moving agents within `crowding.NEAR`, the last one open (as the oracle's log counts them)."""


@dataclass(frozen=True)
class Switching:
    """An integration's choice at the states where its parts disagree, by crowding level (absent levels left out)."""

    disagreements: dict[str, int]
    """Disagreement states at each level."""
    rl_share: dict[str, float]
    """Share of them where it took RL's greedy action."""
    rl_interval: dict[str, Interval | None]
    slope: float | None
    """Change in the probability of RL's action per extra near mover (None: the count did not vary)."""
    slope_interval: Interval | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def switching(policy: Any, world: World, seeds: np.ndarray) -> Switching | None:
    """`policy` (with `rl` and `il` parts and `act`) on one greedy episode per map of `seeds`; None outside GridNav."""
    near_seen, took_rl, episodes = [], [], []
    gridnav = [True]

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()
        actions = np.asarray(policy.act(obs))
        if not isinstance(batch.state, core.EnvState):
            gridnav[0] = False
            return actions[rows]
        with torch.no_grad():
            a_rl = policy.rl.scores(obs).argmax(dim=1).cpu().numpy()
            a_il = policy.il.scores(obs).argmax(dim=1).cpu().numpy()
        here = rows[a_rl[rows] != a_il[rows]]
        near_seen.append(near_agents(batch.state)[here])
        took_rl.append(actions[here] == a_rl[here])
        episodes.append(here)
        return actions[rows]

    rollout(world, np.asarray(seeds), choose)
    if not gridnav[0]:
        return None
    return from_samples(np.concatenate(near_seen), np.concatenate(took_rl), np.concatenate(episodes))


def from_samples(near: np.ndarray, took_rl: np.ndarray, episodes: np.ndarray, resamples: int = RESAMPLES,
                 seed: int = SEED) -> Switching:
    """The table of recorded disagreement states: near movers, whether RL's action was taken, the episode."""
    near, took = np.asarray(near, dtype=np.int64), np.asarray(took_rl, dtype=np.float64)
    _, cluster = np.unique(np.asarray(episodes), return_inverse=True)
    capped = np.minimum(near, len(LEVELS) - 1)
    counts, shares, intervals = {}, {}, {}
    for index, level in enumerate(LEVELS):
        here = capped == index
        if not here.any():
            continue
        counts[level], shares[level] = int(here.sum()), float(took[here].mean())
        intervals[level] = _share_interval(took[here], cluster[here], resamples, seed)
    slope, interval = cluster_slope(near, took, cluster, resamples, seed)
    return Switching(counts, shares, intervals, slope, interval)


def _share_interval(took: np.ndarray, cluster: np.ndarray, resamples: int, seed: int) -> Interval | None:
    """A percentile cluster-bootstrap interval of the share of `took` (episodes resampled whole)."""
    _, index = np.unique(cluster, return_inverse=True)
    size = int(index.max()) + 1
    if size < 2:
        return None
    states, taken = np.bincount(index, minlength=size), np.bincount(index, weights=took, minlength=size)
    picks = np.random.default_rng(seed).integers(0, size, size=(resamples, size))
    draws = taken[picks].sum(axis=1) / states[picks].sum(axis=1)
    tail = (1.0 - CONFIDENCE) / 2.0
    low, high = np.quantile(draws, [tail, 1.0 - tail])
    return float(low), float(high)


def oracle_shares(logs: list[dict]) -> dict[str, float]:
    """The oracle's share of disagreement states decided for RL at each level, over the seeds' oracle logs
    (`oracle.OracleLog.by_near`: [disagreements, decided RL, decided IL])."""
    totals = {level: [0, 0] for level in LEVELS}
    for log in logs:
        for level, (disagreements, rl, _) in (log.get("by_near") or {}).items():
            totals[level][0] += disagreements
            totals[level][1] += rl
    return {level: rl / disagreements for level, (disagreements, rl) in totals.items() if disagreements}


def summary(rows: list[dict]) -> dict[str, Any]:
    """Over seeds (`rows`: each seed's `Switching.to_dict()`): each level's share and the slope, mean and
    t-interval over the seeds, and the disagreement states counted."""
    levels = [level for level in LEVELS if any(level in row["rl_share"] for row in rows)]
    return {"rl_share": {level: summarise([row["rl_share"].get(level) for row in rows], (0.0, 1.0))
                         for level in levels},
            "disagreements": {level: sum(row["disagreements"].get(level, 0) for row in rows) for level in levels},
            "slope": summarise([row["slope"] for row in rows])}


def lines(document: dict, labels: dict[str, str]) -> list[str]:
    """The crowding table in sentences, for compare.md: each integration's share of RL's action by level and its
    slope, beside the oracle's share decided for RL between the same parts (where the gate study ran)."""
    out = []
    for name, table in document.get("switching", {}).items():
        levels = list(table["rl_share"])
        if not levels:
            continue
        shares = " / ".join(_number(table["rl_share"][level]["mean"]) for level in levels)
        slope = table["slope"]
        text = (f"{labels.get(name, name)} takes RL's action at {shares} of the states where its parts disagree with "
                f"{' / '.join(levels)} movers near (slope {_number(slope['mean'], True)} "
                f"[{_number(slope['ci_low'], True)}, {_number(slope['ci_high'], True)}] per mover, over seeds)")
        oracle = document.get("switching_oracle", {}).get(name)
        if oracle:
            text += "; the oracle between its parts decides for RL at " + \
                " / ".join(_number(oracle.get(level)) for level in levels)
        out.append(text + ".")
    return out


def _number(value: float | None, signed: bool = False) -> str:
    return "n/a" if value is None else (f"{value:+.3f}" if signed else f"{value:.2f}")
