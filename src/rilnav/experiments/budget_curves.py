"""A world's training budget read off learning curves: success against env steps for every DQN-family learner,
and the rule that picks the budget (`choose_budget`; docs/BENCHMARKS.md, "Budgets from learning curves").

The rule: on doubling env-step checkpoints, the budget is the first checkpoint from which the best learner's mean
success over seeds rises less than `TOLERANCE` (one point) to every later checkpoint, once it is more than that
above chance (uniform-random actions on the same maps: a curve at chance has not started rising), or the cap
(500,000 env steps) where it never stops rising. Every later checkpoint, not just the next doubling: RL in
`rooms` gains 0.007 from 10,000 to 20,000 env steps and then rises to 0.64. The world's budget is that, raised
to the first checkpoint at which every learner learns on every seed (`world_budget`): the best learner's plateau
can come before the others leave chance (DQfD is at 0.99 in MiniGrid 8x8 at 5,000 env steps, RL at 0.00).

A curve is one run per learner and seed to the last checkpoint, its network copied at each checkpoint on the way
(`Snapshots` on env steps: each copy is the run stopped there), scored on the seed's model-selection validation
maps, so the test maps stay unseen.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from rilnav.agents import registry
from rilnav.agents.api import train_group
from rilnav.agents.base.networks import QNetwork
from rilnav.agents.base.overrides import Overrides
from rilnav.agents.base.policies import DQNPolicy
from rilnav.agents.base.validation_maps import SELECTION
from rilnav.agents.dqn.config import DQNConfig
from rilnav.agents.dqn.dqn import Snapshots
from rilnav.evaluate import run_episodes
from rilnav.experiments.leaderboard import CHANCE_MARGIN
from rilnav.expert.collect import collect
from rilnav.policy import RandomPolicy
from rilnav.worlds.catalog import NamedWorld

DQN_FAMILY = registry.dqn_family()
"""The learners whose curves choose a world's budget: those that learn from their own env steps with a DQN."""
TOLERANCE = 0.01
"""Success gained over the last doubling below which the curve has stopped rising (one point)."""
CAP = 500_000
"""The largest budget the rule gives, in env steps."""


def doubling(start: int, cap: int = CAP) -> tuple[int, ...]:
    """start, 2 start, 4 start, ... while below `cap`, then `cap`."""
    if not 1 <= start <= cap:
        raise ValueError(f"start={start} must be in 1..cap={cap}")
    steps = [start]
    while steps[-1] * 2 < cap:
        steps.append(steps[-1] * 2)
    return (*steps, cap) if steps[-1] != cap else tuple(steps)


@dataclass(frozen=True)
class BudgetChoice:
    """What the rule read off a world's curves."""

    env_steps: int | None
    """The budget; None: the curves still rose at their last checkpoint, below the cap (measure further)."""
    learner: str
    """The best learner at that budget (or at the last checkpoint)."""
    success: float
    """Its mean success there."""
    reason: str


def choose_budget(checkpoints: tuple[int, ...], curves: dict[str, list[float]], tolerance: float = TOLERANCE,
                  cap: int = CAP, chance: float = 0.0) -> BudgetChoice:
    """The rule, on each learner's mean success at `checkpoints` (increasing env steps); `chance`: random
    actions' success on the same maps."""
    if not curves or any(len(curve) != len(checkpoints) for curve in curves.values()):
        raise ValueError("give each learner's success at every checkpoint")
    best = np.max(np.asarray(list(curves.values()), dtype=np.float64), axis=0)
    leader = [max(curves, key=lambda name, k=k: curves[name][k]) for k in range(len(checkpoints))]
    last = len(checkpoints) - 1
    for k in range(last):
        gain = float(best[k + 1:].max() - best[k])
        if checkpoints[k] <= cap and gain < tolerance and best[k] > chance + tolerance:
            return BudgetChoice(checkpoints[k], leader[k], float(best[k]),
                                f"at most {gain:+.3f} from {checkpoints[k]:,} env steps to {checkpoints[last]:,}")
    state = "still rising" if best[last] > chance + tolerance else "at chance"
    if checkpoints[last] >= cap:
        return BudgetChoice(cap, leader[last], float(best[last]), f"{state} at the cap ({cap:,} env steps)")
    return BudgetChoice(None, leader[last], float(best[last]),
                        f"{state} at {checkpoints[last]:,} env steps, below the cap: measure further")


def curve_config(named: NamedWorld, name: str, env_steps: int, settings: tuple[str, ...] = ()) -> Any:
    """`name`'s config for a curve to `env_steps`: its defaults, the world file's `[algorithm]` and `settings`
    (FIELD=VALUE), the env steps the only budget, the learning check off (a small budget at chance is a
    measurement)."""
    overrides = Overrides.from_table(named.algorithm, f"{named.name}'s [algorithm]")
    config = overrides.merged(Overrides.from_settings(settings, name)).apply(name, registry.get(name).config_type())
    dqn = replace(config if isinstance(config, DQNConfig) else config.dqn, episodes=None, iterations=None,
                  env_steps=env_steps, check_learning=False)
    return dqn if isinstance(config, DQNConfig) else replace(config, dqn=dqn)


def learner_curves(named: NamedWorld, name: str, seeds: tuple[int, ...], checkpoints: tuple[int, ...],
                   maps: int = 300, num_demos: int | None = None, settings: tuple[str, ...] = ()) -> dict:
    """One DQN-family learner's curves in `named`, its seeds trained together: per seed, the success, return and
    training seconds at each checkpoint on `maps` model-selection validation maps, and what it used besides
    its env steps (DQfD's pre-training updates, JSRL's curriculum episodes on validation maps)."""
    torch.set_num_threads(1)
    world, entry = named.world, registry.get(name)
    config = curve_config(named, name, max(checkpoints), settings)
    if config.run_dqn.exploration_fraction is not None:
        raise ValueError("exploration_fraction makes epsilon depend on the budget, so one run cannot give a curve")
    demos_wanted = num_demos or named.budget.demonstrations or 2000
    demos = [collect(world, demos_wanted, seed=seed) for seed in seeds] if entry.demonstrations else None
    snapshots = [Snapshots("transitions", checkpoints) for _ in seeds]
    policies = train_group(name, world, list(seeds), algo_config=config, demos=demos, snapshots=snapshots)
    runs = {}
    for seed, taken, policy in zip(seeds, snapshots, policies, strict=True):
        validation = SELECTION.maps(world, seed, maps)
        points = []
        for budget in checkpoints:
            state, log = taken.taken[budget]
            network = QNetwork(world, config.run_dqn.hidden)
            network.load_state_dict(state)
            outcomes = run_episodes(DQNPolicy(network, world, config.to_dict(), seed), world, validation)
            points.append({"env_steps": budget, "transitions": log.transitions, "updates": log.updates,
                           "seconds": log.seconds, "success": float(outcomes.success.mean()),
                           "return": float(outcomes.returns.mean())})
        metrics = getattr(policy, "metrics", {})
        extra = {"pretrain_updates": metrics.get("pretrain_updates"),
                 "curriculum_episodes": len(metrics.get("evaluations") or ()) * getattr(config, "eval_maps", 0)}
        runs[seed] = {"points": points, "extra": extra}
    return runs


def chance_success(named: NamedWorld, seeds: tuple[int, ...], maps: int = 300) -> float:
    """Uniform-random actions' mean success on the seeds' model-selection validation maps (a curve's floor)."""
    world = named.world
    return float(np.mean([run_episodes(RandomPolicy(seed, world.n_actions), world,
                                       SELECTION.maps(world, seed, maps)).success.mean() for seed in seeds]))


def never_learning(lowest: dict[str, list[float]], chance: float = 0.0, margin: float = CHANCE_MARGIN) -> list[str]:
    """The learners at chance on some seed at every checkpoint (`lowest`: each learner's lowest success over
    seeds at each checkpoint; at chance: within `margin` of it, the leaderboard's flag)."""
    return sorted(name for name, curve in lowest.items() if max(curve) <= chance + margin)


def first_learning(checkpoints: tuple[int, ...], lowest: dict[str, list[float]], chance: float = 0.0,
                   margin: float = CHANCE_MARGIN) -> int | None:
    """The first checkpoint at which every learner learns on every seed (its worst seed more than `margin` above
    chance), leaving out those that never do (`never_learning`); None: no checkpoint has them all."""
    stuck = never_learning(lowest, chance, margin)
    learners = [curve for name, curve in lowest.items() if name not in stuck]
    if not learners:
        return None
    floor = np.min(np.asarray(learners, dtype=np.float64), axis=0)
    above = np.flatnonzero(floor > chance + margin)
    return checkpoints[int(above[0])] if above.size else None


def world_budget(checkpoints: tuple[int, ...], means: dict[str, list[float]], lowest: dict[str, list[float]],
                 tolerance: float = TOLERANCE, cap: int = CAP, chance: float = 0.0) -> BudgetChoice:
    """A world's budget: the rule's (`choose_budget`, the best learner's plateau), raised to `first_learning`, the
    first checkpoint at which every learner learns on every seed, so that no learner is ranked where it has not
    left chance yet. A learner at chance on some seed at every checkpoint is named in the reason (the
    leaderboard must say why) and does not raise the budget."""
    plateau = choose_budget(checkpoints, means, tolerance, cap, chance)
    if plateau.env_steps is None:
        return plateau
    stuck = never_learning(lowest, chance)
    note = f"; {', '.join(stuck)} at chance on some seed at every checkpoint" if stuck else ""
    learning = first_learning(checkpoints, lowest, chance)
    if learning is None or learning <= plateau.env_steps:
        return replace(plateau, reason=plateau.reason + note)
    k = checkpoints.index(learning)
    leader = max(means, key=lambda name: means[name][k])
    return BudgetChoice(learning, leader, float(means[leader][k]),
                        f"raised from {plateau.env_steps:,} env steps (the best learner's plateau) to the first "
                        f"checkpoint where every learner is above chance on every seed{note}")


def lowest_curve(runs: dict) -> list[float]:
    """The lowest success over the seeds at each checkpoint."""
    return [float(np.min([run["points"][k]["success"] for run in runs.values()]))
            for k in range(len(next(iter(runs.values()))["points"]))]


def mean_curve(runs: dict) -> list[float]:
    """Mean success over the seeds at each checkpoint."""
    return [float(np.mean([run["points"][k]["success"] for run in runs.values()]))
            for k in range(len(next(iter(runs.values()))["points"]))]
