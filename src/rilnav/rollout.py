"""The one batched rollout loop: a batch of seeded episodes of a world, one per seed, stepped together until
each has ended. Evaluation, demonstration collection, DAgger's visited states, the gate's fitting and GIFs all
play their episodes here; what differs is how actions are chosen (`choose`) and what is recorded (`Recorder`).

Metrics (docs/environment.md, "Evaluation protocol"): success rate (share of episodes reaching the goal),
collision rate (share with at least one collision), average reward (mean episode return), time to goal (mean
steps of the successful episodes, and mean wall seconds the policy spent deciding them), timeout rate.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Protocol

import numpy as np

from rilnav.memory import Need, require_memory
from rilnav.worlds.base import EpisodeBatch, StepOutcome, World

Choose = Callable[[EpisodeBatch, np.ndarray], np.ndarray]
"""`choose(batch, rows)`: the actions of the envs still playing (`rows`), in that order."""


@dataclass(frozen=True)
class EvalResult:
    """Metrics over `episodes` test maps (one episode each)."""

    success_rate: float
    collision_rate: float
    average_reward: float
    time_to_goal_steps: float
    """Mean steps of the successful episodes (NaN when none succeeded)."""
    time_to_goal_seconds: float
    """Mean wall seconds of the policy's decisions in the successful episodes (NaN when none succeeded)."""
    timeout_rate: float
    episodes: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready (NaN becomes None)."""
        return {key: (None if isinstance(v, float) and np.isnan(v) else v) for key, v in asdict(self).items()}


METRIC_KEYS = tuple(field.name for field in fields(EvalResult))
"""The metrics of an evaluation, in order: the JSON keys of `rilnav eval` and the results database's columns."""
HIGHER_IS_BETTER = {
    "success_rate": True, "collision_rate": False, "average_reward": True,
    "time_to_goal_steps": False, "time_to_goal_seconds": False, "timeout_rate": False,
}
"""Which way each metric improves (`episodes` is a count, not a score)."""
RATE_METRICS = ("success_rate", "collision_rate", "timeout_rate")
"""The metrics that are shares of episodes: their intervals are clipped to [0, 1]."""


@dataclass(frozen=True)
class EpisodeOutcomes:
    """Per-episode results of one rollout, in seed order."""

    returns: np.ndarray
    steps: np.ndarray
    success: np.ndarray
    collided: np.ndarray
    truncated: np.ndarray
    decision_seconds: np.ndarray

    def summary(self) -> EvalResult:
        won = self.success
        return EvalResult(
            success_rate=float(won.mean()),
            collision_rate=float(self.collided.mean()),
            average_reward=float(self.returns.mean()),
            time_to_goal_steps=float(self.steps[won].mean()) if won.any() else float("nan"),
            time_to_goal_seconds=float(self.decision_seconds[won].mean()) if won.any() else float("nan"),
            timeout_rate=float(self.truncated.mean()),
            episodes=len(self.returns),
        )

    def to_dict(self) -> dict[str, str | list]:
        """JSON-ready per-map record (what paired comparisons on shared test maps need): the three flags as
        strings of 0 and 1, returns rounded to 6 decimals, steps; the wall-clock seconds are left out."""
        flags = {name: "".join("1" if v else "0" for v in getattr(self, name))
                 for name in ("success", "collided", "truncated")}
        return {**flags, "returns": [round(float(v), 6) for v in self.returns],
                "steps": [int(v) for v in self.steps]}

    @classmethod
    def from_dict(cls, record: dict) -> EpisodeOutcomes:
        """The inverse of `to_dict` (decision seconds are zero); a malformed record raises `ValueError`."""
        try:
            flags = {name: np.array([c == "1" for c in record[name]], dtype=np.bool_)
                     for name in ("success", "collided", "truncated")}
            returns = np.asarray(record["returns"], dtype=np.float64)
            steps = np.asarray(record["steps"], dtype=np.int64)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"episode record is malformed: {error}") from None
        if returns.ndim != 1 or steps.ndim != 1:
            raise ValueError("episode record is malformed: returns and steps must be lists")
        lengths = {len(returns), len(steps), *(len(v) for v in flags.values())}
        if len(lengths) != 1:
            raise ValueError(f"episode record is malformed: its arrays have lengths {sorted(lengths)}")
        return cls(returns, steps, flags["success"], flags["collided"], flags["truncated"], np.zeros(len(returns)))


class Recorder(Protocol):
    """Sees each step of a rollout: before it (the envs' observations are still those the actions answer)
    and after it (`ended`: the rows whose episode ended on this step)."""

    def before_step(self, batch: EpisodeBatch, rows: np.ndarray, actions: np.ndarray) -> None: ...

    def after_step(self, batch: EpisodeBatch, rows: np.ndarray, outcome: StepOutcome, ended: np.ndarray) -> None: ...


_OUTCOME_BYTES = 56
"""Per episode: its seed, return, decision seconds, steps, action and four flags."""


def batch_need(world: World, episodes: int, fields: str = "episodes played at once") -> Need:
    """The memory of a batch of `episodes` episodes played together (the envs' state, observations and
    outcomes; a policy's forward pass is its learner's to add)."""
    return Need(f"{episodes} episodes at once", episodes * (world.episode_bytes + _OUTCOME_BYTES), fields)


def rollout(world: World, seeds: np.ndarray, choose: Choose, recorder: Recorder | None = None) -> EpisodeOutcomes:
    """One episode per seed in `world`, all stepped together; `choose` picks the actions, `recorder` sees each
    step. Episodes longer than the world's `max_steps` are cut there (a world whose env never truncates).
    A batch too large for this machine is refused in one line (`ValueError`) before it is made."""
    require_memory([batch_need(world, len(seeds))], "a rollout")
    return play(world, world.episodes(seeds), choose, recorder)


def copies(world: World, seeds: np.ndarray, count: int, choose: Choose) -> EpisodeOutcomes:
    """`count` episodes on each seed's map, copy-major (`rollout(world, np.tile(seeds, count), choose)`'s outcomes,
    exactly), for scoring `count` candidate policies on the same maps: where the world allows it, the copies that
    have taken the same actions share one env until they differ (`World.copied_episodes`)."""
    require_memory([batch_need(world, len(seeds) * count)], "a rollout")
    return play(world, world.copied_episodes(np.asarray(seeds), count), choose)


def play(world: World, batch: EpisodeBatch, choose: Choose, recorder: Recorder | None = None,
         steps_taken: np.ndarray | None = None) -> EpisodeOutcomes:
    """Play the episodes of an already made `batch` to their ends (`rollout`'s loop; a batch branched from
    saved states, `World.branch`, starts mid-episode). `steps_taken`: the steps each episode had already
    taken, so the cut at `max_steps` falls where it would have; the outcomes count from here on."""
    size = batch.size
    active = np.ones(size, dtype=np.bool_)
    returns, seconds = np.zeros(size), np.zeros(size)
    collided, success, truncated = (np.zeros(size, dtype=np.bool_) for _ in range(3))
    steps = np.zeros(size, dtype=np.int64)
    already = np.zeros(size, dtype=np.int64) if steps_taken is None else np.asarray(steps_taken, dtype=np.int64)
    actions = np.zeros(size, dtype=np.int64)
    limit = world.max_steps
    while active.any():
        rows = np.flatnonzero(active)
        start = time.perf_counter()
        chosen = choose(batch, rows)
        seconds[rows] += (time.perf_counter() - start) / len(rows)
        actions[:] = 0
        actions[rows] = chosen
        if recorder is not None:
            recorder.before_step(batch, rows, actions)
        outcome = batch.step(actions, active)
        returns[rows] += outcome.reward[rows]
        collided[rows] |= outcome.collision[rows]
        steps[rows] += 1
        cut = active & (steps + already >= limit) & ~(outcome.terminated | outcome.truncated)
        ended = active & (outcome.terminated | outcome.truncated | cut)
        success[ended] = outcome.success[ended]
        truncated[ended] = outcome.truncated[ended] | cut[ended]
        if recorder is not None:
            recorder.after_step(batch, rows, outcome, np.flatnonzero(ended))
        active &= ~ended
    return EpisodeOutcomes(returns, steps, success, collided, truncated, seconds)


def policy_choice(policy: object) -> Choose:
    """`choose` for a policy: `act_state(batch.state)` for a state policy (an expert), otherwise
    `act(observations)` on the whole batch (finished envs included, so a batch's forward pass and a random
    policy's draws do not depend on how many episodes are still running)."""
    if callable(getattr(policy, "act_state", None)):
        return lambda batch, rows: np.asarray(policy.act_state(batch.state))[rows]
    return lambda batch, rows: np.asarray(policy.act(batch.observations()))[rows]
