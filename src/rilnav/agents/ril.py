"""RIL end to end (paper Alg. 4): train RL and IL on training maps, evaluate and fine-tune them on validation
maps, fit the gate there, and hand back the integrated policy (evaluated on the test maps by the caller).

Two variants:
- "paper": RL (DQN) and IL (BC) are trained apart, as in the paper.
- "guided": IL is trained first and guides RL's training: with a decaying probability the IL policy picks the
  behaviour action, and the expert's demonstrations seed the replay buffer (the abstract's "IL ... with the
  inclusion of guidance").
Fine-tuning on validation maps, in both: RL gets more Q-updates on validation interaction; IL is trained
further on the states the integrated policy visits there, labelled by the expert (DAgger).
Validation maps are split by purpose (RL fine-tuning, DAgger, gate fitting, model selection), so no map serves
two of them; they come from the validation seed range, disjoint from training and test maps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from rilnav.agents.gate import Gate, IntegratedPolicy
from rilnav.agents.gate_training import GateConfig, train_gate
from rilnav.agents.il import BCConfig, fit_bc, train_bc
from rilnav.agents.limits import check_ril
from rilnav.agents.networks import HIDDEN
from rilnav.agents.rl import DQNConfig, DQNRun, Guidance, TrainingLog, train_dqn
from rilnav.checks import require_ints, require_numbers
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig
from rilnav.evaluate import run_episodes
from rilnav.rollout import rollout
from rilnav.worlds import StatePolicy, World, as_world

VARIANTS = ("paper", "guided")
DEFAULT_VARIANT = "paper"

# Offsets, inside a seed's block of validation seeds, of the maps used for each purpose.
_FINE_TUNE, _DAGGER, _GATE_TRAIN, _SELECTION = 0, 100_000, 200_000, 300_000


@dataclass(frozen=True)
class RILConfig:
    """RIL hyper-parameters (with those of its RL, IL and gate parts); invalid values raise `ValueError`."""

    variant: str = DEFAULT_VARIANT
    """"paper" (RL and IL trained apart) or "guided" (IL guides RL's exploration; demos seed its replay)."""
    dqn: DQNConfig = field(default_factory=DQNConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    gate: GateConfig = field(default_factory=GateConfig)
    fine_tune_episodes: int = 100
    """RL fine-tuning: episodes of interaction on validation maps (0: none)."""
    fine_tune_epsilon: float = 0.05
    """Exploration while RL fine-tunes."""
    fine_tune_learning_rate: float = 1e-4
    """Adam step size while RL fine-tunes (a tenth of training's: a fresh, small replay buffer)."""
    dagger_rounds: int = 2
    """IL fine-tuning: rounds of DAgger on validation maps (0: none)."""
    dagger_maps: int = 500
    """Validation maps the integrated policy plays in each DAgger round."""
    guide_start: float = 0.5
    """Guided variant: probability that IL picks the behaviour action at the start of RL training."""
    guide_decay_steps: int = 5_000
    """Guided variant: transitions over which that probability falls linearly to zero."""

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant={self.variant!r} is unknown: allowed {' or '.join(map(repr, VARIANTS))}")
        require_ints(self, ("fine_tune_episodes", "dagger_rounds"), low=0)
        require_ints(self, ("dagger_maps", "guide_decay_steps"))
        require_numbers(self, ("fine_tune_learning_rate",), 0, 1, low_open=True)
        require_numbers(self, ("fine_tune_epsilon", "guide_start"), 0, 1)
        check_ril(self)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> RILConfig:
        """Inverse of `to_dict` (raises `ValueError`/`TypeError` on unknown or bad fields)."""
        parts = {"dqn": DQNConfig, "bc": BCConfig, "gate": GateConfig}
        return cls(**{key: parts[key](**value) if key in parts else value for key, value in data.items()})


@dataclass
class RILLog:
    """What RIL did: its parts' training figures and the validation scores before and after fine-tuning."""

    rl: dict = field(default_factory=dict)
    il: dict = field(default_factory=dict)
    validation_before: dict[str, dict] = field(default_factory=dict)
    fine_tune: dict = field(default_factory=dict)
    dagger_transitions: list[int] = field(default_factory=list)
    gate: dict = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RILParts:
    """The trained pieces (the RL and IL policies as given by the caller's policy factory, and the gate)."""

    rl: object
    il: object
    gate: Gate


def _seeds(world: World, seed: int, purpose: int, n: int) -> np.ndarray:
    return world.seeds.validation(n, seed * world.seeds.dataset_stride + purpose)


def train_ril(world: World | GridNavConfig, config: RILConfig, demos: Demonstrations, seed: int,
              make_rl: Callable[[torch.nn.Module], object], make_il: Callable[[torch.nn.Module], object],
              device: str | torch.device = "cpu", rl: object | None = None, il: object | None = None,
              callback: Callable[[TrainingLog], bool | None] | None = None, *,
              on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
              on_phase: Callable[[str], None] | None = None) -> tuple[RILParts, RILLog]:
    """Algorithm 4 up to the test evaluation; returns the fine-tuned RL and IL policies, the gate and a log.

    `make_rl(q_network)` / `make_il(policy_network)` wrap networks as policies with `scores`, `features` and
    `act`. `rl` / `il`: already trained parts to start from (e.g. the baselines trained with the same budgets;
    "paper" variant only for `rl`, since the guided variant trains RL differently). They are not modified.
    `on_step` / `run`: checkpoint hooks of the RL part's training (see `train_dqn`). `on_phase(name)` is called
    as each phase starts: "il", "rl", "validation", "rl_fine_tune", "il_dagger", "gate".
    """
    world = as_world(world)
    phase = on_phase or (lambda name: None)
    if config.dagger_rounds:
        world.require_expert("RIL's DAgger rounds (dagger_rounds=0 skips them)")
    if config.variant == "guided" and rl is not None:
        raise ValueError("the guided variant trains its own RL part; do not pass a trained one")
    device = torch.device(device)
    log, clock = RILLog(), time.perf_counter()
    phase("il")
    if il is None:
        il_network, bc_log = train_bc(demos, config.bc, seed=seed, device=device)
        il = make_il(il_network)
        log.il = {"validation_accuracy": max(bc_log.validation_accuracy, default=float("nan")),
                  "epochs": len(bc_log.train_loss)}
    log.seconds["il"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase("rl")
    if rl is None:
        guidance = None
        if config.variant == "guided":
            guidance = Guidance(il, config.guide_start, config.guide_decay_steps, prefill=demos.transitions())
        q_network, dqn_log = train_dqn(world, config.dqn, seed=seed, device=device, callback=callback,
                                       guidance=guidance, on_step=on_step, run=run)
        rl = make_rl(q_network)
        log.rl = asdict(dqn_log)
    log.seconds["rl"] = time.perf_counter() - clock

    phase("validation")
    selection = _seeds(world, seed, _SELECTION, config.gate.selection_maps)
    log.validation_before = {name: run_episodes(part, world, selection).summary().to_dict()
                             for name, part in (("rl", rl), ("il", il))}

    clock = time.perf_counter()
    phase("rl_fine_tune")
    if config.fine_tune_episodes:
        fine = replace(config.dqn, episodes=config.fine_tune_episodes, iterations=None,
                       epsilon_start=config.fine_tune_epsilon, epsilon_end=config.fine_tune_epsilon,
                       learning_rate=config.fine_tune_learning_rate,
                       learning_starts=min(config.dqn.learning_starts, 500))
        q_network, fine_log = train_dqn(world, fine, seed=seed, device=device, q_net=rl.network,
                                        map_seeds=_seeds(world, seed, _FINE_TUNE, fine.num_envs))
        tuned = make_rl(q_network)
        after = run_episodes(tuned, world, selection).summary().to_dict()
        kept = after["average_reward"] > log.validation_before["rl"]["average_reward"]
        log.fine_tune = {**asdict(fine_log), "validation": after, "kept": kept}
        if kept:  # model selection on validation maps: fine-tuning that does not help is dropped
            rl = tuned
    log.seconds["rl_fine_tune"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase("il_dagger")
    gate = Gate(2 * HIDDEN).to(device)
    il = _dagger(world, config, demos, seed, rl, il, gate, make_il, device, log)
    log.seconds["il_dagger"] = time.perf_counter() - clock

    clock = time.perf_counter()
    phase("gate")
    integrated = IntegratedPolicy(rl, il, gate, config.gate.temperature)
    gate_log = train_gate(integrated, world, _seeds(world, seed, _GATE_TRAIN, config.gate.train_maps), selection,
                          config.gate, seed=seed)
    log.gate = asdict(gate_log)
    log.seconds["gate"] = time.perf_counter() - clock
    return RILParts(rl, il, gate), log


def with_budget(config: RILConfig, episodes: int | None, iterations: int | None) -> RILConfig:
    """`config` with these budgets on its RL part."""
    from rilnav.agents.rl import with_budget as dqn_with_budget

    return replace(config, dqn=dqn_with_budget(config.dqn, episodes, iterations))


def unchecked(config: RILConfig) -> RILConfig:
    """`config` with its DQN's and BC's learning checks off."""
    return replace(config, dqn=replace(config.dqn, check_learning=False),
                   bc=replace(config.bc, check_learning=False))


def train_ril_request(request):
    """The registry's train function: a `RILPolicy`."""
    config = request.algo_config
    rl = request.parts.get("rl") if config.variant == "paper" else None  # the guided variant trains its own
    return train_ril_policy(request.world, config, request.demos, request.seed, request.device,
                            callback=request.callback, rl=rl, il=request.parts.get("il"), on_step=request.on_step,
                            run=request.run, on_phase=request.on_phase)


def train_ril_policy(world: World | GridNavConfig, ril: RILConfig, demos: Demonstrations, seed: int,
                     device: torch.device, callback: Callable[[TrainingLog], bool | None] | None = None,
                     rl: object | None = None, il: object | None = None, *,
                     on_step: Callable[[DQNRun], None] | None = None, run: DQNRun | None = None,
                     on_phase: Callable[[str], None] | None = None):
    """RIL (Alg. 4) as a saveable `RILPolicy`; `rl`/`il` reuse already trained baselines as its starting parts.
    `on_step`, `run`, `on_phase`: checkpoint hooks (see `train_ril`)."""
    from rilnav.agents.policies import BCPolicy, DQNPolicy, RILPolicy

    world = as_world(world)

    def make_rl(network: torch.nn.Module) -> DQNPolicy:
        return DQNPolicy(network, world, ril.dqn.to_dict(), seed, device=device)

    def make_il(network: torch.nn.Module) -> BCPolicy:
        return BCPolicy(network, world, ril.bc.to_dict(), seed, device=device)

    parts, log = train_ril(world, ril, demos, seed, make_rl, make_il, device=device, rl=rl, il=il,
                           callback=callback, on_step=on_step, run=run, on_phase=on_phase)
    metrics = {"variant": ril.variant, "demonstrations": demos.n_episodes, "seconds": log.seconds,
               "rl": log.rl,
               "fine_tune": log.fine_tune, "dagger_transitions": log.dagger_transitions,
               "validation_before": log.validation_before,
               "validation_after": log.gate["references"],
               "gate_training": {key: log.gate[key] for key in ("method", "mean_return", "best_return",
                                                                 "selection_return", "kept", "kept_round",
                                                                 "rounds", "seconds")}}
    return RILPolicy(parts.rl, parts.il, parts.gate, world, ril.to_dict(), seed, metrics)


def _dagger(world: World, config: RILConfig, demos: Demonstrations, seed: int, rl: object, il: object,
            gate: Gate, make_il: Callable[[torch.nn.Module], object], device: torch.device, log: RILLog) -> object:
    """DAgger on validation maps: the integrated policy (untrained gate, w = 0.5) plays, the expert labels
    the states it visits, and IL trains further on the demonstrations plus every label so far."""
    if not config.dagger_rounds:
        return il
    train, validation = demos.split(config.bc.validation_fraction, seed=seed)
    extra_obs, extra_actions = [train.observations], [train.actions]
    val_obs, val_actions = [validation.observations], [validation.actions]
    network = type(il.network)(world).to(device)
    network.load_state_dict(il.network.state_dict())
    il = make_il(network)
    expert = world.require_expert("RIL's DAgger rounds")
    for round_ in range(config.dagger_rounds):
        maps = _seeds(world, seed, _DAGGER + round_ * config.dagger_maps, config.dagger_maps)
        obs, labels, episode = visited_states(IntegratedPolicy(rl, il, gate, config.gate.temperature), expert,
                                               world, maps)
        held_out = episode % 10 == 0  # whole episodes, like the demonstrations' split
        extra_obs.append(obs[~held_out])
        extra_actions.append(labels[~held_out])
        val_obs.append(obs[held_out])
        val_actions.append(labels[held_out])
        log.dagger_transitions.append(len(labels))
        fit_bc(network, (np.concatenate(extra_obs), np.concatenate(extra_actions)),
               (np.concatenate(val_obs), np.concatenate(val_actions)), config.bc, seed=seed + round_ + 1,
               device=device, world=world, keep_start=True)
        network.eval()
    return il


def visited_states(policy: IntegratedPolicy, expert: StatePolicy, world: World,
                    seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every state `policy` visits in one episode per map: observations, the expert's actions there, and
    the index of the episode each belongs to."""
    seen_obs, seen_labels, seen_episode = [], [], []

    def choose(batch, rows: np.ndarray) -> np.ndarray:
        obs = batch.observations()
        seen_obs.append(obs[rows].copy())
        seen_labels.append(np.asarray(expert.act_state(batch.state))[rows])
        seen_episode.append(rows)
        return policy.act(obs)[rows]

    rollout(world, seeds, choose)
    return np.concatenate(seen_obs), np.concatenate(seen_labels).astype(np.int64), np.concatenate(seen_episode)
