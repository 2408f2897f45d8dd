"""JSRL, Jump-Start Reinforcement Learning (Uchendu et al. 2022), its curriculum variant, on rilnav's DQN.

A guide policy (behaviour cloning on the demonstrations) plays the first h steps of every training episode and
the DQN (epsilon-greedy) the rest; every transition, the guide's too, goes to the DQN's replay buffer. h starts at
the demonstrations' median episode length and falls over `stages` equal steps to 0: every `eval_every` training
episodes the combined policy (guide for h steps, then the greedy DQN) plays `eval_maps` fixed validation maps, and
h steps down when its mean return holds within `tolerance` of the best evaluation so far. The deployed policy is
the DQN alone (h = 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from rilnav.agents.base.entry import Algorithm, TrainRequest
from rilnav.agents.base.needs import heaviest, played_need, widest
from rilnav.agents.base.policies import BCPolicy, DQNPolicy
from rilnav.agents.base.quality import check_beats_random
from rilnav.agents.base.validation_maps import JSRL_CURRICULUM
from rilnav.agents.bc.bc import BCConfig, bc_needs, train_bc
from rilnav.agents.dqn.config import DQNConfig, WithDQN, dqn_needs
from rilnav.agents.dqn.dqn import DQNRun, Member, dqn_metrics, greedy_actions, start_group, train_dqn_group
from rilnav.checks import require_ints, require_numbers
from rilnav.memory import Need
from rilnav.rollout import rollout
from rilnav.worlds import World


@dataclass(frozen=True)
class JSRLConfig(WithDQN):
    """JSRL's hyper-parameters: the DQN it trains, the guide's behaviour cloning and the curriculum."""

    dqn: DQNConfig = field(default_factory=DQNConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    """The guide: behaviour cloning on the demonstrations (in a comparison, the IL baseline itself)."""
    horizon_start: int | None = None
    """The guide's first horizon h; None: the demonstrations' median episode length."""
    stages: int = 5
    """h falls from its start to 0 in this many equal steps (the paper's curriculum stages)."""
    eval_every: int = 50
    """Training episodes between two evaluations of the combined policy."""
    eval_maps: int = 200
    """Fixed validation maps of each evaluation."""
    tolerance: float = 0.05
    """h steps down when the evaluation's mean return is at least the best so far minus this (return units)."""

    def __post_init__(self) -> None:
        require_ints(self, ("horizon_start",), optional=True)
        require_ints(self, ("stages", "eval_every"))
        require_ints(self, ("eval_maps",), high=JSRL_CURRICULUM.size)
        require_numbers(self, ("tolerance",), 0, 1e3)

    def unchecked(self) -> JSRLConfig:
        return replace(self, dqn=self.dqn.unchecked(), bc=self.bc.unchecked())

    @classmethod
    def matched(cls, ril: Any) -> JSRLConfig:
        """JSRL in a comparison: RIL's DQN and BC (its guide is the IL baseline of the same seed)."""
        return cls(dqn=ril.dqn, bc=ril.bc)

    def needs(self, world: World, transitions: int) -> list[Need]:
        return heaviest(dqn_needs(world, self.dqn), bc_needs(world, self.bc, transitions)) + \
            played_need(world, self.eval_maps, 2, "eval_maps", widest(self.dqn.hidden, self.bc.hidden))

    @classmethod
    def from_dict(cls, data: dict) -> JSRLConfig:
        parts = {"dqn": DQNConfig, "bc": BCConfig}
        return cls(**{key: parts[key](**value) if key in parts else value for key, value in data.items()})


def horizons(start: int, stages: int) -> list[int]:
    """The curriculum's horizons: start, then `stages` equal steps down to 0 (rounded up, never repeated)."""
    values = [math.ceil(start * (stages - k) / stages) for k in range(stages + 1)]
    return sorted(set(values), reverse=True)


@dataclass
class Curriculum:
    """JSRL's horizon schedule; its state lives in the run's `extra` (so checkpoints keep it)."""

    schedule: list[int]
    eval_every: int
    tolerance: float

    def start(self, run: DQNRun) -> None:
        """The curriculum's state in a fresh run (a resumed run keeps its own)."""
        run.extra.setdefault("jsrl", {"stage": 0, "best": None, "next_eval": self.eval_every, "history": []})

    def horizon(self, run: DQNRun) -> int:
        return self.schedule[min(run.extra["jsrl"]["stage"], len(self.schedule) - 1)]

    def due(self, run: DQNRun) -> bool:
        state = run.extra["jsrl"]
        return state["stage"] < len(self.schedule) - 1 and run.log.episodes >= state["next_eval"]

    def record(self, run: DQNRun, mean_return: float) -> bool:
        """Take an evaluation at the current horizon; returns whether h stepped down."""
        state = run.extra["jsrl"]
        holds = state["best"] is None or mean_return >= state["best"] - self.tolerance
        state["history"].append([run.log.episodes, self.horizon(run), mean_return, holds])
        state["best"] = mean_return if state["best"] is None else max(state["best"], mean_return)
        if holds:
            state["stage"] += 1
        while state["next_eval"] <= run.log.episodes:
            state["next_eval"] += self.eval_every
        return holds


def combined_returns(guide: BCPolicy, q_net: torch.nn.Module, world: World, seeds: np.ndarray, horizon: int,
                     device: torch.device) -> np.ndarray:
    """Each map's return when the guide plays its first `horizon` steps and the greedy Q-network the rest."""
    steps = np.zeros(len(seeds), dtype=np.int64)

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()
        actions = greedy_actions(q_net, obs, device)
        if horizon > 0:
            actions = np.where(steps < horizon, guide.act(obs), actions)
        steps[rows] += 1
        return actions[rows]

    return rollout(world, seeds, choose).returns


def guide_behaviour(guide: BCPolicy, curriculum: Curriculum):
    """The `behaviour` hook: envs in the first h steps of their episode play the guide's greedy action."""
    def behaviour(run: DQNRun, actions: np.ndarray) -> None:
        horizon = curriculum.horizon(run)
        guided = run.episode_steps < horizon
        if guided.any():
            actions[guided] = np.asarray(guide.act(run.obs))[guided]

    return behaviour


def train(request: TrainRequest) -> JSRLPolicy:
    """The registry's train function: the guide (the reused IL policy, or behaviour cloning), then the DQN with
    the guide's jump start and the horizon curriculum (a group of one: `train_group`)."""
    return train_group([request])[0]


def train_group(requests: list[TrainRequest]) -> list[JSRLPolicy]:
    """The requests' seeds trained together, each with its own guide, curriculum and evaluation maps."""
    first = requests[0]
    config: JSRLConfig = first.algo_config
    world, device = first.world, first.device
    guides, curricula, members = [], [], []
    for request in requests:
        guide = request.parts.get("il")
        if guide is None:
            network, _ = train_bc(request.demos, config.bc, seed=request.seed, device=device)
            guide = BCPolicy(network, world, config.bc.to_dict(), request.seed, device=device)
        start = config.horizon_start or int(math.ceil(float(np.median(request.demos.episode_lengths))))
        curriculum = Curriculum(horizons(start, config.stages), config.eval_every, config.tolerance)
        maps = JSRL_CURRICULUM.maps(world, request.seed, config.eval_maps)
        guides.append(guide)
        curricula.append(curriculum)
        members.append(Member(request.seed, callback=request.callback, behaviour=guide_behaviour(guide, curriculum),
                              on_step=_evaluating(guide, curriculum, world, maps, device, request.on_step),
                              snapshots=request.snapshots))
    group = first.run.group if first.run is not None else start_group(world, config.dqn, [r.seed for r in requests],
                                                                      device)
    for run, curriculum in zip(group.runs, curricula, strict=True):
        curriculum.start(run)
    trained = train_dqn_group(world, config.dqn, members, device, group=group)
    policies = []
    for request, run, curriculum, (network, log) in zip(requests, group.runs, curricula, trained, strict=True):
        metrics = {**dqn_metrics(log), "demonstrations": request.demos.n_episodes, "horizons": curriculum.schedule,
                   "final_horizon": curriculum.horizon(run), "evaluations": run.extra["jsrl"]["history"]}
        policy = JSRLPolicy(network, world, config.to_dict(), request.seed, metrics, device=device)
        if config.dqn.check_learning:
            check_beats_random(policy, world, request.seed, f"JSRL's DQN ({log.episodes} episodes, final horizon "
                               f"{curriculum.horizon(run)})", "train longer (episodes, iterations)")
        policies.append(policy)
    return policies


def _evaluating(guide: BCPolicy, curriculum: Curriculum, world: World, maps: np.ndarray, device: torch.device,
                then: Callable[[DQNRun], None] | None) -> Callable[[DQNRun], None]:
    """The `on_step` hook: the curriculum's evaluation when one is due, then `then` (a checkpointer)."""
    def on_step(run: DQNRun) -> None:
        if curriculum.due(run):
            returns = combined_returns(guide, run.q_net, world, maps, curriculum.horizon(run), device)
            curriculum.record(run, float(returns.mean()))
        if then is not None:
            then(run)

    return on_step


class JSRLPolicy(DQNPolicy):
    algo = "jsrl"


ENTRY = Algorithm(name="jsrl", label="JSRL", summary="JSRL (Uchendu et al. 2022): a BC guide plays the first h "
                  "steps, h falling by a curriculum", config_type=JSRLConfig, train=train, train_group=train_group,
                  policy_type=JSRLPolicy, budgets=("episodes", "iterations"), demonstrations=True, online=True,
                  reuses=("il",), sweep_axes=("episodes", "iterations", "demos"))
