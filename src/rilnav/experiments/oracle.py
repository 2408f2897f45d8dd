"""The oracle gate (analysis only, never deployed): how much could any gate between an RL and an IL policy gain?

At every state of a test episode where RL's and IL's greedy actions differ, both actions are played out from the
saved state, each followed by a base policy, under paired re-seeded movers (`agents.counterfactual`); rollouts are
added (doubling, up to `max_rollouts`) until the mean difference is more than `z` standard errors from 0. The
oracle takes the better action where the difference is decided and the base's own action where it is within the
noise (sending ties to one side was measured worse than no oracle). So it is one step of policy improvement over
its base, choosing between RL's and IL's actions only. The base is the even mixture (w = 0.5) unless the caller
gives another; `gate_study` gives the best fixed policy of the three (RL alone, IL alone, w = 0.5) on validation
maps, since an oracle that improves on a weaker policy can land below a stronger fixed one. Its success estimates
what a gate between these two policies can reach; headroom is it minus the best of RL, IL and w = 0.5.
Re-seeded rollouts never see the test episode's own future, so the oracle cannot peek.
Cost: per disagreement state, 2 x (16 to 64) episodes from there to their end.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from rilnav.agents.integration.branching import action_returns
from rilnav.agents.integration.gate import Gate, IntegratedPolicy
from rilnav.checks import require_ints, require_numbers
from rilnav.env import core
from rilnav.experiments.crowding import near_agents
from rilnav.rollout import EpisodeOutcomes, rollout
from rilnav.worlds import World


@dataclass(frozen=True)
class OracleConfig:
    """How hard the oracle looks; invalid values raise `ValueError` naming the field."""

    rollouts: int = 16
    """Paired rollouts per action at first."""
    max_rollouts: int = 64
    """Rollouts per action at most, for a difference still within the noise."""
    z: float = 2.0
    """A difference counts as decided beyond this many standard errors."""

    def __post_init__(self) -> None:
        require_ints(self, ("rollouts", "max_rollouts"), low=2)
        if self.max_rollouts < self.rollouts:
            raise ValueError(f"max_rollouts={self.max_rollouts} cannot be below rollouts={self.rollouts}")
        require_numbers(self, ("z",), 0, 10, low_open=True)


@dataclass
class OracleLog:
    """What the oracle saw: disagreement states, how many it decided (and for which side), rollouts spent."""

    states: int = 0
    disagreements: int = 0
    decided_rl: int = 0
    decided_il: int = 0
    episodes_played: int = 0
    seconds: float = 0.0
    base: str = "fixed_0.5"
    """The policy it improved on: followed after each branching action and taken where undecided."""
    by_near: dict[str, list[int]] = field(default_factory=dict)
    """GridNav: by moving agents within `crowding.NEAR` of the agent ("0", "1", "2+"), the disagreement states
    and how many of them the oracle decided for RL and for IL (where RL's side matters, by the world's dynamics)."""

    def to_dict(self) -> dict:
        return asdict(self)


def even_mixture(rl, il, temperature: float) -> IntegratedPolicy:
    """RL's and IL's parts mixed at w = 0.5 (softmax at `temperature`): the oracle's default base."""
    return IntegratedPolicy(rl, il, Gate(1), temperature, fixed_weight=0.5)


def oracle_outcomes(rl, il, world: World, seeds: np.ndarray, temperature: float,
                    config: OracleConfig = OracleConfig(), base: tuple[str, object] | None = None
                    ) -> tuple[EpisodeOutcomes, OracleLog]:
    """One oracle-gated episode per map (module docstring), its outcomes in seed order, and its log; `base` is
    (name, policy) of the policy it improves on, by default the even mixture of `rl` and `il`."""
    start = time.perf_counter()
    name, base_policy = base or ("fixed_0.5", even_mixture(rl, il, temperature))
    log = OracleLog(base=name)
    steps = np.zeros(len(seeds), dtype=np.int64)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()[rows]
        with torch.no_grad():
            q_values, il_logits = rl.scores(obs), il.scores(obs)
        chosen = np.array(base_policy.act(obs))  # (a copy: the oracle overwrites its decided rows)
        rl_action, il_action = q_values.argmax(dim=1).numpy(), il_logits.argmax(dim=1).numpy()
        differ = np.flatnonzero(rl_action != il_action)
        log.states += len(rows)
        log.disagreements += len(differ)
        if len(differ):
            better = _decide(world, world.save_envs(batch, rows[differ]), steps[rows[differ]],
                             np.stack([rl_action[differ], il_action[differ]], axis=1), base_policy.act, config, log)
            decided = better >= 0
            chosen[differ[decided]] = np.where(better[decided] == 0, rl_action[differ[decided]],
                                               il_action[differ[decided]])
            log.decided_rl += int((better == 0).sum())
            log.decided_il += int((better == 1).sum())
            _count_by_near(log, batch.state, rows[differ], better)
        steps[rows] += 1
        return chosen

    outcomes = rollout(world, seeds, choose)
    log.seconds = time.perf_counter() - start
    return outcomes, log


def _count_by_near(log: OracleLog, state, rows: np.ndarray, better: np.ndarray) -> None:
    if not isinstance(state, core.EnvState):
        return
    near = np.minimum(near_agents(state)[rows], 2)
    for level in np.unique(near):
        here = near == level
        counts = log.by_near.setdefault("2+" if level == 2 else str(level), [0, 0, 0])
        counts[0] += int(here.sum())
        counts[1] += int((better[here] == 0).sum())
        counts[2] += int((better[here] == 1).sum())


def _decide(world: World, saved: list, steps_taken: np.ndarray, pairs: np.ndarray, play_on, config: OracleConfig,
            log: OracleLog) -> np.ndarray:
    """Per state, 0 if the first action of its pair is decidedly worth more, 1 if the second is, -1 if undecided."""
    first = action_returns(world, saved, steps_taken, pairs, play_on, config.rollouts)
    log.episodes_played += first.size
    differences = list(first[:, 0, :] - first[:, 1, :])  # per state, its paired differences so far
    n = config.rollouts
    while True:
        mean = np.array([d.mean() for d in differences])
        error = np.array([d.std(ddof=1) / np.sqrt(len(d)) for d in differences])
        rows = np.flatnonzero((np.abs(mean) <= config.z * error) & (error > 0))  # equal in every rollout: a tie
        if not len(rows) or n >= config.max_rollouts:
            break
        more = min(n, config.max_rollouts - n)
        extra = action_returns(world, [saved[i] for i in rows], steps_taken[rows], pairs[rows], play_on, more,
                               first_rollout=n)
        log.episodes_played += extra.size
        for k, i in enumerate(rows):
            differences[i] = np.concatenate([differences[i], extra[k, 0] - extra[k, 1]])
        n += more
    decided = np.abs(mean) > config.z * error
    return np.where(decided, np.where(mean > 0, 0, 1), -1)
